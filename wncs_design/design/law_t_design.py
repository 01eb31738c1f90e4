"""Law T's running loop designed for its certified robustness (issue 14, item 4): what the kalman
stage (``pipeline.stages.kalman``) does when the spec deploys law T.

The steps, each chosen by a ``deployment`` key of the spec (``spec.deployment``):

1. the band: the spec's ``t_rtt_max`` (lags ``runtime.lawt.lags_for_box(R, R)``), or with
   ``t_rtt_max: auto`` the widest R whose certified input margin is at least ``min_margin``
   (``design.law_t_band``);
2. K: the Kalman gain of the family (beta W, V) with the largest certified input margin at those
   lags (``kalman: margin``, ``design.kalman_margin``; the band search chooses it per R), or the
   spec's own (W, V) filter (``kalman: spec``);
3. with ``tune: joint``, F0, G (and K, with ``kalman: margin``) tuned together for that margin
   (``design.law_t_joint``). With ``t_rtt_max: auto`` too, steps 1-3 repeat while the band
   widens, at most ``JOINT_ROUNDS`` rounds, and the widest round is kept (ties: the larger
   margin): the joint search raises the margin at the band's R, so the band may widen with the
   new F0 and G, and a later round may come out narrower, since step 1 re-chooses K on the
   Kalman grid;
4. when F0 moved, model (14) is re-certified for it (``recertify_14``): the idealised d_M is the
   new F0's.

Measured on the default spec: ``benchmarks/bench_law_t_joint.py``, README.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..lmi import law_t
from ..lti.kalman import steady_state_kalman
from .kalman_margin import KalmanChoice, choose_kalman_for_law_t
from .law_t_band import BandChoice, widest_band
from .law_t_joint import JointChoice, tune_joint
from .search import lqr_gain, nominal_time_constant

#: rounds of band search and joint search at most (t_rtt_max: auto with tune: joint)
JOINT_ROUNDS = 3


@dataclass
class LawTDesign:
    """What ``design_law_t`` chose: the gains (F0, F1, H0, G as tuned, d_M and certificate
    re-certified when F0 moved; K NOT yet replaced), K (n, p), law T's lags (La, Ls), the
    certified input margin at them (``law_t.InputMargin`` or None: nothing certified), and
    the record of each step (None where it did not run); ``rounds``: one entry per round of
    band and joint search."""

    gs: Any
    K: np.ndarray
    lags: tuple[int, int]
    input_margin: law_t.InputMargin | None
    choice: KalmanChoice | None = None
    band: BandChoice | None = None
    joint: JointChoice | None = None
    rounds: list[dict] = field(default_factory=list)

    def facts(self) -> dict:
        """The kalman stage's provenance entries of the steps that ran."""
        out: dict = {}
        if self.choice:
            out["law_t_choice"] = self.choice.facts()
        if self.band:
            out["law_t_band"] = self.band.facts()
        if self.joint:
            out["law_t_joint"] = self.joint.facts() | (
                {"rounds": self.rounds} if len(self.rounds) > 1 else {})
        return out


def design_law_t(gs, spec, *, progress: Callable[[str], None] | None = None,
                 solvers: tuple[str, ...] | None = None) -> LawTDesign:
    """Law T's band, K, and with ``tune: joint`` F0 and G, for the gain set ``gs`` and the
    spec's ``deployment`` and ``design`` sections (module doc). ``solvers``: the SDP solvers of
    the re-certification of (14) (default the spec's). Raises InfeasibleError when
    ``t_rtt_max: auto`` finds no band with ``min_margin``."""
    dep = spec.deployment
    W, V = spec.design.kalman_W, spec.design.kalman_V
    by_margin = dep.get("kalman", "margin") == "margin"
    auto = dep.get("t_rtt_max") == "auto"
    joint_on = dep.get("tune", "kalman") == "joint"
    lags = tuple(dep["t_lags"]) if dep.get("t_lags") is not None else None
    before = {"F0": np.asarray(gs.F0, float).ravel().tolist(),
              "G": np.asarray(gs.G, float).ravel().tolist(), "d_M": int(gs.d_M)}
    rounds: list[dict] = []
    best: LawTDesign | None = None
    choice = band = None
    for _ in range(JOINT_ROUNDS if auto and joint_on else 1):
        if auto:
            start = gs if by_margin else gs.replace(
                K=steady_state_kalman(gs.Ad, gs.Bd, gs.C, W, V))
            band = widest_band(start, W, V, min_margin=float(dep["min_margin"]),
                               cap=int(dep["t_rtt_cap"]), tune_K=by_margin, progress=progress)
            lags, choice, K = band.lags, band.kalman, band.K
        elif by_margin:
            choice = choose_kalman_for_law_t(gs, W, V, lags)
            K = choice.K
            if not choice.certified:
                warnings.warn("deployment.kalman: margin: no Kalman gain of the family (beta W, "
                              "V) gave law T a certified input margin; the spec's own filter is "
                              "kept", stacklevel=3)
        else:
            K = steady_state_kalman(gs.Ad, gs.Bd, gs.C, W, V)
        im = band.certificate if band else choice.certificate if choice else None
        if not joint_on:
            return LawTDesign(gs, K, lags, im, choice, band)
        joint = tune_joint(gs.replace(K=K), W, V, lags,
                           beta=choice.beta if choice else 1.0, tune_K=by_margin,
                           max_evals=int(dep.get("joint_evals", 400)),
                           max_time_constant=time_constant_guard(gs, spec),
                           G_bracket=tuple(spec.design.G_bracket),
                           start_margin=(band.margin if band else choice.margin
                                         if choice and choice.certified else None),
                           progress=progress)
        rounds.append({"R": None if band is None else int(band.R), "lags": list(lags),
                       "start_margin": float(joint.start_margin),
                       "margin": float(joint.margin), "changed": bool(joint.changed)})
        if joint.changed:
            gs = gs.replace(F0=joint.F0, F1=joint.F1, H0=joint.H0, G=joint.G)
            K, im = joint.K, joint.certificate
        this = LawTDesign(gs, K, lags, im, choice, band, joint, rounds)
        if best is None or _key(this) > _key(best):
            best = this
        if not (auto and joint.changed) or (len(rounds) > 1 and rounds[-1]["R"] <= rounds[-2]["R"]):
            break
    moved = not (np.array_equal(np.asarray(best.gs.F0, float).ravel(), before["F0"])
                 and np.array_equal(np.asarray(best.gs.G, float).ravel(), before["G"]))
    if moved:                           # a joint search changed F0 and G in some round
        gs = best.gs.replace(tuning={"G": "law T joint search (design.law_t_joint)",
                                     "previous": dict(best.gs.tuning or {}),
                                     "G_before": before["G"]})
        best.gs = recertify_14(gs, spec, before=before, progress=progress, solvers=solvers)
    return best


