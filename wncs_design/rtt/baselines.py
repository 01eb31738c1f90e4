"""Baseline RTT predictors for the same task as the GRU rollout (numpy, offline, vectorised).

Task: at tick t the newest measured sample is x[t] (the paper's RTT[k-1], k = t + 1); predict
x[t + lead] with lead = H + 1 (the paper's y_GRU[k+H]). Every function returns pred (N,) with
pred[t] the prediction made at tick t (NaN where it is undefined).

- persistence: x[t].
- RFC 6298 SRTT (alpha = 1/8): SRTT <- (1 - alpha) SRTT + alpha x[t], started at x[0]; the
  smoothed RTT is the prediction for every horizon (TCP's estimator).
- linear AR on the same 5 lags: least squares x[t] = a0 + sum_i a_i x[t-i] on the training
  part, rolled out H + 1 times feeding each prediction back as the newest lag (as the GRU).
- Markov chain: states are the delays in samples (round(x / h), capped), the transition matrix
  is counted on the training part (with a small self-transition prior), the prediction is the
  conditional mean E[x[t + lead] | state of x[t]] = (P^lead m)[s], m the mean RTT per state.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from ..formats.predictor import BaselineModel
from ..runtime.gru_cell import lag_matrix

RFC6298_ALPHA = 1.0 / 8.0


def persistence(x: np.ndarray, lead: int) -> np.ndarray:  # noqa: ARG001 (baseline interface)
    return np.asarray(x, dtype=np.float64).copy()


def srtt_rfc6298(x: np.ndarray, lead: int,  # noqa: ARG001 (baseline interface)
                 alpha: float = RFC6298_ALPHA) -> np.ndarray:
    """SRTT of RFC 6298 (2.2)-(2.3): first SRTT = R, then (1 - alpha) SRTT + alpha R'."""
    x = np.asarray(x, dtype=np.float64)
    zi = np.array([(1.0 - alpha) * x[0]])
    y, _ = lfilter([alpha], [1.0, -(1.0 - alpha)], x, zi=zi)
    return y


class LinearAR:
    """x[t] = a0 + sum_{i=1..L} a_i x[t-i], least squares; rolled out like the GRU."""

    def __init__(self, n_lags: int = 5) -> None:
        self.n_lags = n_lags
        self.coef: np.ndarray | None = None

    def fit(self, x: np.ndarray) -> LinearAR:
        x = np.asarray(x, dtype=np.float64)
        R = lag_matrix(x, self.n_lags)[:-1]            # R[k] for k = L .. N-1
        A = np.column_stack([np.ones(len(R)), R])
        self.coef, *_ = np.linalg.lstsq(A, x[self.n_lags:], rcond=None)
        return self

    def predict(self, x: np.ndarray, lead: int) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        L = self.n_lags
        out = np.full(len(x), np.nan)
        if len(x) < L:
            return out
        lags = lag_matrix(x, L)                         # row j: [x[t], .., x[t-L+1]], t = L-1+j
        a0, a = self.coef[0], self.coef[1:]
        for _ in range(lead):
            y = a0 + lags @ a
            lags = np.column_stack([y, lags[:, :-1]])
        out[L - 1:] = y
        return out

    def to_model(self, name: str, h_ms: float = 5.0, **kw) -> BaselineModel:
        """The fitted coefficients as a predictor-file node (kind "ar")."""
        return BaselineModel(name=name, kind="ar", arrays={"coef": self.coef},
                             sample_period_ms=h_ms, **kw)


class MarkovChain:
    """First-order Markov chain on delays in samples; conditional-mean lead-step prediction."""

    def __init__(self, h_ms: float = 5.0, max_state: int = 100, prior: float = 1e-3) -> None:
        self.h_ms, self.max_state, self.prior = h_ms, max_state, prior
        self.P: np.ndarray | None = None
        self.mean: np.ndarray | None = None

    def _state(self, x: np.ndarray) -> np.ndarray:
        return np.clip(np.floor(np.asarray(x) / self.h_ms + 0.5), 0, self.max_state).astype(int)

    def fit(self, x: np.ndarray) -> MarkovChain:
        x = np.asarray(x, dtype=np.float64)
        S = self.max_state + 1
        s = self._state(x)
        C = np.zeros((S, S))
        np.add.at(C, (s[:-1], s[1:]), 1.0)
        C += self.prior * np.eye(S)
        self.P = C / C.sum(axis=1, keepdims=True)
        cnt = np.bincount(s, minlength=S).astype(float)
        tot = np.bincount(s, weights=x, minlength=S)
        center = np.arange(S) * self.h_ms
        self.mean = np.where(cnt > 0, tot / np.maximum(cnt, 1), center)
        return self

    def predict(self, x: np.ndarray, lead: int) -> np.ndarray:
        v = np.linalg.matrix_power(self.P, lead) @ self.mean
        return v[self._state(x)]

    def to_model(self, name: str, h_ms: float = 5.0, **kw) -> BaselineModel:
        """The fitted chain as a predictor-file node (kind "markov")."""
        return BaselineModel(name=name, kind="markov", arrays={"P": self.P, "mean": self.mean},
                             attrs={"state_ms": self.h_ms}, sample_period_ms=h_ms, **kw)


def baseline_predictions(x: np.ndarray, lead: int, fit_end: int, h_ms: float = 5.0,
                         n_lags: int = 5) -> dict[str, np.ndarray]:
    """All baselines on series x; the fitted ones (AR, Markov) use x[:fit_end] only."""
    ar = LinearAR(n_lags).fit(x[:fit_end])
    mc = MarkovChain(h_ms).fit(x[:fit_end])
    return {
        "persistence": persistence(x, lead),
        "rfc6298_srtt": srtt_rfc6298(x, lead),
        "linear_ar5": ar.predict(x, lead),
        "markov_chain": mc.predict(x, lead),
    }
