"""H-step-ahead RTT rollout of Section IV-B: a literal reference and the fast streaming engine.

Paper procedure at time k (all values scaled, see :mod:`wncs_design.runtime.gru_cell`): a buffer holds
the tau + 4 newest RTT measurements RTT[k-tau-4] .. RTT[k-1]; the GRU runs from h = 0 over the tau
input vectors R[k-tau+1] .. R[k] (R[j] = [RTT[j-1], .., RTT[j-5]]) and gives y_GRU[k], the
prediction of RTT[k]. That prediction is appended to the buffer as the newest lag (the input
R^[k] = [y_GRU[k], RTT[k-1], .., RTT[k-4]] of the next window), the window slides by one, the
GRU runs again over the last tau inputs (again from h = 0, exactly as in training) and gives
y_GRU[k+1]; repeated H times this gives y_GRU[k+H] (H + 1 window evaluations in all). With the
newest measurement called RTT[k-1], y_GRU[k+H] predicts H + 1 samples past it.

``rollout_reference`` does that literally: (H + 1) * tau GRU steps per tick and node.

``FastRollout`` gives the same numbers (to rounding, ~1e-13) with exact reuse:

* a *chain* is the GRU hidden trajectory of one window start s, started at h = 0. Every window
  start that a present or future window needs (s = k-tau+1 .. k) is kept as a chain and advanced
  by one step per tick with the newly completed input R[k]: tau chains, one batched step
  (one (tau, n) x (n, 2n) and one (tau, n) x (n, n) matmul per node, nodes stacked);
* the input projections W_* R[k] + b_* are computed once per input vector, not once per chain;
* the rollout windows j = 0..H are the H + 1 oldest chains (starts k-tau+1 .. k-tau+1+H), whose
  measured prefix is already done; only the predicted tail is computed, sequentially: step i
  (i = 1..H) advances windows i..H with the input [y_GRU[k+i-1], ...] (H (H + 1) / 2 chain
  steps in H small batched steps, instead of (H + 1) * tau);
* the sigmoid is (1 + tanh(a/2)) / 2 with the 1/2 folded into the weights (exact: a power of
  two); numpy's per-call cost dominates at these sizes, so a GRU step is 11 calls on
  preallocated buffers (see :class:`FastRollout`), in float64 or float32.

Startup: the first sample fills the whole history (the RTT is taken as constant before it).
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence

import numpy as np
from numpy.typing import DTypeLike

from .gru_cell import GruParams, gru_window, lag_matrix

DEFAULT_HORIZON = 7


def rollout_reference(p: GruParams, buffer: np.ndarray, horizon: int = DEFAULT_HORIZON,
                      tau: int = 50) -> np.ndarray:
    """Literal Section IV-B rollout. buffer: the tau + n_lags - 1 newest scaled RTTs, oldest first.

    Returns y (horizon + 1,): y_GRU[k], .., y_GRU[k+horizon] (scaled units).
    """
    L = p.n_lags
    seq = list(np.asarray(buffer, dtype=np.float64))
    if len(seq) != tau + L - 1:
        raise ValueError(f"buffer must hold tau + {L - 1} = {tau + L - 1} samples, got {len(seq)}")
    ys = []
    for _ in range(horizon + 1):
        X = lag_matrix(np.array(seq[-(tau + L - 1):]), L)      # (tau, L): R[k-tau+1] .. R[k]
        y = gru_window(p, X)
        ys.append(y)
        seq.append(y)                                           # the prediction as newest lag
    return np.array(ys)


# Pre-activation of the constant column in the candidate: tanh(40) is 1.0 exactly in float32
# and float64, so the column stays 1 through (23)-(24) (see FastRollout).
_ONE_PRE = 40.0


class FastRollout:
    """Streaming Section IV-B rollout for M stacked nodes (same hidden size, n_lags and tau).

    ``step(x)`` takes the newest measured sample of every node, x (M,) in *scaled* units, and
    returns the rollout y (M, horizon + 1) = y_GRU[k], .., y_GRU[k+horizon] (scaled, float64).
    ``dtype`` is the arithmetic: float64 gives the numbers of :func:`rollout_reference` to
    ~1e-13; float32 halves the matmul cost and makes tanh ~4x cheaper, at ~1e-6 (scaled units)
    from the float64 result (figures: ``tests/test_rtt*.py``, ``benchmarks/bench_rtt.py``).

    A batched GRU step of B rows is 11 numpy calls on contiguous buffers, whatever B
    (the tau chains, or the H + 1 rollout rows), because numpy's per-call cost (1-5 us, more
    for strided or broadcast operands) dominates at these sizes:

    * hidden states carry an extra constant column 1, and the recurrent weights an extra row
      that receives the step's input projection W_g R + b_g (one small matmul), so the gate
      and candidate matmuls include the input and bias; no broadcast adds;
    * the extra column keeps its value by construction: its gate pre-activations are 0 (so
      1 + tanh = 1) and its candidate pre-activation is 40 (tanh = 1.0 exactly, so h - h~ = 0);
    * arrays are gate-major (gate, ...) so r and z are contiguous blocks; the rollout tail is
      row-major (row, node, column) with the windows in reverse order, so the rows still
      running at predicted step i are a contiguous prefix (the matmuls take strided views);
    * every array and view is made once in ``__init__``; all writes are in place.

    Where the time goes (paper settings, 2 nodes, float32, 2-core VM; bench_rtt.py): the tau
    chains' step ~200 us (~120 us of it matmuls near the machine's ~40 GMAC/s), the H
    predicted steps ~40 us each, mostly the small matmuls (OpenBLAS repacks the weights on
    every call) and ~1-2 us per numpy call.
    """

    def __init__(self, params: Sequence[GruParams], tau: int = 50,
                 horizon: int = DEFAULT_HORIZON, dtype: DTypeLike = np.float64) -> None:
        if not params:
            raise ValueError("need at least one node")
        n, L = params[0].hidden, params[0].n_lags
        if any(p.hidden != n or p.n_lags != L for p in params):
            raise ValueError("stacked nodes must share hidden size and n_lags")
        if not 0 <= horizon < tau:
            raise ValueError(f"horizon must be in [0, tau), got {horizon}")
        dt = np.dtype(dtype)
        if dt not in (np.dtype(np.float64), np.dtype(np.float32)):
            raise ValueError(f"dtype must be float64 or float32, got {dt}")
        M, T, H = len(params), int(tau), int(horizon)
        self.M, self.n, self.L, self.tau, self.horizon, self.dtype = M, n, L, T, H, dt
        n1, R = n + 1, H + 1
        # Weights (float64, rounded once to dt), row-vector convention h @ U, gates g = r, z, h~.
        # sigma(a) = (1 + tanh(a/2)) / 2: the 1/2 inside tanh is folded into the r and z
        # weights, and r h = (1 + t_r) h / 2 has its 1/2 folded into U_h (exact: powers of 2).
        U = np.zeros((3, M, n1, n1))              # [U_g^T; row n: W_g R + b_g], column n: 0
        W = np.zeros((3, M, L, n1))               # W_g^T, input lags newest first
        b = np.zeros((3, M, 1, n1))
        for m, p in enumerate(params):
            U[0, m, :n, :n], U[1, m, :n, :n], U[2, m, :n, :n] = p.U_r.T, p.U_z.T, p.U_h.T
            W[0, m, :, :n], W[1, m, :, :n], W[2, m, :, :n] = p.W_r.T, p.W_z.T, p.W_h.T
            b[:, m, 0, :n] = np.stack([p.b_r, p.b_z, p.b_h])
        U *= 0.5
        W[:2] *= 0.5
        b[:2] *= 0.5
        b[2, :, 0, n] = _ONE_PRE
        c = np.array([p.c for p in params])
        self._V = np.zeros((M, n1), dt)
        self._V[:, :n] = np.stack([p.V for p in params])
        self._c = c.astype(dt)[:, None]
        # measured step: input row [x_{k-1}, .., x_{k-L}, 1], weights [W; b]
        self._Um = U.astype(dt)
        self._Wm = np.concatenate([W, b], axis=2).astype(dt)              # (3, M, L+1, n1)
        self._R = np.zeros((1, M, 1, L + 1), dt)
        self._R[..., L] = 1.0
        # chain states (M, T+1, n1): row j = window start k-T+1+j, row T a fresh h = 0 chain,
        # column n = 1. Two buffers, swapped each tick (the old one receives the new states).
        self._S = (np.zeros((M, T + 1, n1), dt), np.zeros((M, T + 1, n1), dt))
        for S in self._S:
            S[..., n] = 1.0
        self._G = np.empty((2, M, T, n1), dt)     # 1 + tanh(a_g / 2) = 2 r, 2 z
        self._Q = np.empty((M, T, n1), dt)        # [2 r h, 1]
        self._cur = 0
        # rollout tail: row j continues chain j (windows j = 0..H). E holds
        # [u_H, .., u_1, u_0, x_{k-1}, .., x_{k-L+1}, 1] with u_j = y_GRU[k+j] - c (the output
        # bias c is folded into the tail's input bias); predicted step i reads E[:, H+1-i:]
        # (length L + i) = [R^_i - c on predicted lags, i - 1 unused lags, 1] with weights
        # [W; 0; b_i], b_i = b + c * (sum of W over the predicted lags of step i).
        self._Ut = self._Um           # shared: every step writes its own bias rows first
        self._E = np.zeros((M, H + L + 1), dt)
        self._E[:, -1] = 1.0
        self._Wt = []
        for i in range(1, H + 1):
            Wi = np.zeros((3, M, L + i, n1))
            Wi[:, :, :L] = W
            Wi[:, :, -1:] = b + c[None, :, None, None] * W[:, :, : min(i, L)].sum(
                axis=2, keepdims=True)
            self._Wt.append(Wi.astype(dt))
        self._Hw = np.empty((R, M, n1), dt)
        self._Gt = np.empty((2, R, M, n1), dt)
        self._Qt = np.empty((R, M, n1), dt)
        self._At = np.empty((R, M, n1), dt)
        self._make_views()
        self.started = False

    def _make_views(self) -> None:
        """Every slice used per tick, made once (a view costs ~0.2 us; a tick uses ~100)."""
        n, T, H, L = self.n, self.tau, self.horizon, self.L
        Um, Ut, G, Gt = self._Um, self._Ut, self._G, self._Gt
        self._R_old, self._R_shift = self._R[0, :, 0, : L - 1], self._R[0, :, 0, 1:L]
        self._R_new = self._R[0, :, 0, 0]
        self._E_lags = self._E[:, H + 1:H + L]
        # per step: (input row, input weights, bias rows out, gate weights, U_h weights,
        #  h as matmul operand, h, G as matmul out, G, 2r, 2z, Q as operand, Q, A as out, A, D)
        G, Q = self._G, self._Q
        self._meas = tuple(
            (self._R, self._Wm, Um[:, :, n:], Um[:2], Um[2], self._S[c][None, :, 1:],
             self._S[c][:, 1:], G, G, G[0], G[1], Q, Q, self._S[1 - c][:, :T],
             self._S[1 - c][:, :T], Q)     # D reuses Q (consumed by then)
            for c in (0, 1))
        self._starts = tuple(self._S[1 - c][:, H::-1].transpose(1, 0, 2) for c in (0, 1))
        # tail arrays are row-major over (row, node, column) with row q = window H - q, so the
        # rows still running at predicted step i (windows i..H) are the contiguous prefix
        # [:H+1-i]; the matmuls see (node, row, column) transposed views (BLAS takes strides)
        Hw, Gt, Qt, At = self._Hw, self._Gt, self._Qt, self._At
        tail = []
        for i in range(1, H + 1):
            r = H + 1 - i
            tail.append((Hw[H + 1 - i], self._E[:, H + 1 - i],
                         (self._E[None, :, None, H + 1 - i:], self._Wt[i - 1], Ut[:, :, n:],
                          Ut[:2], Ut[2], Hw[:r].transpose(1, 0, 2)[None], Hw[:r],
                          Gt[:, :r].transpose(0, 2, 1, 3), Gt[:, :r], Gt[0, :r], Gt[1, :r],
                          Qt[:r].transpose(1, 0, 2), Qt[:r], At[:r].transpose(1, 0, 2), At[:r],
                          Qt[:r])))
        self._tail = tuple(tail)
        self._Hw_last, self._E_last, self._E_out = Hw[0], self._E[:, 0], self._E[:, H::-1]

    # -------------------------------------------------------------------------------- internals
    @staticmethod
    def _gru(v, inplace: bool) -> None:
        """One batched GRU step (21)-(24) with the views v (see ``_make_views``)."""
        Rin, Win, Pout, Ug, Uh, h_mm, h, G_mm, G, Gr, Gz, Q_mm, Q, A_mm, A, D = v
        np.matmul(Rin, Win, out=Pout)      # W_g R + b_g -> last row of the U_g (r, z halved)
        np.matmul(h_mm, Ug, out=G_mm)      # a_r / 2, a_z / 2
        np.tanh(G, out=G)
        G += 1.0                           # 2 r, 2 z   (21)-(22)
        np.multiply(Gr, h, out=Q)          # 2 r h: the reset before U_h
        np.matmul(Q_mm, Uh, out=A_mm)      # W_h R + U_h (r h) + b_h   (U_h / 2 stored)
        np.tanh(A, out=A)                  # h~   (23)
        np.subtract(h, A, out=D)
        D *= Gz
        D *= 0.5
        if inplace:
            np.add(A, D, out=h)            # h = h~ + z (h - h~)   (24)
        else:
            A += D                         # the new states, in the other buffer

    def _measured_step(self, x: np.ndarray) -> None:
        """Advance the T chains with the measured input R[k] = [x, older lags]."""
        self._R_shift[...] = self._R_old   # overlapping slices: numpy copies via a buffer
        self._R_new[...] = x
        self._gru(self._meas[self._cur], False)
        self._cur ^= 1

    def _prime(self, x: np.ndarray) -> None:
        self._R[..., : self.L] = x[None, :, None, None]
        for S in self._S:
            S[..., : self.n] = 0.0
        for _ in range(self.tau - 1):
            self._measured_step(x)
        self.started = True

    # -------------------------------------------------------------------------------- API
    def step(self, x: np.ndarray) -> np.ndarray:
        """Feed the newest measured scaled sample per node (M,); return y (M, horizon + 1)."""
        x = np.asarray(x, dtype=np.float64).reshape(self.M)
        if not self.started:
            self._prime(x)
        self._measured_step(x)
        V, gru = self._V, self._gru
        self._Hw[...] = self._starts[1 - self._cur]   # the H + 1 oldest chains, measured part
        self._E_lags[...] = self._R_old
        for h_prev, u_prev, v in self._tail:
            np.vecdot(h_prev, V, out=u_prev)          # y_GRU[k+i-1] - c   (25)
            gru(v, True)
        np.vecdot(self._Hw_last, V, out=self._E_last)
        return (self._E_out + self._c).astype(np.float64)


def _zeros64(shape: tuple[int, ...]) -> np.ndarray:
    """float32 zeros whose first element is 64-byte aligned (a cache line, one AVX-512 vector).

    numpy only guarantees 16 bytes; the kernel's 64-byte vector loads on 16-byte aligned
    buffers straddle two cache lines, which cost about 15 % of a tick (bench_rtt.py)."""
    size = int(np.prod(shape))
    buf = np.zeros(size + 16, np.float32)
    off = (-buf.ctypes.data % 64) // buf.itemsize
    return buf[off:off + size].reshape(shape)


#: CPU flags (/proc/cpuinfo) of x86-64-v4, the target of ``_gru_v4`` (gcc's -march=x86-64-v4)
V4_FLAGS = frozenset("avx512f avx512bw avx512cd avx512dq avx512vl avx2 avx fma bmi2 f16c movbe "
                     "xsave sse4_1 sse4_2 ssse3 popcnt".split())


def cpu_has_v4(cpuinfo: str) -> bool:
    """Whether a /proc/cpuinfo text lists every x86-64-v4 feature (all CPUs of it)."""
    rows = [ln.split(":", 1)[1].split() for ln in cpuinfo.splitlines()
            if ln.startswith("flags") and ":" in ln]
    return bool(rows) and all(V4_FLAGS <= set(r) for r in rows)


def kernel():
    """The compiled rollout module for this CPU: ``_gru_v4`` where the CPU has x86-64-v4
    (checked in /proc/cpuinfo), else the baseline ``_gru``; ImportError when neither was built."""
    try:
        with open("/proc/cpuinfo") as f:
            v4 = cpu_has_v4(f.read())
    except OSError:
        v4 = False
    if v4:
        try:
            return importlib.import_module(f"{__package__}._gru_v4")
        except ImportError:
            pass
    # by name: ``from . import _gru`` reads (to grimp) as an import of this package's __init__,
    # a false import cycle (tests/test_layers.py)
    return importlib.import_module(f"{__package__}._gru")


def compiled_available() -> bool:
    """Whether the compiled rollout ``wncs_design.runtime._gru`` was built (see ``setup.py``)."""
    try:
        kernel()
    except ImportError:
        return False
    return True


class CompiledRollout:
    """:class:`FastRollout`'s algorithm, float32, as one compiled call per tick (``_gru.c``).

    Same interface (``step(x) -> y (M, horizon + 1)`` in scaled units, ``started``) and the same
    numbers to float32 rounding (~1e-6 scaled units from :func:`rollout_reference`; tested in
    ``tests/test_rtt.py``). The per-tick cost is the arithmetic (about 7 M multiply-adds at the
    paper's settings for 2 nodes) instead of ~100 numpy calls: figures in
    ``benchmarks/bench_rtt.py``. Raises ImportError when the extension was not built.
    """

    dtype = np.dtype(np.float32)

    def __init__(self, params: Sequence[GruParams], tau: int = 50,
                 horizon: int = DEFAULT_HORIZON, *, kernel=None) -> None:
        _gru = globals()["kernel"]() if kernel is None else kernel

        if not params:
            raise ValueError("need at least one node")
        n, L = params[0].hidden, params[0].n_lags
        if any(p.hidden != n or p.n_lags != L for p in params):
            raise ValueError("stacked nodes must share hidden size and n_lags")
        if not 0 <= horizon < tau or horizon > 63 or L > 32:
            raise ValueError(f"need 0 <= horizon < tau, horizon <= 63, n_lags <= 32; got "
                             f"horizon={horizon}, tau={tau}, n_lags={L}")
        M, T, H = len(params), int(tau), int(horizon)
        NP = -(-n // 64) * 64
        self.M, self.n, self.L, self.tau, self.horizon = M, n, L, T, H
        self._dims = (M, n, NP, L, T, H)
        rup = lambda a: -(-a // 16) * 16  # noqa: E731
        wsz = rup(n * 2 * NP + n * NP + (L + 1) * 3 * NP + NP + 1)
        self._W = _zeros64((M, wsz))
        for m, p in enumerate(params):
            w = self._W[m]
            Wrz = np.zeros((n, 2 * NP))
            Wrz[:, :n], Wrz[:, NP:NP + n] = p.U_r.T, p.U_z.T
            Uh = np.zeros((n, NP))
            Uh[:, :n] = p.U_h.T
            o = 0
            for Wg in (Wrz, Uh):          # panel-major (N / 64, K, 64), see _gru.c gemm
                size = Wg.size
                w[o:o + size] = Wg.reshape(n, -1, 64).transpose(1, 0, 2).reshape(-1)
                o += size
            Win = w[o:o + (L + 1) * 3 * NP].reshape(L + 1, 3 * NP)
            for g, (Wg, bg) in enumerate(((p.W_r, p.b_r), (p.W_z, p.b_z), (p.W_h, p.b_h))):
                Win[:L, g * NP:g * NP + n] = Wg.T
                Win[L, g * NP:g * NP + n] = bg
            o += (L + 1) * 3 * NP
            w[o:o + n] = p.V
            w[o + NP] = p.c
        self._S = _zeros64((M, T * 3 * NP + rup(L)))
        self._meta = np.zeros(4, np.int32)     # ring head, started, prepared, tail (see _gru.c)
        self._scratch = _zeros64((T * 3 * NP + 5 * NP + H * NP,))
        self._x = np.zeros(M)
        self._y = np.zeros((M, H + 1))
        self._step, self._prepare = _gru.step, _gru.prepare
        self._args = (self._W, self._S, self._meta, self._x, self._y, self._scratch, *self._dims)

    @property
    def started(self) -> bool:
        return bool(self._meta[1])

    @started.setter
    def started(self, value: bool) -> None:
        self._meta[1] = 1 if value else 0
        self._meta[2] = self._meta[3] = 0

    def prepare(self) -> None:
        """Optional, between ticks: compute the next step's recurrent gate products now.

        About 2/3 of the measured step's multiply-adds do not depend on the next sample; a
        real-time caller runs them after it has used this tick's result, so that the next
        ``step`` (the latency path) is shorter. The numbers are identical with or without it.
        """
        self._prepare(*self._args)

    def step(self, x: np.ndarray) -> np.ndarray:
        """Feed the newest measured scaled sample per node (M,); return y (M, horizon + 1)."""
        self._x[:] = x
        self._step(*self._args)
        return self._y.copy()
