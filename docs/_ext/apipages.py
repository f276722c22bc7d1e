"""The API reference's pages, written from each module's ``__all__``.

``docs/conf.py`` calls :func:`write_pages` when Sphinx reads it (before autosummary looks
for its tables): one page per public module is written to ``docs/api/``
(``robotrack.rst``, ``robotrack.backlit.rst``, ...), listing the module's public names
(its ``__all__``) in an autosummary table whose stubs autosummary then fills from the
docstrings. So the reference always matches the code: a name is listed once it is in a
module's ``__all__``, and a module that does not exist (yet) gets no page. The pages are
build products (ignored by git).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

__all__ = ["MODULES", "public_names", "write_pages"]

API = Path(__file__).resolve().parents[1] / "api"

#: (module, one line on what it holds), in the order of the reference's index. Packages
#: that re-export their modules' names (grains, batch) are listed as packages only, so no
#: name gets two pages.
MODULES = [
    ("robotrack", "the top-level API: open a recording, run a stage, load the configuration"),
    ("robotrack.readers", "recordings in: a lazy, pims-like Recording for every format"),
    ("robotrack.writers", "recordings out"),
    ("robotrack.backlit", "the back-lit stage: background, segmentation, centerlines, kinematics"),
    ("robotrack.backlit.background", "back-light estimate, flicker gain, darkness"),
    ("robotrack.backlit.segment", "the robot's silhouette in a darkness image"),
    ("robotrack.backlit.skeleton", "a silhouette's head-to-tail centerline"),
    ("robotrack.backlit.tracking", "the streaming per-frame pass"),
    ("robotrack.backlit.kinematics", "f, A_r, A_b, v_phi, U_r from the centerlines"),
    ("robotrack.backlit.overlay", "the labelled video of a tracked run"),
    ("robotrack.backlit.shape", "centerline shapes: the body frame and the curvature"),
    ("robotrack.grains", "the laser-sheet stage: grains, boxes, phi maps, the burrow"),
    ("robotrack.flow", "grain velocities and the flow around the robot"),
    ("robotrack.model", "the force model (Lighthill thrust, drags, Krieger-Dougherty)"),
    ("robotrack.fitting", "fit(): one phi per bed depth"),
    ("robotrack.batch", "a whole campaign: manifest, plan, executors, aggregation"),
    ("robotrack.plots", "figures, one module per stage"),
    ("robotrack.plots.track", "back-lit figures"),
    ("robotrack.plots.kymograph", "kymographs of curvature and lateral displacement"),
    ("robotrack.plots.grains", "laser-sheet figures"),
    ("robotrack.plots.flow", "figures of the medium's flow"),
    ("robotrack.plots.model", "force-model figures"),
    ("robotrack.plots.campaign", "campaign figures"),
    ("robotrack.synth", "renderers with ground truth"),
    ("robotrack.synth.flow", "renders of grains carried by a known flow, with their truth"),
    ("robotrack.report", "tables and sidecars to disk"),
    ("robotrack.htmlreport", "the campaign's report.html"),
    ("robotrack.config", "the configuration"),
    ("robotrack.errors", "the user-facing error"),
]


def public_names(module: str) -> list[str] | None:
    """``module.__all__`` without dunders, or None when the module does not import."""
    try:
        mod = importlib.import_module(module)
    except ImportError:
        return None
    names = [n for n in getattr(mod, "__all__", []) if not n.startswith("__")]
    return [n for n in names if _resolves(mod, n)]


def _resolves(mod: Any, name: str) -> bool:
    try:
        getattr(mod, name)
    except (AttributeError, ImportError):
        return False
    return True


def _top_level_classes(module: str, names: list[str]) -> set[str]:
    """Classes of ``module`` that the top level exports too: documented at the top level,
    their second page is not indexed (one class, one canonical name)."""
    if module == "robotrack":
        return set()
    import robotrack

    mod = importlib.import_module(module)
    top = public_names("robotrack") or []
    return {
        n
        for n in names
        if n in top
        and isinstance(getattr(mod, n), type)
        and getattr(robotrack, n) is getattr(mod, n)
    }


def _table(names: list[str], template: str | None = None) -> list[str]:
    lines = [".. autosummary::", "   :toctree: generated", "   :nosignatures:"]
    if template:
        lines.append(f"   :template: {template}")
    return [*lines, "", *(f"   {n}" for n in sorted(names, key=str.lower)), ""]


def _page(module: str, blurb: str, names: list[str]) -> str:
    title = f"``{module}``"
    lines = [title, "=" * len(title), "", f"{blurb[0].upper()}{blurb[1:]}.", ""]
    lines += [f".. automodule:: {module}", "   :no-members:", ""]
    if names:
        twice = _top_level_classes(module, names)
        lines += [f".. currentmodule:: {module}", ""]
        once = [n for n in names if n not in twice]
        if once:
            lines += _table(once)
        if twice:
            lines += _table(sorted(twice), "autosummary/noindex.rst")
    return "\n".join(lines)


def write_pages(folder: Path = API) -> list[str]:
    """Write one page per importable module; returns the modules written."""
    folder.mkdir(parents=True, exist_ok=True)
    written, stubs = [], set()
    for module, blurb in MODULES:
        names = public_names(module)
        path = folder / f"{module}.rst"
        if names is None:
            path.unlink(missing_ok=True)
            continue
        stubs |= {f"{module}.{n}.rst" for n in names}
        text = _page(module, blurb, names)
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
        written.append(module)
    for stale in folder.glob("robotrack*.rst"):  # modules no longer listed or importable
        if stale.stem not in written:
            stale.unlink()
    for stale in (folder / "generated").glob("*.rst"):  # autosummary's stubs of names gone
        if stale.name not in stubs:
            stale.unlink()
    listing = ["", ".. toctree::", "   :maxdepth: 1", ""]
    listing += [f"   {m}" for m in written]
    (folder / "_modules.rst.inc").write_text("\n".join(listing) + "\n")
    return written
