"""Sphinx configuration of robotrack's documentation.

Build: ``.venv/bin/pip install -e '.[docs]'`` then
``.venv/bin/sphinx-build -W --keep-going -b html docs docs/_build/html``.
The validation tables are generated from ``docs/validation/*.json`` (written by the
benchmark scripts) by the local extension ``docs/_ext/benchtables.py``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))
os.environ.setdefault("MPLBACKEND", "Agg")

import apipages  # noqa: E402

import robotrack  # noqa: E402

API_PAGES = apipages.write_pages()  # docs/api/<module>.rst from each module's __all__

project = "robotrack"
author = "the robotrack developers"
copyright = "robotrack developers, BSD-3-Clause"
release = robotrack.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "benchtables",
]

root_doc = "index"
exclude_patterns = ["_build", "notes/README*", "**/.ipynb_checkpoints"]
templates_path = ["_templates"]
html_static_path = ["_static"]
default_role = "literal"  # `name` in these pages is code, as in the README
smartquotes_action = "qe"  # quotes and ellipses only: "--json" in a table stays two hyphens
nitpicky = False

# -- API reference -------------------------------------------------------------------------
# the API pages by name: autosummary reads them even when they are new in an incremental build
autosummary_generate = [f"api/{module}.rst" for module in API_PAGES]
autosummary_imported_members = False
autodoc_default_options = {"members": False}
autodoc_typehints = "none"  # numpydoc's Parameters sections say the types and units
autodoc_mock_imports: list[str] = []
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks: set[str] = set()
numpydoc_xref_param_type = False

# -- HTML -----------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"robotrack {release}"
html_theme_options = {
    "navigation_depth": 2,
    "collapse_navigation": True,
    "show_nav_level": 1,
    "show_toc_level": 2,
    "navbar_align": "left",
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": [],
}
html_sidebars = {"**": ["sidebar-nav-bs"]}
html_show_sourcelink = False
html_copy_source = False
