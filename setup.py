"""Build of the compiled extensions (Cython: plain C loops, no BLAS/LAPACK): the per-step core
``wbc._fused`` and the BLAS thread guard ``wbc.util._blas_guard``.

Everything else is in ``pyproject.toml``. The extension is optional: where it does not build
(no C compiler), ``wbc`` installs and runs on its pure-Python path (``wbc._native.COMPILED`` is
False, ``wbc bench`` and the recordings say so).
"""

import sys

import numpy
from Cython.Build import cythonize
from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext


class OptionalBuildExt(build_ext):
    """Build the extension if the machine can; otherwise warn and install without it (setuptools'
    own ``optional=True`` is not honoured by editable installs)."""

    def run(self):
        try:
            super().run()
        except Exception as exc:  # noqa: BLE001 - any compiler failure: the pure-Python path
            self._warn("wbc._fused and wbc.util._blas_guard", exc)

    def build_extension(self, ext):
        try:
            super().build_extension(ext)
        except Exception as exc:  # noqa: BLE001
            self._warn(ext.name, exc)

    @staticmethod
    def _warn(name, exc):
        what = (
            "the BLAS thread guard's entry and exit run in Python (about 1 µs more per guarded call)"
            if name == "wbc.util._blas_guard"
            else "installing the pure-Python path (about 2x slower per control step)"
        )
        print(f"wbc: the compiled extension {name} did not build ({exc}); {what}", file=sys.stderr)


extensions = [
    Extension(
        "wbc._fused",
        ["wbc/_fused.pyx"],
        include_dirs=[numpy.get_include()],
        define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
        extra_compile_args=["-O2"],
    ),
    # the BLAS thread guard's entry and exit (wbc.util.threads); without it they run in Python
    Extension("wbc.util._blas_guard", ["wbc/util/_blas_guard.pyx"], extra_compile_args=["-O2"]),
]

setup(ext_modules=cythonize(extensions, language_level=3), cmdclass={"build_ext": OptionalBuildExt})
