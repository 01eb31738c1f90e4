"""F0, G and K tuned together for law T's running loop (issue 14, item 4; ``deployment.tune:
joint``).

The kalman stage's default (``design.kalman_margin``) tunes K alone: F0 and G stay those the
idealised models were designed with (F0 maximising (14)'s certified d_M, G minimising
rho(Phi(d_M)) of (15)). Here all three move to maximise law T's input margin at the spec's lags
(``lmi.law_t.input_margin``: the loop stays stable for every actuator gain error within +-r):

- the parameters: theta = (ln of each F0 multiplier, ln of each G multiplier, log10 beta of the
  Kalman family (16) for (beta W, V)); F0 and G keep their signs and structural zeros (a zero
  entry of G moves additively, in hundredths of the bracket's width); F1 and H0 follow F0 by
  (10)-(11); beta is fixed when the spec keeps its own filter (``deployment.kalman: spec``);
- the search: Nelder-Mead (scipy) from the gains given, initial simplex steps ``STEP``, at most
  ``max_evals`` evaluations of the screened margin 1 / ||T_u||inf
  (``lmi.law_t.screened_input_margin``: the peak on a frequency grid, refined; 5-50 times
  cheaper than AB13DD and equal to it to 1e-12 on the default loop): a count, not a time, so the
  same spec gives the same gains on every machine;
- the guards, each rejecting a candidate before its H-inf norm: the delay-free loop Ad + Bd F0
  no slower than the synthesis' time-constant guard (``max_time_constant``), and every G entry
  inside the spec's ``design.G_bracket``;
- the answer: the evaluated candidates are certified best first (``input_margin``: the
  bounded-real matrix re-verified in numpy), at most ``MAX_CERTIFY`` of them; the first that
  certifies with a larger margin than the start's is kept, else the start (nothing changes).

What it buys and what it costs, measured on the default spec (400 evaluations, 10.8-15.1 s
of wall time over 4 runs against 1.4 s for K alone, ``benchmarks/bench_law_t_joint.py``): law
T's certified margin rises from +-17.78 % to +-23.37 %, while the exact limits of a constant gain error move
from x0.780..x1.296 to x0.763..x1.277 (the small-gain bound, which also covers time-varying
gains and unmodelled dynamics, now nearly reaches the lower one). The new F0 is no longer the
one (14) was certified for, so the caller re-certifies (14) for it
(``design.law_t_design.recertify_14``), and the idealised d_M falls from 36 to 10; and the paper's
laws, which do not predict, may lose constant delays the start held (rho(Phi(20)) of (15) from
0.9980 to 1.0026). Hence a choice, ``deployment.tune: joint``, not the default.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import InfeasibleError
from ..lmi import law_t
from ..lti.kalman import steady_state_kalman
from ..lti.servo import servo_F1_H0
from ..spec.deployment import DEFAULT_JOINT_EVALS
from .search import nominal_time_constant

#: default budget: evaluations of the screened margin (``lmi.law_t.screened_input_margin``, about
#: 0.03 s each at lags (10, 20) on a 2-core machine); the spec's ``deployment.joint_evals``
DEFAULT_EVALS = DEFAULT_JOINT_EVALS
#: initial simplex step of every parameter (ln units for F0, G; decades / 1 for log10 beta)
STEP = 0.4
#: candidates certified at most, best screened first
MAX_CERTIFY = 6
#: a progress line every this many evaluations
PROGRESS_EVERY = 100


@dataclass
class JointChoice:
    """The tuned F0 (m, n), F1 (q, n), H0 (m, q), G (m, q), K (n, p) and beta; ``margin``: law
    T's CERTIFIED input margin of these gains, ``start_margin``: that of the gains given;
    ``computed``: the screened 1 / ||T_u||inf of the answer; ``changed``: False when no candidate certified a
    larger margin than the start's (then the gains are the start's); ``evals``: margin
    evaluations used; ``rejected``: candidates the guards rejected before their norm."""

    F0: np.ndarray
    F1: np.ndarray
    H0: np.ndarray
    G: np.ndarray
    K: np.ndarray
    beta: float
    margin: float
    start_margin: float
    computed: float
    changed: bool
    evals: int
    rejected: int
    max_time_constant: float               # samples, the guard used
    time_constant: float                   # samples, of Ad + Bd F0 at the answer
    certificate: law_t.InputMargin | None = None
    trace: list[float] = field(default_factory=list)   # best screened margin after each eval

    def facts(self) -> dict:
        return {"family": "F0, G multipliers and Kalman (16) for (beta W, V)",
                "objective": "law T input margin", "method": "Nelder-Mead",
                "changed": bool(self.changed), "margin": float(self.margin),
                "start_margin": float(self.start_margin), "computed": float(self.computed),
                "beta": float(self.beta), "evals": int(self.evals),
                "rejected": int(self.rejected),
                "max_time_constant_samples": float(self.max_time_constant),
                "time_constant_samples": float(self.time_constant)}


def tune_joint(gs, W: np.ndarray | None, V: np.ndarray | None, lags: tuple[int, int], *,
               beta: float = 1.0, tune_K: bool = True, max_evals: int = DEFAULT_EVALS,
               max_time_constant: float = float("inf"),
               G_bracket: tuple[float, float] = (-np.inf, np.inf),
               start_margin: float | None = None,
               progress: Callable[[str], None] | None = None) -> JointChoice:
    """Maximise law T's input margin at ``lags`` (La, Ls) over F0, G and K (module doc).

    Parameters
    ----------
    gs : GainSet
        The start: its F0, G and K (K the Kalman gain for (beta W, V) when ``tune_K``).
    W, V : ndarray (n, n), (p, p)
        The spec's noise covariances of (16) (unused when not ``tune_K``).
    lags : (int, int)
        Law T's (La, Ls) [samples].
    beta : float
        The start's beta (``design.kalman_margin``'s choice).
    max_evals : int
        Budget in margin evaluations (>= 0; 0 returns the start).
    max_time_constant : float
        Guard on the slowest mode of Ad + Bd F0 [samples].
    G_bracket : (float, float)
        Interval every G entry must stay in (the spec's ``design.G_bracket``).
    start_margin : float, optional
        The start's certified margin, when known (else certified here).
    progress : callable, optional
        Called with a line every ``PROGRESS_EVERY`` evaluations and at the answer.
    """
    import scipy.optimize as so

    F00 = np.array(gs.F0, float)
    G00 = np.array(gs.G, float)
    lo, hi = float(G_bracket[0]), float(G_bracket[1])
    width = (hi - lo) if np.isfinite(hi - lo) else 1.0
    nF, nG = F00.size, G00.size
    nz_G = G00.ravel() != 0.0
    e0 = float(np.log10(beta))

    def build(th: np.ndarray):
        F0 = F00 * np.exp(th[:nF]).reshape(F00.shape)
        g = th[nF:nF + nG]
        G = np.where(nz_G, G00.ravel() * np.exp(g), g * width / 100.0).reshape(G00.shape)
        e = float(th[-1]) if tune_K else e0
        return F0, G, e

    def gains(F0, G, e):
        F1, H0 = servo_F1_H0(gs.Ad, gs.Bd, gs.C_track, F0)
        K = (steady_state_kalman(gs.Ad, gs.Bd, gs.C, W * 10.0 ** e, V) if tune_K
             else np.array(gs.K, float))
        return gs.replace(F0=F0, F1=F1, H0=H0, G=G, K=K)

    seen: dict[bytes, float] = {}
    cands: list[tuple[float, int, np.ndarray]] = []
    count = {"evals": 0, "rejected": 0}
    trace: list[float] = []

    def f(th: np.ndarray) -> float:
        key = np.asarray(th, float).tobytes()
        if key in seen:
            return seen[key]
        F0, G, e = build(th)
        r = 0.0
        if count["evals"] >= max_evals:
            raise _Spent
        if (np.all(np.isfinite(F0)) and np.all((G >= lo) & (G <= hi))
                and nominal_time_constant(gs.Ad, gs.Bd, F0) <= max_time_constant):
            try:
                r = law_t.screened_input_margin(gains(F0, G, e), lags)
            except (InfeasibleError, np.linalg.LinAlgError, ValueError):
                r = 0.0
            count["evals"] += 1
            cands.append((r, len(cands), np.array(th, float)))
            trace.append(max(trace[-1] if trace else 0.0, r))
            if progress and count["evals"] % PROGRESS_EVERY == 0:
                progress(f"law T joint search: {count['evals']}/{max_evals} evaluations, best "
                         f"screened margin +-{100 * trace[-1]:.2f} %")
        else:
            count["rejected"] += 1
        seen[key] = -r
        return -r

    th0 = np.zeros(nF + nG + (1 if tune_K else 0))
    if tune_K:
        th0[-1] = e0
    if max_evals > 0:
        simplex = np.vstack([th0] + [th0 + STEP * np.eye(th0.size)[i] for i in range(th0.size)])
        # the budget counts margin evaluations (not guard rejections, nor repeated points):
        # the objective raises _Spent when it is used up; maxfev bounds the rejections
        try:
            so.minimize(f, th0, method="Nelder-Mead",
                        options={"maxfev": 4 * max_evals + th0.size + 1,
                                 "initial_simplex": simplex, "xatol": 1e-4, "fatol": 1e-6})
        except _Spent:
            pass
    if start_margin is None:
        im0 = law_t.input_margin(gs, lags)
        start_margin = float(im0.margin) if im0.ok else 0.0
    r0 = -seen[th0.tobytes()] if th0.tobytes() in seen else law_t.screened_input_margin(gs, lags)
    best = (np.array(gs.F0, float), np.array(gs.G, float), e0, float(start_margin), None, r0,
            False)
    for r, _, th in sorted(cands, key=lambda c: (-c[0], c[1]))[:MAX_CERTIFY]:
        if r <= 0.0 or np.array_equal(th, th0):
            continue
        F0, G, e = build(th)
        im = law_t.input_margin(gains(F0, G, e), lags)
        if im.ok and im.margin > start_margin:
            best = (F0, G, e, float(im.margin), im, r, True)
            break
    F0, G, e, margin, im, r, changed = best
    if progress:
        progress(f"law T joint search: certified +-{100 * margin:.2f} % "
                 + ("(the start's +-" + f"{100 * start_margin:.2f} %)" if changed else
                    "(no candidate certified more than the start: gains unchanged)"))
    g = gains(F0, G, e) if changed else gs
    return JointChoice(F0=np.array(g.F0), F1=np.array(g.F1), H0=np.array(g.H0), G=np.array(g.G),
                       K=np.array(g.K), beta=10.0 ** e, margin=margin,
                       start_margin=float(start_margin), computed=float(r), changed=changed,
                       evals=count["evals"], rejected=count["rejected"],
                       max_time_constant=float(max_time_constant),
                       time_constant=nominal_time_constant(gs.Ad, gs.Bd, g.F0),
                       certificate=im, trace=trace)


class _Spent(Exception):
    """The evaluation budget is used up (ends the Nelder-Mead search)."""
