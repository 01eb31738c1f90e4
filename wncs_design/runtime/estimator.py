"""State estimators for the runtime controller (numpy only).

- ``KalmanEstimator``: the steady-state Kalman filter (16) in predictor form,
  ``xhat[k+1] = Ad xhat[k] + Bd u[k - Lk] + K (Y[k] - C xhat[k])``, fed the held measurements Y[k]
  of eq. (3)/(6). ``Lk`` is the plant input delay the filter models (default: the gain file's L;
  0 reproduces the literal (16)).
- ``DirectEstimator``: full-state measurement, xhat = pinv(C) Y (the analysis of (12)-(15) and
  (36)-(41) has no observer).
- ``FusionEstimator``: the timestamp-aware estimator of law (D): each measurement is fused at
  the sample it was taken, then the estimate is propagated with the stored inputs.
Shapes: x (n,), u (m,), Y (p,). Units: those of the gain file (rad, rad/s).
"""

from __future__ import annotations

import numpy as np


class KalmanEstimator:
    """Predictor-form steady-state Kalman filter (16) on held measurements."""

    def __init__(self, Ad: np.ndarray, Bd: np.ndarray, C: np.ndarray, K: np.ndarray,
                 input_delay: int) -> None:
        self.Ad, self.Bd, self.C, self.K = Ad, Bd, C, K
        self.input_delay = int(input_delay)
        self.x = np.zeros(Ad.shape[0])
        # every row measured: (16) as one product [Ad - K C | Bd | K] [x; u; Y]
        n, m = Bd.shape
        self._M = np.hstack([Ad - K @ C, Bd, K])
        self._z = np.zeros(self._M.shape[1])
        self._zx, self._zu, self._zy = self._z[:n], self._z[n:n + m], self._z[n + m:]

    @property
    def fused_matrix(self) -> np.ndarray:
        """[Ad - K C | Bd | K] (n, n + m + p): the product (16) applies (read-only view, for the
        running-loop model ``lti.loop``)."""
        v = self._M.view()
        v.flags.writeable = False
        return v

    def estimate(self, y: np.ndarray, have: np.ndarray) -> np.ndarray:  # noqa: ARG002 (estimator interface)
        """xhat[k] for the law (predictor form: built from Y up to k-1)."""
        return self.x

    def update(self, y: np.ndarray, have: np.ndarray, u_model: np.ndarray,
               have_all: bool = False) -> None:
        """xhat[k+1] from xhat[k], the input acting in the model and the held Y[k] (16).

        Rows never received (``have`` False) get no innovation; ``have_all`` says that every
        row has been received (the caller knows it; one fused product then).
        """
        if have_all:
            self._zx[:] = self.x
            self._zu[:] = u_model
            self._zy[:] = y
            self.x = self._M @ self._z
            return
        innov = np.where(have, y - self.C @ self.x, 0.0)
        self.x = self.Ad @ self.x + self.Bd @ u_model + self.K @ innov

    def reset(self) -> None:
        self.x = np.zeros_like(self.x)


class DirectEstimator:
    """xhat[k] = pinv(C) Y[k]: full-state feedback from the held measurements."""

    input_delay = 0

    def __init__(self, C: np.ndarray) -> None:
        self.Cp = np.linalg.pinv(C)
        self.x = np.zeros(C.shape[1])

    def estimate(self, y: np.ndarray, have: np.ndarray) -> np.ndarray:
        self.x = self.Cp @ np.where(have, y, 0.0)
        return self.x

    def update(self, y: np.ndarray, have: np.ndarray, u_model: np.ndarray,
               have_all: bool = False) -> None:
        pass

    def reset(self) -> None:
        self.x = np.zeros_like(self.x)


