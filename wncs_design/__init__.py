"""wncs: design and verification of wireless networked control systems.

Data flows one way: spec -> model -> gains -> analysis -> report, and gain file -> runtime.

The notebook API is this one namespace (as ``import control as ct``)::

    import wncs_design as wncs
    spec = wncs.load_spec("specs/pendulum_manipulator.yaml")
    gs = wncs.synthesize(spec)               # certified F0 and F1, H0, G, K: a GainSet
    res = wncs.check(gs, requirements=spec.requirements)

Every name is imported on first use (PEP 562), so ``import wncs_design`` and
``import wncs_design.runtime`` stay light: no scipy, cvxpy or matplotlib until a name that needs
them is used. ``docs/example_api.py`` runs the whole flow.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

# public name -> (module, attribute): the library function each name is. Names the static
# import graph does not see (importlib), so the layers (pyproject.toml) stay those of the modules.
_API: dict[str, tuple[str, str]] = {
    # spec and files
    "load_spec": ("wncs_design.spec.loader", "load_spec"),
    "GainSet": ("wncs_design.formats.gainfile", "GainSet"),
    "read_gains": ("wncs_design.formats.gainfile", "read_gains"),
    "write_gains": ("wncs_design.formats.gainfile", "write_gains"),
    "load_network": ("wncs_design.network.netspec", "load_network"),
    "read_trace": ("wncs_design.network.traces", "read_trace"),
    "write_trace": ("wncs_design.network.traces", "write_trace"),
    "generate_trace": ("wncs_design.network.generate", "generate"),
    # design: spec -> GainSet
    # not "identify": the subpackage wncs_design.identify takes that attribute once imported
    "identify_plant": ("wncs_design.identify.fit", "identify"),
    "nominal_gainset": ("wncs_design.design.gainset", "nominal_gainset"),
    "synthesize": ("wncs_design.design.synthesis", "synthesize_gainset"),
    "tune_g": ("wncs_design.design.tune", "tune_g"),
    # analysis: margins of a GainSet
    "certify": ("wncs_design.analysis.check", "certify"),
    "verify": ("wncs_design.lmi.verify", "verify_certificate"),
    "sweep": ("wncs_design.analysis.sweep", "run_sweep"),
    "check": ("wncs_design.analysis.check", "run_check"),
    # runtime, simulation, report, the whole pipeline
    "Controller": ("wncs_design.runtime.controller", "Controller"),
    "simulate": ("wncs_design.sim.simulate", "simulate"),
    "make_report": ("wncs_design.report", "make_report"),
    "run_pipeline": ("wncs_design.pipeline.run", "run_pipeline"),
    # errors (wncs_design.errors)
    "WncsError": ("wncs_design.errors", "WncsError"),
    "SpecError": ("wncs_design.errors", "SpecError"),
    "DataError": ("wncs_design.errors", "DataError"),
    "SolverError": ("wncs_design.errors", "SolverError"),
    "InfeasibleError": ("wncs_design.errors", "InfeasibleError"),
    "DependencyError": ("wncs_design.errors", "DependencyError"),
}

__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    """Import a public name on first use and cache it in the module (PEP 562)."""
    try:
        module, attr = _API[name]
    except KeyError:
        raise AttributeError(f"module 'wncs_design' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # for type checkers and IDEs only: the same names, imported eagerly
    from .analysis.check import certify  # noqa: F401
    from .analysis.check import run_check as check  # noqa: F401
    from .analysis.sweep import run_sweep as sweep  # noqa: F401
    from .design.gainset import nominal_gainset  # noqa: F401
    from .design.synthesis import synthesize_gainset as synthesize  # noqa: F401
    from .design.tune import tune_g  # noqa: F401
    from .errors import (  # noqa: F401
        DataError,
        DependencyError,
        InfeasibleError,
        SolverError,
        SpecError,
        WncsError,
    )
    from .formats.gainfile import GainSet, read_gains, write_gains  # noqa: F401
    from .identify.fit import identify as identify_plant  # noqa: F401
    from .lmi.verify import verify_certificate as verify  # noqa: F401
    from .network.generate import generate as generate_trace  # noqa: F401
    from .network.netspec import load_network  # noqa: F401
    from .network.traces import read_trace, write_trace  # noqa: F401
    from .pipeline.run import run_pipeline  # noqa: F401
    from .report import make_report  # noqa: F401
    from .runtime.controller import Controller  # noqa: F401
    from .sim.simulate import simulate  # noqa: F401
    from .spec.loader import load_spec  # noqa: F401
