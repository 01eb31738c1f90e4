"""The paper's GRU cell, eq. (21)-(25), in numpy (float64), plus the reference window forward.

    r[k]     = sigma(W_r R[k] + U_r h[k-1] + b_r)                      (21)
    z[k]     = sigma(W_z R[k] + U_z h[k-1] + b_z)                      (22)
    h~[k]    = tanh (W_h R[k] + U_h (r[k] * h[k-1]) + b_h)             (23)
    h[k]     = z[k] * h[k-1] + (1 - z[k]) * h~[k]                      (24)
    y_GRU[k] = V h[k] + c                                              (25)

The reset gate multiplies the previous hidden state *before* the recurrent matmul U_h. This is
not ``torch.nn.GRU`` (which computes ``r * (U_h h + b_hn)``, i.e. the reset *after* the matmul,
like Keras' ``reset_after=True``); see :mod:`wncs_design.rtt.train`.

Shapes: ``n_lags`` inputs (5: R[k] = [RTT[k-1], ..., RTT[k-5]], newest first), ``hidden`` units.
The model works on *scaled* RTTs ``x = (RTT_ms - offset) / scale``; ``y`` is scaled the same way.

Fused layout used by the fast paths (row-vector convention, ``h @ U``):
``W_rzh`` (n_lags, 3*hidden) = [W_r; W_z; W_h]^T, ``b_rzh`` (3*hidden,),
``U_rz`` (hidden, 2*hidden) = [U_r; U_z]^T, ``U_hT`` (hidden, hidden) = U_h^T.
"""

from __future__ import annotations

import numpy as np

from ..formats.predictor import GruParams


def sigmoid(a: np.ndarray) -> np.ndarray:
    """Logistic function, overflow-free: sigma(a) = (1 + tanh(a/2)) / 2."""
    return 0.5 * (1.0 + np.tanh(0.5 * a))


def gru_step(p: GruParams, R: np.ndarray, h_prev: np.ndarray) -> np.ndarray:
    """One step of eq. (21)-(24), written literally (reference; not the fast path).

    R : (n_lags,) input vector; h_prev : (hidden,) -> h : (hidden,).
    """
    r = sigmoid(p.W_r @ R + p.U_r @ h_prev + p.b_r)                 # (21)
    z = sigmoid(p.W_z @ R + p.U_z @ h_prev + p.b_z)                 # (22)
    h_tilde = np.tanh(p.W_h @ R + p.U_h @ (r * h_prev) + p.b_h)     # (23)
    return z * h_prev + (1.0 - z) * h_tilde                         # (24)


def gru_output(p: GruParams, h: np.ndarray) -> np.ndarray:
    """Eq. (25): y = V h + c; h (..., hidden) -> y (...)."""
    return h @ p.V + p.c


def gru_window(p: GruParams, X: np.ndarray) -> float:
    """y_GRU at the end of one window: h starts at 0 and runs over the tau inputs (reference).

    X : (tau, n_lags), rows in time order (oldest first), each row newest-lag-first.
    """
    h = np.zeros(p.hidden)
    for R in X:
        h = gru_step(p, R, h)
    return float(gru_output(p, h))


def gru_window_batch(p: GruParams, X: np.ndarray) -> np.ndarray:
    """Vectorised :func:`gru_window` over a batch of windows: X (B, tau, n_lags) -> y (B,).

    Same arithmetic as the fast runtime path (fused gates, row-vector matmuls); used by the
    tests (numpy vs torch) and by the offline evaluation of one-step predictions.
    """
    X = np.asarray(X, dtype=np.float64)
    B, tau, _ = X.shape
    n = p.hidden
    P = X @ p.W_rzh + p.b_rzh                      # (B, tau, 3n) input projections
    h = np.zeros((B, n))
    for t in range(tau):
        h = _fused_step(p, P[:, t], h)
    return gru_output(p, h)


def _fused_step(p: GruParams, P: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Eq. (21)-(24) with fused gates: P (..., 3n) = W R + b, h (..., n) -> new h."""
    n = p.hidden
    g = sigmoid(h @ p.U_rz + P[..., : 2 * n])
    r, z = g[..., :n], g[..., n:]
    h_tilde = np.tanh((r * h) @ p.U_hT + P[..., 2 * n:])
    return h_tilde + z * (h - h_tilde)


def lag_matrix(x: np.ndarray, n_lags: int = 5) -> np.ndarray:
    """Input vectors R[k] = [x[k-1], ..., x[k-n_lags]] for k = n_lags .. len(x).

    Returns (len(x) - n_lags + 1, n_lags); row i is R[i + n_lags] (newest lag first). The last row
    (k = len(x)) is the input for predicting the sample after the end of ``x``.
    """
    x = np.asarray(x, dtype=np.float64)
    N = len(x)
    if N < n_lags:
        raise ValueError(f"need at least {n_lags} samples, got {N}")
    idx = np.arange(n_lags, N + 1)[:, None] - 1 - np.arange(n_lags)[None, :]
    return x[idx]