class FusionEstimator:
    """Timestamp-aware estimator of law (D) (beyond the paper).

    Each node's packet says which sample s it was taken at (``Arrival.sample``) and, for the
    actuator node, which controller command the plant held at s (the echoed timestamp). The
    filter (16) is run in plant time: x_c estimates x[t_c] from every measurement taken before
    t_c, where t_c advances to the oldest of the nodes' newest samples (so each measurement is
    fused at the sample it was taken, in order); the input acting at plant time t is the command
    the plant held at t - L (known from the echoes up to the newest actuator-node sample,
    predicted beyond it with the last observed actuator-side delay). ``predict`` propagates x_c
    with those inputs to T = k + d_ca_hat + L, the sample at which the command computed at k
    starts to act.
    """

    def __init__(self, Ad: np.ndarray, Bd: np.ndarray, C: np.ndarray, K: np.ndarray, L: int,
                 node_rows: list[list[int]], actuator_node: int, nb: int, max_lag: int) -> None:
        self.Ad, self.Bd, self.C, self.K = Ad, Bd, C, K
        self.L = int(L)
        self.node_rows = node_rows
        self.act = actuator_node
        self.nb = nb
        self.max_lag = max_lag
        n, p = Ad.shape[0], C.shape[0]
        self.y = np.zeros((nb, p))
        self.have = np.zeros((nb, p), dtype=bool)
        self.tag = np.full(nb, -1, dtype=np.int64)  # sample index stored in each slot
        self.held = np.zeros(nb, dtype=np.int64)  # command index held by the plant at sample
        self.held_tag = np.full(nb, -1, dtype=np.int64)
        self.newest = [-1] * len(node_rows)
        self.x = np.zeros(n)
        self.t_c = 0
        self.d_ca = 1
        self.newest_held = -1

    def record(self, node: int, sample: int, value: np.ndarray, ts: int) -> None:
        """Store a measurement taken at ``sample`` (and, for the actuator node, the held ts)."""
        if sample < self.t_c - 0 or sample < 0:
            return  # already fused past it (too late): dropped, as eq. (3) drops it
        i = sample % self.nb
        if self.tag[i] != sample:
            self.tag[i] = sample
            self.have[i] = False
        rows = self.node_rows[node]
        self.y[i, rows] = value
        self.have[i, rows] = True
        if node == self.act:
            # the echoed ts is the command the plant held up to this sample, i.e. the one that
            # entered its delay line at plant time sample - 1
            p = sample - 1
            last = self.newest_held
            if p >= 0:
                if last >= 0 and p > last + 1:  # hold-last through the gap (eq. (3))
                    prev = self.held[last % self.nb]
                    for s in range(max(last + 1, p - self.nb + 1), p):
                        self.held[s % self.nb] = prev
                        self.held_tag[s % self.nb] = s
                self.held[p % self.nb] = ts
                self.held_tag[p % self.nb] = p
                if p > last:
                    self.newest_held = p
                    self.d_ca = max(0, p - ts)
        if sample > self.newest[node]:
            self.newest[node] = sample

    def held_cmd(self, t: int, k: int) -> int:
        """Index of the command the plant held at plant time t (known or predicted)."""
        if t < 0:
            return -1
        s_new = self.newest_held
        if t <= s_new and self.held_tag[t % self.nb] == t:
            return int(self.held[t % self.nb])
        last = int(self.held[s_new % self.nb]) if s_new >= 0 else -1
        return max(last, min(t - self.d_ca, k - 1))

    def advance(self, k: int, get_u) -> None:
        """Fuse, in sample order, every sample older than the oldest node's newest sample."""
        target = min(self.newest) + 1
        target = max(target, k - self.max_lag)  # a silent node does not stall the filter
        target = min(target, k)
        Ad, Bd, C, K = self.Ad, self.Bd, self.C, self.K
        if self.t_c < k - self.max_lag - self.nb // 4:  # far behind (start-up): jump
            self.t_c = k - self.max_lag
        while self.t_c < target:
            t = self.t_c
            u = get_u(self.held_cmd(t - self.L, k))
            i = t % self.nb
            if self.tag[i] == t and self.have[i].any():
                innov = np.where(self.have[i], self.y[i] - C @ self.x, 0.0)
                self.x = Ad @ self.x + Bd @ u + K @ innov
            else:
                self.x = Ad @ self.x + Bd @ u
            self.t_c = t + 1

    def inputs_to(self, k: int, T: int, get_u) -> np.ndarray:
        """Inputs acting at plant times t_c .. T-1, shape (T - t_c, m)."""
        return np.array([get_u(self.held_cmd(t - self.L, k)) for t in range(self.t_c, T)])

    def reset(self) -> None:
        self.__init__(self.Ad, self.Bd, self.C, self.K, self.L, self.node_rows, self.act,
                      self.nb, self.max_lag)
