"""Build of robotrack's compiled kernels (Cython), the rest is declared in pyproject.toml.

Every ``_kernels*.pyx`` module under ``src/robotrack`` is compiled into an extension beside
its stage when pip installs the package (also for ``pip install -e .``), so nothing is compiled
at run time. ``-ffp-contract=off``: no fused multiply-adds, so the floating-point results are
those of the plain expressions as written, on every machine.
"""

from pathlib import Path

import numpy as np
from Cython.Build import cythonize
from setuptools import Extension, setup

_SRC = Path("src")


def _extensions() -> list[Extension]:
    exts = []
    for pyx in sorted(_SRC.rglob("_kernels*.pyx")):
        name = ".".join(pyx.with_suffix("").relative_to(_SRC).parts)
        exts.append(
            Extension(
                name,
                [str(pyx)],
                include_dirs=[np.get_include()],
                define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
                extra_compile_args=["-O3", "-ffp-contract=off"],
            )
        )
    return exts


# include_path: the kernels cimport shared inline helpers (``.pxd``) of their package
setup(
    ext_modules=cythonize(
        _extensions(), include_path=[str(_SRC)], compiler_directives={"language_level": 3}
    )
)