def _key(d: LawTDesign) -> tuple[int, float]:
    """The better round: the wider band, then the larger certified margin."""
    return (-1 if d.band is None else d.band.R, d.joint.margin)


def time_constant_guard(gs, spec) -> float:
    """The synthesis' guard on the slowest mode of Ad + Bd F0 [samples]: the gain file's
    (``certificate.max_time_constant_s``), else the spec's ``design.max_time_constant_s``, else
    5 x the spec's LQR gain's (``design.synthesis``' default)."""
    tc = (gs.certificate or {}).get("max_time_constant_s")
    if tc is None:
        tc = getattr(spec.design, "max_time_constant_s", None)
    if tc is not None:
        return float(tc) / float(gs.h)
    F = lqr_gain(gs.Ad, gs.Bd, spec.design.Q, spec.design.R)
    return 5.0 * nominal_time_constant(gs.Ad, gs.Bd, F)


def recertify_14(gs, spec, *, before: dict | None = None,
                 progress: Callable[[str], None] | None = None,
                 solvers: tuple[str, ...] | None = None):
    """Model (14) certified afresh for the gain set's F0 (the idealised figure, after F0 was
    re-tuned): the largest d_M its criterion certifies up to the gain file's cap (else the
    spec's ``design.d_M_range``, else 200), by the search the synthesis ends with
    (``lmi.analysis.max_certified_dM``), numpy-verified; the certificate group replaced
    (``before``: what it was, kept under ``before_retune``) and d_M set to it, or to d_m with
    certified False when not even [d_m, d_m + 1] certifies."""
    from ..lmi import analysis
    from ..lmi import certify as cert_mod
    from .synthesis import d_M_cap, spec_solvers

    old = dict(gs.certificate or {})
    crit = old.get("criterion") or spec.design.criterion
    cap = int(old.get("d_M_cap") or d_M_cap(spec.design))
    if progress:
        progress(f"re-certifying the idealised (14) for the new F0 ({crit}, d_M <= {cap})")
    Ad_ = gs.Bd @ gs.F0
    r = analysis.max_certified_dM(gs.Ad, Ad_, int(gs.d_m), crit, d_cap=cap,
                                  solvers=tuple(solvers) if solvers else spec_solvers(spec.design))
    cert = cert_mod.certificate_dict(r, gs.Ad, Ad_)
    ok = r.d_M is not None and r.certificate is not None and r.certificate.certified
    d_M = int(r.d_M) if ok else int(gs.d_m)
    cert.update({"d_M_cap": cap, "d_M_capped": bool(ok and d_M >= cap),
                 "recertified_after": "law T joint search (design.law_t_joint)",
                 "nominal_time_constant_s": float(gs.h) * nominal_time_constant(gs.Ad, gs.Bd,
                                                                                gs.F0),
                 "before_retune": {k: np.asarray(v, float) if k != "d_M" else int(v)
                                   for k, v in (before or {}).items()}})
    # facts of the synthesis that gave the start (its budget, wall time, LQR start), still true
    for k in ("max_time_constant_s", "lqr_time_constant_s", "lqr_start_F0", "lqr_scan_best",
              "synthesis_wall_s", "synthesis_budget"):
        if k in old:
            cert[k] = old[k]
    return gs.replace(d_M=d_M, certificate=cert)
