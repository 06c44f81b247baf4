"""Build of the compiled per-step core (``wbc._fused``, Cython: plain C loops, no BLAS/LAPACK).

Everything else is in ``pyproject.toml``. The extension is optional: where it does not build
(no C compiler), ``wbc`` installs and runs on its pure-Python path (``wbc.terms.COMPILED`` is
False, ``wbc bench`` says so).
"""

import numpy
from Cython.Build import cythonize
from setuptools import Extension, setup

extension = Extension(
    "wbc._fused",
    ["wbc/_fused.pyx"],
    include_dirs=[numpy.get_include()],
    define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
    extra_compile_args=["-O2"],
    optional=True,
)

setup(ext_modules=cythonize([extension], language_level=3))
