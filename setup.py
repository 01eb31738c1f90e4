"""Package discovery that pyproject.toml cannot express: the ``cli/`` folder is installed as the
import package ``wncs_cli`` (never as a bare top-level ``cli``), beside every ``wncs_design``
subpackage; and the optional compiled GRU rollout ``wncs_design.runtime._gru`` (plain C, no
dependency beyond Python's headers). Its build is optional: without a C compiler the install
still succeeds and the runtime uses the numpy rollout (same numbers to ~1e-6, slower).

The default build is portable: ``_gru`` with ``-O3`` for the architecture's baseline (x86-64:
SSE2), never ``-march=native``, so that an environment copied to another CPU (a container
image, a fleet) never dies with SIGILL; on x86-64 also ``_gru_v4`` from the same source with
``-march=x86-64-v4`` (AVX-512: the kernel's 16-float vectors are one register), which
``runtime.gru_rollout.kernel`` imports only when the CPU reports every x86-64-v4 feature (a
checked fallback to ``_gru`` otherwise). ``WNCS_CFLAGS`` overrides the baseline module's flags."""

import os
import platform

from setuptools import Extension, find_packages, setup

_CFLAGS = os.environ.get("WNCS_CFLAGS", "-O3").split() + ["-Wno-psabi"]
_SRC = ["wncs_design/runtime/_gru.c"]
_EXT = [Extension("wncs_design.runtime._gru", _SRC, extra_compile_args=_CFLAGS, optional=True)]
if platform.machine().lower() in ("x86_64", "amd64"):
    _EXT.append(Extension("wncs_design.runtime._gru_v4", _SRC, optional=True,
                          extra_compile_args=["-O3", "-Wno-psabi", "-march=x86-64-v4",
                                              "-DWNCS_GRU_NAME=_gru_v4"]))

setup(
    packages=find_packages(include=["wncs_design", "wncs_design.*"]) + ["wncs_cli"],
    package_dir={"wncs_cli": "cli"},
    ext_modules=_EXT,
)
