"""``wncs --show-versions``: what this installation runs on (for bug reports and CI logs).

Versions are read from the installed distributions (no heavy import), except where a fact needs
the package itself: cvxpy's installed solvers, casadi's IPOPT plugin, and the compiled GRU
rollout, which is called once on a tiny random GRU and compared with the numpy rollout.
"""

from __future__ import annotations

import platform
import sys
from importlib import metadata
from typing import Any

#: distributions reported, in order (name shown, distribution name)
PACKAGES = (("numpy", "numpy"), ("scipy", "scipy"), ("cvxpy", "cvxpy"), ("clarabel", "clarabel"),
            ("scs", "scs"), ("casadi", "casadi"), ("torch", "torch"), ("dask", "dask"),
            ("distributed", "distributed"), ("h5py", "h5py"), ("matplotlib", "matplotlib"),
            ("click", "click"), ("pyyaml", "PyYAML"))


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _cvxpy_solvers() -> list[str] | str:
    try:
        import cvxpy
    except ImportError as e:
        return f"cvxpy does not import: {e}"
    return sorted(cvxpy.installed_solvers())


def _ipopt() -> bool | str:
    try:
        import casadi
    except ImportError as e:
        return f"casadi does not import: {e}"
    try:
        return bool(casadi.has_nlpsol("ipopt"))
    except Exception as e:  # noqa: BLE001 (a broken plugin is what this reports)
        return f"error: {e}"


def _compiled_rollout() -> dict[str, Any]:
    """Whether the compiled GRU rollout (``runtime/_gru.c``) was built, and whether it runs:
    one rollout of a random GRU (hidden 4, 3 lags, tau 5, horizon 2) against the float64 numpy
    rollout (:class:`~wncs_design.runtime.gru_rollout.FastRollout`)."""
    import numpy as np

    from wncs_design.formats.predictor import GruParams
    from wncs_design.runtime import gru_rollout

    if not gru_rollout.compiled_available():
        return {"built": False, "runs": False}
    rng = np.random.default_rng(0)
    n, L = 4, 3
    shapes = {"W_r": (n, L), "W_z": (n, L), "W_h": (n, L), "U_r": (n, n), "U_z": (n, n),
              "U_h": (n, n), "b_r": (n,), "b_z": (n,), "b_h": (n,), "V": (n,)}
    p = GruParams(**{k: 0.3 * rng.standard_normal(s) for k, s in shapes.items()}, c=0.1)
    try:
        fast = gru_rollout.FastRollout([p], tau=5, horizon=2)
        comp = gru_rollout.CompiledRollout([p], tau=5, horizon=2)
        err = 0.0
        for x in rng.standard_normal(12):
            a, b = fast.step(np.array([x])), comp.step(np.array([x]))
            err = max(err, float(np.max(np.abs(a - b))))
    except Exception as e:  # noqa: BLE001 (a crash of the kernel is what this reports)
        return {"built": True, "runs": False, "error": f"{type(e).__name__}: {e}"}
    return {"built": True, "runs": bool(err < 1e-4), "max_abs_diff_vs_numpy": err}


def versions() -> dict[str, Any]:
    """The facts ``wncs --show-versions`` prints (None: not installed)."""
    from wncs_design import __version__

    out: dict[str, Any] = {"python": f"{platform.python_version()} ({sys.executable})",
                           "platform": platform.platform(), "wncs": __version__}
    for name, dist in PACKAGES:
        out[name] = _version(dist)
    out["cvxpy_solvers"] = _cvxpy_solvers() if out["cvxpy"] else None
    from wncs_design.lmi.solvers import describe

    out["sdp_solvers_default"] = describe()      # IPM is built in (wncs_design.lmi.ipm)
    out["casadi_ipopt"] = _ipopt() if out["casadi"] else None
    out["gru_rollout_compiled"] = _compiled_rollout()
    return out


def format_versions(v: dict[str, Any]) -> str:
    """One ``name: value`` line per fact."""
    lines = []
    for k, val in v.items():
        if val is None:
            val = "not installed"
        elif isinstance(val, list):
            val = ", ".join(val)
        elif k == "casadi_ipopt" and isinstance(val, bool):
            val = "available" if val else "not available"
        elif k == "gru_rollout_compiled":
            val = ("not built (numpy rollout used)" if not val["built"] else
                   f"built, runs (max |diff| vs numpy {val['max_abs_diff_vs_numpy']:.1e})"
                   if val["runs"] else f"built, does NOT run: {val.get('error') or val}")
        lines.append(f"{k + ':':22s}{val}")
    return "\n".join(lines)
