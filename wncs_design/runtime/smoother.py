"""Scalar Kalman smoothing of the H-step predictions, eq. (27)-(29), and rounding (30).

    K[k]          = (p[k-1] + r) / (p[k-1] + r + q)                         (27)
    yhat[k+H]     = yhat[k+H-1] + K[k] (y_GRU[k+H] - yhat[k+H-1])           (28)
    p[k]          = (1 - K[k]) (p[k-1] + r)                                 (29)
    H^_k          = Round(yhat[k+H] / h)                                    (30)

Printed as in the paper: r = 0.05 is added to p in the time update and q = 20 sits in the gain's
denominator (the text calls r the measurement and q the process covariance; the formulas are
what is implemented). Only the ratio r/q sets the gain: the steady state is K = 0.0488.
Section V-C: the horizon is floored at the constant delay of 5 samples (H^_k = 5 when smaller).

Initialization: yhat starts at the first prediction, p at 0. Round is half-up (floor(x + 0.5)).
Values in ms, h in ms; the smoother is vectorised over nodes.
"""

from __future__ import annotations

import numpy as np

R_PAPER = 0.05
Q_PAPER = 20.0
FLOOR_SAMPLES = 5


def steady_state_gain(r: float = R_PAPER, q: float = Q_PAPER) -> float:
    """Fixed point of (27)/(29): P = p + r solves P^2 - r P - r q = 0, K = P / (P + q)."""
    P = 0.5 * (r + np.sqrt(r * r + 4.0 * r * q))
    return float(P / (P + q))


def round_to_samples(y_ms: np.ndarray | float, h_ms: float = 5.0,
                     floor: int | None = FLOOR_SAMPLES) -> np.ndarray:
    """Eq. (30) plus the Section V-C floor: max(floor, Round(y / h)), half-up, as int64."""
    H = np.floor(np.asarray(y_ms, dtype=np.float64) / h_ms + 0.5).astype(np.int64)
    return np.maximum(H, floor) if floor is not None else H


class KalmanSmoother:
    """Eq. (27)-(29) for M independent scalar sequences (one per node)."""

    def __init__(self, n: int = 1, r: float = R_PAPER, q: float = Q_PAPER) -> None:
        if not (r >= 0 and q > 0):
            raise ValueError(f"need r >= 0 and q > 0, got r={r}, q={q}")
        self.r, self.q = float(r), float(q)
        self.n = int(n)
        self.reset()

    def reset(self) -> None:
        self.p = np.zeros(self.n)
        self.yhat = np.zeros(self.n)
        self.started = False

    def update(self, y: np.ndarray | float) -> np.ndarray:
        """Feed y_GRU[k+H] (M,), return yhat[k+H] (M,)."""
        y = np.asarray(y, dtype=np.float64).reshape(self.n)
        if not self.started:
            self.yhat = y.copy()
            self.started = True
            return self.yhat.copy()
        pr = self.p + self.r
        K = pr / (pr + self.q)                        # (27)
        self.yhat = self.yhat + K * (y - self.yhat)   # (28)
        self.p = (1.0 - K) * pr                       # (29)
        return self.yhat.copy()


def smooth_sequence(y: np.ndarray, r: float = R_PAPER, q: float = Q_PAPER) -> np.ndarray:
    """Apply (27)-(29) along axis 0 of y (T,) or (T, M); same start as :class:`KalmanSmoother`."""
    y = np.asarray(y, dtype=np.float64)
    flat = y.reshape(len(y), -1)
    ks = KalmanSmoother(flat.shape[1], r, q)
    out = np.empty_like(flat)
    for t in range(len(flat)):
        out[t] = ks.update(flat[t])
    return out.reshape(y.shape)
