"""The Kalman gain K of law T's running loop, chosen for its certified robustness (issue 14,
item 4: synthesis for the loop that runs).

Law T's running loop is stable for every delay sequence inside its lags whatever K (with the
exact model its spectrum is the delay-free loop's and the filter's), so what a choice of K can
buy is robustness to model error. The family: K(beta) = the steady-state Kalman gain (16) for
process noise beta W and the spec's measurement noise V, beta on the grid
10^(e/2), e = -12..4 (1e-6 .. 100, beta = 1 is the spec's own filter), then beta x 10^(+-1/4)
around the best grid point: 19 evaluations, a count, not a time. The objective is law T's
input margin at the spec's lags (``lmi.law_t.input_margin``: stable for every actuator gain
error within +-r): each candidate is scored by r = 1 / ||T_u||inf as screened
(``lmi.law_t.screened_input_margin``: the peak on a refined frequency grid through SLICOT
TB05AD; equal to AB13DD's ``computed_input_margin`` to 1e-12 on the default loop, the same
choice on the default spec and the gallery's three plants, 0.5-0.9 s against 2.5-2.7 s for the whole
choice; 0 when the loop is not stable or the filter Riccati equation has no solution), and the
candidates are then certified best first until one certifies
(``input_margin``: the bounded-real matrix re-verified in numpy; its r is a little below the
scored one, the bound being 1.01 x the peak or more), at most MAX_CERTIFY of them, then the
spec's own filter (beta = 1); when none certifies, the spec's own filter is kept and nothing
is claimed. Ties keep the beta
nearest 1 (the spec's noise model).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import InfeasibleError
from ..lmi import law_t
from ..lti.kalman import steady_state_kalman

#: the grid of beta: 10^(e/2), e = -12..4; then the best x 10^(+-1/4)
GRID_EXPONENTS = tuple(e / 2 for e in range(-12, 5))
REFINE = (-0.25, 0.25)
#: candidates certified at most, best computed margin first (each try solves up to 18 Riccati
#: equations): a count, so that a plant whose certificates fail costs a bounded time
MAX_CERTIFY = 6


@dataclass
class KalmanChoice:
    """beta chosen, its K (n, p) and CERTIFIED margin r; ``scores``: (log10 beta, scored
    r = 1 / ||T_u||inf, not certified) of every candidate in order; ``spec_margin``: the scored
    r of the
    spec's own filter (beta = 1); ``certified`` False: none of the MAX_CERTIFY best candidates
    certified, and K is the spec's own filter (margin 0); ``certificate``: the chosen K's
    ``lmi.law_t.InputMargin`` (None when not certified)."""

    beta: float
    K: np.ndarray
    margin: float
    spec_margin: float
    scores: list[tuple[float, float]] = field(default_factory=list)
    certified: bool = True
    certificate: law_t.InputMargin | None = None     # the chosen K's, when certified
    score: str = "lmi.law_t.screened_input_margin"   # what ranked the candidates

    def facts(self) -> dict:
        return {"family": "Kalman (16) for (beta W, V)", "objective": "law T input margin",
                "beta": float(self.beta), "margin": float(self.margin),
                "certified": bool(self.certified),
                # the *_computed figures: as scored (``score``), not certified
                "score": self.score,
                "spec_margin_computed": float(self.spec_margin),
                "log10_beta_tried": [s[0] for s in self.scores],
                "margins_computed": [s[1] for s in self.scores]}


def choose_kalman_for_law_t(gs, W: np.ndarray, V: np.ndarray, lags: tuple[int, int], *,
                            score: Callable | None = None) -> KalmanChoice:
    """The K of the family (module doc) with the largest certified input margin of law T at
    ``lags`` (La, Ls) for the gains ``gs`` (F0, G, F1 as they are). ``score(gains, lags)``
    ranks the candidates (default ``law_t.screened_input_margin``; ``law_t.computed_input_margin``
    is AB13DD, 6-14 times dearer); the answer is certified whichever ranks."""
    score_of = law_t.screened_input_margin if score is None else score
    score_name = f"{score_of.__module__.rsplit('.', 1)[-1]}.{score_of.__name__}"
    W, V = np.asarray(W, float), np.asarray(V, float)
    cache: dict[float, tuple[float, np.ndarray | None]] = {}

    def score(e: float) -> float:
        if e not in cache:
            try:
                K = steady_state_kalman(gs.Ad, gs.Bd, gs.C, W * 10.0 ** e, V)
            except InfeasibleError:
                cache[e] = (0.0, None)
            else:
                cache[e] = (score_of(gs.replace(K=K), lags), K)
        return cache[e][0]

    def ranked() -> list[float]:
        # largest margin first; ties: the exponent nearest 0 (beta nearest 1), then the smaller
        return sorted(cache, key=lambda e: (-cache[e][0], abs(e), e))

    for e in GRID_EXPONENTS:
        score(e)
    e0 = ranked()[0]
    for d in REFINE:
        score(e0 + d)
    scores = [(float(k), float(v[0])) for k, v in cache.items()]
    top = ranked()[:MAX_CERTIFY]
    for e in top + ([0.0] if 0.0 not in top else []):   # then the spec's own filter
        r, K = cache[e]
        if r <= 0.0 or K is None:
            continue
        im = law_t.input_margin(gs.replace(K=K), lags)
        if im.ok:
            return KalmanChoice(10.0 ** e, K, float(im.margin), cache[0.0][0], scores,
                                certificate=im, score=score_name)
    # none certifies: the spec's own filter, with no certified margin (the caller warns)
    K = cache[0.0][1]
    if K is None:
        raise InfeasibleError("the filter Riccati equation of (16) has no stabilising solution "
                              "for the spec's (W, V)")
    return KalmanChoice(1.0, K, 0.0, cache[0.0][0], scores, certified=False, score=score_name)
