"""The widest RTT band law T certifies with a required robustness (issue 14, item 4: maximise the
certified band of the running loop; ``deployment.t_rtt_max: auto``).

Law T's running loop is certified for every delay sequence inside its lags (La, Ls) whatever
their size (``lmi.law_t``): the band is a choice, and what a wider band costs is robustness,
because the controller predicts the unstable plant over La + Ls + L - 1 steps. Measured on the
default spec (the best K of the Kalman family at each R, screened margins): R = 0: +-38.5 %,
10: +-26.2 %, 20: +-18.0 %, 30: +-12.3 %, 40: +-8.5 %, 50: +-5.8 %, 60: +-4.0 %, 80: +-1.9 %
(``benchmarks/bench_law_t_joint.py --band``). So the band is chosen as the largest R (both
links, lags ``runtime.lawt.lags_for_box(R, R)``) whose certified input margin is at least the
spec's ``deployment.min_margin``:

1. the score of R: the best screened margin (``lmi.law_t.screened_input_margin``) over the
   Kalman family's grid (``design.kalman_margin.GRID_EXPONENTS``; the spec's own K alone with
   ``deployment.kalman: spec``);
2. the search takes the score to fall with R (as measured above): R = 0 first (when even it
   misses the margin nothing is chosen), then R = 1, 2, 4, ... up to ``cap`` to the first R that
   misses, then bisection: about 2 log2(cap) scores, a count;
3. the answer is then certified (``kalman_margin.choose_kalman_for_law_t`` at its lags, or
   ``law_t.input_margin`` for the spec's K); when the certified margin (a little below the
   screened one) misses ``min_margin``, R steps down, at most ``MAX_STEP_DOWN`` times.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import InfeasibleError
from ..lmi import law_t
from ..lti.kalman import steady_state_kalman
from ..runtime.lawt import lags_for_box
from .kalman_margin import GRID_EXPONENTS, KalmanChoice, choose_kalman_for_law_t

#: at most this many steps down from the searched R when its certificate misses the margin
MAX_STEP_DOWN = 4


@dataclass
class BandChoice:
    """R [samples, both links], law T's lags (La, Ls), the K chosen and its CERTIFIED margin
    (>= min_margin), the Kalman choice (None with the spec's K), ``curve``: every (R, score)
    the search computed, in order; ``capped``: R reached ``cap`` (a wider band may hold)."""

    R: int
    lags: tuple[int, int]
    margin: float
    min_margin: float
    cap: int
    K: np.ndarray
    certificate: law_t.InputMargin
    kalman: KalmanChoice | None = None
    curve: list[tuple[int, float]] = field(default_factory=list)
    capped: bool = False

    def facts(self) -> dict:
        return {"objective": "largest R with law T's certified input margin >= min_margin",
                "R": int(self.R), "lags": [int(x) for x in self.lags],
                "margin": float(self.margin), "min_margin": float(self.min_margin),
                "cap": int(self.cap), "capped": bool(self.capped),
                "R_scored": [int(r) for r, _ in self.curve],
                "margins_screened": [float(m) for _, m in self.curve]}


def widest_band(gs, W: np.ndarray, V: np.ndarray, *, min_margin: float, cap: int,
                tune_K: bool = True, progress: Callable[[str], None] | None = None) -> BandChoice:
    """The largest R <= ``cap`` at which law T's certified input margin is >= ``min_margin``
    (module doc), for the gains ``gs`` (F0, G, F1 as they are; K chosen per R when ``tune_K``,
    else ``gs.K``). Raises InfeasibleError when not even R = 0 reaches ``min_margin``."""
    if not 0.0 < float(min_margin) < 1.0:
        raise ValueError(f"min_margin must be in (0, 1), got {min_margin}")
    cap = int(cap)
    W = None if W is None else np.asarray(W, float)
    V = None if V is None else np.asarray(V, float)
    if tune_K:
        Ks = []
        for e in GRID_EXPONENTS:
            try:
                Ks.append(steady_state_kalman(gs.Ad, gs.Bd, gs.C, W * 10.0 ** e, V))
            except InfeasibleError:
                continue
    else:
        Ks = [np.asarray(gs.K, float)]
    scores: dict[int, float] = {}
    curve: list[tuple[int, float]] = []

    def score(R: int) -> float:
        if R not in scores:
            lags = lags_for_box(R, R)
            scores[R] = max((law_t.screened_input_margin(gs.replace(K=K), lags) for K in Ks),
                            default=0.0)
            curve.append((R, scores[R]))
            if progress:
                progress(f"law T band search: R = {R} samples, best screened margin "
                         f"+-{100 * scores[R]:.2f} %")
        return scores[R]

    def ok(R: int) -> bool:
        return score(R) >= min_margin

    if not ok(0):
        raise InfeasibleError(f"law T: no RTT band reaches the required input margin "
                              f"+-{100 * min_margin:.2f} %: even R = 0 gives "
                              f"+-{100 * scores[0]:.2f} % (deployment.min_margin)")
    lo, hi, R = 0, None, 1
    while R <= cap:
        if not ok(R):
            hi = R
            break
        lo, R = R, 2 * R
    if hi is None:
        if lo < cap and ok(cap):
            lo = cap
        elif lo < cap:
            hi = cap
    if hi is not None:
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    R = lo
    for _ in range(MAX_STEP_DOWN + 1):
        lags = lags_for_box(R, R)
        if tune_K:
            kc = choose_kalman_for_law_t(gs, W, V, lags)
            K, im, margin = kc.K, kc.certificate, kc.margin if kc.certified else 0.0
        else:
            kc, K = None, np.asarray(gs.K, float)
            im = law_t.input_margin(gs, lags)
            margin = im.margin if im.ok else 0.0
        if im is not None and margin >= min_margin:
            if progress:
                progress(f"law T band: R = {R} samples (lags {lags}), certified "
                         f"+-{100 * margin:.2f} % >= +-{100 * min_margin:.2f} %")
            return BandChoice(R=R, lags=lags, margin=float(margin), min_margin=float(min_margin),
                              cap=cap, K=K, certificate=im, kalman=kc, curve=curve,
                              capped=R >= cap)
        if R == 0:
            break
        R -= 1
    raise InfeasibleError(f"law T: the band search found R = {lo} samples by its screened "
                          f"margin, but no certificate reaches +-{100 * min_margin:.2f} % at "
                          f"R = {max(lo - MAX_STEP_DOWN, 0)}..{lo}")
