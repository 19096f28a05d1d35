"""The one compiled part of the project: flowplan's grid A* and flow inflation in C.

Everything else is declared in pyproject.toml. This file exists because setuptools' pyproject
``[tool.setuptools.ext-modules]`` table is still experimental (and pip's build isolation
installs the newest setuptools); ``ext_modules`` here is the stable way.

The extension is one C file using only the CPython C API and the buffer protocol (no numpy
headers, no build requirement beyond setuptools and a C compiler). ``-ffp-contract=off``: no
fused multiply-adds, so the heuristic and the heap keys round as the Python reference's do.
"""

import sys

from setuptools import Extension, setup

FLAGS = [] if sys.platform == "win32" else ["-O3", "-ffp-contract=off"]

setup(ext_modules=[Extension("flowplan._gridsearch", sources=["flowplan/_gridsearch.c"],
                             extra_compile_args=FLAGS)])
