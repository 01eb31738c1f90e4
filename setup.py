"""Package discovery that pyproject.toml cannot express: the ``cli/`` folder is installed as the
import package ``wncs_cli`` (never as a bare top-level ``cli``), beside every ``wncs_design``
subpackage; and the optional compiled GRU rollout ``wncs_design.runtime._gru`` (plain C, no
dependency beyond Python's headers). Its build is optional: without a C compiler the install
still succeeds and the runtime uses the numpy rollout (same numbers to ~1e-6, slower).
``WNCS_CFLAGS`` overrides the compiler flags (default: ``-O3 -march=native``, for a build on
the machine that runs it; use e.g. ``-O3 -mavx2 -mfma`` for a portable build)."""

import os

from setuptools import Extension, find_packages, setup

_CFLAGS = os.environ.get("WNCS_CFLAGS", "-O3 -march=native").split()

setup(
    packages=find_packages(include=["wncs_design", "wncs_design.*"]) + ["wncs_cli"],
    package_dir={"wncs_cli": "cli"},
    ext_modules=[Extension("wncs_design.runtime._gru", ["wncs_design/runtime/_gru.c"],
                           extra_compile_args=_CFLAGS, optional=True)],
)
