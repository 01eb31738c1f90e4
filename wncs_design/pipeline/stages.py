"""The stage table of ``wncs run``: one record per stage, and the library function each stage
calls, shared with the stage's own command (``wncs synth-lmi``, ``tune-g``, ``analyze``, ...),
so the pipeline and the single-stage commands compute the same thing with the same defaults.

Each :class:`Stage` names the spec sections it reads, the files it reads (``inputs``), the
options its result depends on with their defaults, the library modules whose source it runs
(``code``), the files it writes (``outputs``) and the library function that does the work.
The pipeline (:mod:`wncs_design.pipeline.run`) hashes sections, inputs, options and code into
the manifest, and skips a stage whose hashes and outputs are unchanged.

Importing this module is cheap (no numerics); the stage functions import the library lazily.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["STAGES", "NAMES", "Stage", "stage", "DEFAULT_DELAYS", "DEFAULT_N_SCAN",
           "DEFAULT_G_BRACKET", "DEFAULT_CONTROLLERS", "DEFAULT_SIM_DURATION_S", "DEFAULT_SEED",
           "synthesize", "tune_bracket", "tune", "kalman", "analyze"]

#: sweep delays d [samples, includes L] of ``wncs analyze`` and of ``wncs run`` ("a:b" inclusive)
DEFAULT_DELAYS = "0:60"
#: coarse scan points of the G search before the local search (``wncs tune-g --scan``)
DEFAULT_N_SCAN = 101
#: G search interval when neither the spec nor the gain file's tuning names one (the spec
#: loader's default for design.G_bracket too)
DEFAULT_G_BRACKET = (-0.05, 0.05)
#: laws simulated side by side (``wncs simulate --controllers``, spec simulation.controllers)
DEFAULT_CONTROLLERS = ("A", "B", "C")
#: simulated seconds of ``wncs run`` when the spec's simulation names no duration
DEFAULT_SIM_DURATION_S = 60.0
#: seed of the generated trace and of the simulation
DEFAULT_SEED = 0


@dataclass(frozen=True)
class Stage:
    """One stage of ``wncs run``.

    ``inputs`` maps a manifest key to where the file comes from: a name in OUTDIR, the same
    with a trailing ``?`` (read only when the stage that writes it ran or was skipped in this
    run), ``option:NAME`` (a file named by that option, when given), ``spec`` (the spec given to
    ``wncs run``), ``design_spec`` (the spec after identification), ``logs`` / ``traces`` (the
    spec's I/O logs, the trace files its network names). ``options``: the ``wncs run`` options
    the result depends on, with their defaults (None: the spec's value or the library's).
    ``needs``: the spec attribute without which the stage is not needed; ``optional``: outputs
    written only in some modes.
    """

    name: str
    does: str
    sections: tuple[str, ...]
    inputs: dict[str, str]
    options: dict[str, Any]
    code: tuple[str, ...]
    outputs: tuple[str, ...]
    function: str
    command: str
    needs: tuple[str, str] | None = field(default=None)
    #: outputs written only in some modes (hashed when present)
    optional: tuple[str, ...] = field(default=())

    def resolve(self) -> Callable[..., Any]:
        """The library function (``module:name``) this stage calls."""
        import importlib

        mod, _, name = self.function.partition(":")
        return getattr(importlib.import_module(mod), name)


STAGES: tuple[Stage, ...] = (
    Stage("identify", "fit (31) from the spec's logs", ("plant",),
          {"spec": "spec", "log": "logs"}, {},
          ("wncs_design.identify", "wncs_design.formats.iolog", "wncs_design.spec.loader"),
          ("spec_identified.yaml",), "wncs_design.identify.spec_io:identify_spec", "wncs identify",
          needs=("logs", "the spec names no logs")),
    Stage("synth", "delay-robust F0 by LMIs, certified d_M, F1, H0, G, K", ("plant", "design"),
          {"gains": "option:gains"}, {"gains": None, "solvers": None},
          ("wncs_design.lmi", "wncs_design.design", "wncs_design.lti.servo",
           "wncs_design.lti.kalman", "wncs_design.spec.loader", "wncs_design.lti.plant",
           "wncs_design.formats.gainfile"),
          ("gains_lmi.h5",), "wncs_design.pipeline.stages:synthesize", "wncs synth-lmi"),
    Stage("tune", "G minimizing rho(Phi(d_M)) of (15)", ("design",),
          {"gains": "gains_lmi.h5"}, {},
          ("wncs_design.design.tune", "wncs_design.lti.spectra"),
          ("gains_tuned.h5",), "wncs_design.pipeline.stages:tune", "wncs tune-g"),
    Stage("kalman", "steady-state Kalman gain K of (16) from the spec (law T: for its margin, "
          "with deployment.tune: joint F0 and G too)", ("plant", "design", "deployment"),
          {"gains": "gains_tuned.h5"}, {"solvers": None},
          ("wncs_design.lti.kalman", "wncs_design.lmi", "wncs_design.design.kalman_margin",
           "wncs_design.design.law_t_joint", "wncs_design.design.law_t_band",
           "wncs_design.design.law_t_design", "wncs_design.design.search",
           "wncs_design.lti.loop", "wncs_design.lti.servo", "wncs_design.runtime"),
          ("gains.h5",), "wncs_design.pipeline.stages:kalman", "wncs synth"),
    Stage("analyze", "(d, H) sweep of rho(Phi) (15) and rho(Phi') (41)", (),
          {"gains": "gains.h5"}, {"delays": DEFAULT_DELAYS, "horizons": None},
          ("wncs_design.analysis.sweep", "wncs_design.lti.spectra"),
          ("sweep.h5",), "wncs_design.pipeline.stages:analyze", "wncs analyze"),
    Stage("predictor", "RTT predictor per node for the spec's network, closed loop of law C",
          ("network", "simulation", "rtt"),
          {"trace": "traces", "gains": "gains.h5"},
          {"predictors": None, "seed": None},
          ("wncs_design.pipeline.predictor", "wncs_design.rtt.select", "wncs_design.rtt.evaluate",
           "wncs_design.rtt.baselines", "wncs_design.runtime", "wncs_design.formats.predictor",
           "wncs_design.sim", "wncs_design.network"),
          ("predictor.json", "predictor.h5"), "wncs_design.pipeline.predictor:choose_predictor",
          "wncs rtt select --spec", needs=("network", "the spec has no network section"),
          optional=("predictor.h5",)),
    Stage("simulate", "controllers on a trace of the spec's network",
          ("network", "simulation", "monitor", "deployment"),
          {"trace": "traces", "gains": "gains.h5", "selection": "predictor.json",
           "predictor": "predictor.h5?"},
          {"duration_s": None, "controllers": None, "predictors": None, "seed": None},
          ("wncs_design.sim.simulate", "wncs_design.formats.run", "wncs_design.runtime",
           "wncs_design.network", "wncs_design.rtt"),
          ("trace.h5", "run.h5"), "wncs_design.sim.simulate:simulate", "wncs simulate",
          needs=("network", "the spec has no network section")),
    Stage("report", "margins (check), HTML + PDF report", ("requirements", "name"),
          {"gains": "gains.h5", "sweep": "sweep.h5", "run": "run.h5?",
           "predictor": "predictor.json?",
           "baseline": "option:baseline", "spec": "design_spec"},
          {"baseline": None, "solvers": None},
          ("wncs_design.report", "wncs_design.analysis.check", "wncs_design.lmi",
           "wncs_design.lti.spectra"),
          ("check.json", "check.xml", "report.html", "report.pdf"),
          "wncs_design.report:make_report", "wncs report"),
)

#: stage names in pipeline order
NAMES: tuple[str, ...] = tuple(s.name for s in STAGES)


def stage(name: str) -> Stage:
    """The record of stage ``name`` (KeyError naming the stages otherwise)."""
    for s in STAGES:
        if s.name == name:
            return s
    raise KeyError(f"unknown stage {name!r}; expected one of {', '.join(NAMES)}")


# ----------------------------------------------------------------------------- stage functions
def synthesize(spec: Any, *, solvers: tuple[str, ...] | None = None,
               progress: Callable[[str], None] | None = None, command: str = "synth-lmi",
               **options: Any):
    """The synth stage (``wncs synth-lmi``, ``wncs synth``, ``wncs run``): F0 maximizing the
    certified d_M of (14) for ``spec``, its numpy-verified certificate, and F1, H0, G, K
    (:func:`wncs_design.design.synthesis.synthesize_gainset`; ``options`` are its keywords).
    ``solvers``: SDP solvers in order (None: ``lmi.analysis.DEFAULT_SOLVERS``). Returns a GainSet.
    """
    from ..design import synthesis

    cap = d_M_cap(spec)
    gs = synthesis.synthesize_gainset(spec, solvers=solvers, progress=honest_progress(progress, cap),
                                      command=command, **options)
    cert = dict(gs.certificate)
    cert["d_M_cap"] = cap                 # the search's upper end (design.d_M_range[1])
    cert["d_M_capped"] = bool(gs.d_M >= cap)
    return gs.replace(certificate=cert)


def validate_spec(spec: Any) -> None:
    """Check the sections a loaded spec's later stages read (the loader checks plant and
    design): ``simulation`` (reference, noise, divergence: :func:`sim.setup.setup_from_spec`)
    and ``network`` (each node's RTT model or trace: :func:`network.netspec.load_network`), so
    a bad key fails with its one-line located error before any stage runs. Raises SpecError."""
    from ..network.netspec import load_network
    from ..sim.setup import setup_from_spec

    setup_from_spec(spec)
    if getattr(spec, "network", None) is not None:
        load_network(spec)


def d_M_cap(spec: Any) -> int:
    """The largest d_M the synthesis analyzes: the spec's design.d_M_range[1], else 200
    (``design.synthesis.d_M_cap``)."""
    from ..design.synthesis import d_M_cap as cap_of

    return cap_of(spec.design)


def honest_progress(progress: Callable[[str], None] | None, cap: int):
    """``progress`` whose lines claiming a d_M above ``cap`` say that the result stops at the
    cap (the improvement may certify past it; the final analysis is bounded by d_M_range)."""
    if progress is None:
        return None
    import re

    def say(msg: str) -> None:
        m = re.search(r"d_M=(\d+)", msg)
        if m and int(m.group(1)) > cap:
            msg += f" (above d_M_range's upper end {cap}: the result is capped at d_M = {cap})"
        progress(msg)

    return say


def capped_note(cert: dict, d_M: int) -> str:
    """How a synthesized d_M relates to the search cap, for the command's last lines: capped
    ("capped by d_M_range", never "stable up to" the cap: the scan stops there) or the
    constant-delay bound."""
    cap = cert.get("d_M_cap")
    cmax = cert.get("constant_delay_max_stable")
    if cap is not None and d_M >= int(cap):
        return (f"d_M = {d_M} capped by d_M_range (its upper end {cap}: a larger d_M was not "
                f"analyzed, the true bound may be higher); every constant delay "
                f"{cert.get('d_m', '')}..{cap} is stable, none beyond the cap was scanned")
    if cap is not None and cmax is not None and int(cmax) >= int(cap):
        return (f"every constant delay {cert.get('d_m', '')}..{cap} (d_M_range's upper end) is "
                f"stable, none beyond the cap was scanned")
    return f"constant delays stable up to {cmax}"


def tune_bracket(spec: Any, gs: Any) -> tuple[float, float]:
    """Search interval of each G entry: the spec's design.G_bracket, else the gain file's
    previous tuning bracket, else :data:`DEFAULT_G_BRACKET`."""
    import numpy as np

    if spec is not None:
        return tuple(float(x) for x in spec.design.G_bracket)
    if "bracket" in (gs.tuning or {}):
        return tuple(float(x) for x in np.asarray(gs.tuning["bracket"], dtype=float).ravel()[:2])
    return DEFAULT_G_BRACKET


def tune(gs: Any, spec: Any = None, *, d: int | None = None,
         bracket: tuple[float, float] | None = None, n_scan: int = DEFAULT_N_SCAN,
         source: str = "", command: str = "tune-g", **facts: Any):
    """The tune stage (``wncs tune-g``, ``wncs synth``, ``wncs run``): G minimizing
    rho(Phi(d)) of (15) at ``d`` (default: the gain set's d_M) within ``bracket`` (default:
    :func:`tune_bracket`), by :func:`wncs_design.design.tune.tune_g`.

    Returns (GainSet with G, the tuning group and provenance replaced; the TuneResult). A
    running-loop certificate was for the old G: it is dropped, never carried over unverified
    (``wncs certify OUT -o OUT`` certifies the new loop).
    """
    from ..design.tune import tune_g
    from ..errors import InputError
    from ..formats.gainfile import provenance

    d = int(gs.d_M) if d is None else int(d)
    if d < 0:
        raise InputError(f"--delay must be >= 0 [samples], got {d}")
    bracket = tune_bracket(spec, gs) if bracket is None else tuple(bracket)
    res = tune_g(gs.Ad, gs.Bd, gs.F0, gs.F1, d, bracket=bracket, G0=gs.G, n_scan=n_scan)
    prov = dict(gs.provenance or {})
    prov["tune_g"] = provenance(spec, command=command, **facts, source=str(source), d=d)
    return gs.replace(G=res.G, tuning=res.as_tuning() | {"source": str(source)},
                      provenance=prov, running_loop={}), res


def kalman(gs: Any, spec: Any, *, command: str = "synth",
           progress: Callable[[str], None] | None = None,
           solvers: tuple[str, ...] | None = None, **facts: Any):
    """The kalman stage: the steady-state Kalman gain K of (16) for the spec's noise weights
    (:func:`wncs_design.lti.kalman.steady_state_kalman`); when the spec deploys law T
    (``deployment.law``), law T's design for its certified input margin
    (:func:`wncs_design.design.law_t_design.design_law_t`: K of the family (beta W, V) by
    default, the band with ``t_rtt_max: auto``, F0 and G too with ``tune: joint``, and then
    model (14) re-certified for the new F0 with ``solvers``, default the spec's); ``progress``:
    a line per step of those searches. Returns (GainSet with K replaced, max |K_new - K_old| or
    NaN when the shapes differ). A running-loop certificate was for the old K: it is dropped;
    with law T, law T's running loop is certified for the final gains at its lags, the spec's
    or the band's (``lmi.running_loop.law_t_region``), where the runtime reads them."""
    import numpy as np

    from ..formats.gainfile import provenance
    from ..lti.kalman import steady_state_kalman

    dep = getattr(spec, "deployment", None) or {}
    K0 = gs.K
    design = None
    if dep.get("law") == "T":
        from ..design.law_t_design import design_law_t

        design = design_law_t(gs, spec, progress=progress, solvers=solvers)
        gs, K = design.gs, design.K
    else:
        K = steady_state_kalman(gs.Ad, gs.Bd, gs.C, spec.design.kalman_W, spec.design.kalman_V)
    prov = dict(gs.provenance or {})
    prov["kalman"] = provenance(spec, command=command, **facts, equation="(16), steady state",
                                **(design.facts() if design else {}))
    change = float(np.max(np.abs(K - K0))) if K0.shape == K.shape else float("nan")
    gs = gs.replace(K=K, provenance=prov, running_loop={})
    if design is not None:
        from ..lmi import running_loop as rl

        reg = rl.law_t_region(gs, design.lags, input_margin=design.input_margin)
        gs = gs.replace(running_loop={"T": rl.certificate_entry(reg, gs.h)})
    return gs, change


def analyze(gs: Any, gains_file: str, *, delays: str = DEFAULT_DELAYS,
            horizons: str | None = None, method: str = "structured",
            scheduler: str | None = None, workers: int | None = None,
            progress: bool | None = None, command: str = "analyze", **facts: Any):
    """The analyze stage (``wncs analyze``, ``wncs run``): rho(Phi(d)) (15) and
    rho(Phi'(d, H)) (41) over delays x horizons (``a:b``; horizons default ``0:max delay``) by
    :func:`wncs_design.analysis.sweep.run_sweep`, with the gains and provenance attached.
    Returns the Sweep (write it with ``analysis.sweep.write_sweep``)."""
    from .._util.hashing import sha256_file
    from ..analysis.sweep import parse_span, run_sweep
    from ..formats.gainfile import provenance

    d = parse_span(delays, "--delays")
    horizons = horizons or f"0:{int(d.max())}"
    H = parse_span(horizons, "--horizons")
    sw = run_sweep(gs.Ad, gs.Bd, gs.F0, gs.F1, gs.G, d, H, method=method, scheduler=scheduler,
                   workers=workers, progress=progress)
    sha = sha256_file(gains_file)
    sw.gains = {"Ad": gs.Ad, "Bd": gs.Bd, "F0": gs.F0, "F1": gs.F1, "G": gs.G, "H0": gs.H0,
                "h": float(gs.h), "L": int(gs.L), "d_m": int(gs.d_m), "d_M": int(gs.d_M)}
    sw.attrs = {"gains_file": str(gains_file), "gains_sha256": sha}
    sw.provenance = provenance(None, command=command, **facts, gains_file=str(gains_file),
                               gains_sha256=sha, delays=delays, horizons=horizons,
                               method=method, scheduler=scheduler or "local",
                               gains=dict(gs.provenance or {}))
    return sw
