"""Law (T): timestamped commands applied at a fixed lag, measurements fused at a fixed lag.

Beyond the paper (issue 14). The controller computes u[k] at tick k and the command packet
carries its apply tick a = k + La; the actuator node (``ActuatorBuffer``) applies, at every
tick t, the command scheduled for t, or holds the last applied one if it has not arrived
(a command later than La: outside the band). Measurements carry their sample tick
(``Arrival.sample``, synchronized node clocks as for law (D)); at tick k the controller fuses
exactly the sample k - Ls of every node (``SampleBuffer``) in the filter (16). While every
command's one-way delay is <= La and every measurement's is <= Ls, the plant sees
u[k - La - L] and the filter y[k - Ls] at every k whatever the delays: the running loop is one
LTI system (``lti.loop.law_t_model``).

Lags from an RTT box under the simulator's split rules (``sim.delays``: link 1 d_ca =
floor(q1/2) down, d_sc1 = q1 - d_ca up; link 2 "uplink" d_sc2 = q2, "half" q2 - floor(q2/2)):
``lags_for_box`` gives the smallest (La, Ls) covering rtt1 <= R1, rtt2 <= R2 and
``box_for_lags`` the largest box a pair of lags covers. La = Ls = R covers any split of
round trips <= R. ``setup`` and ``fuse`` are the Controller's law-T parts (numpy).
"""

from __future__ import annotations

import math
import struct

import numpy as np

SPLITS = ("uplink", "half")
#: default box of law T [samples per link]: 20 samples = 100 ms at h = 5 ms (issue 14's goal;
#: La = 10, Ls = 20 by the simulator's split). Larger lags are certified as easily (50: the
#: paper's congestion peaks) but the prediction over Ls + La + L - 1 steps of the unstable
#: plant makes the loop less robust to model error (default gains, K for law T's margin,
#: ``lmi.law_t.input_margin``: any actuator gain error within +-17.78 % certified at R = 20,
#: +-5.76 % at R = 50; exact constant-gain limits x0.780..x1.296 and x0.928..x1.065) and
#: noisier (rms tracking 2.3 deg at R = 20, 5.1 deg at R = 50 with 1 deg noise on alpha,
#: simulated with the spec's own filter)
DEFAULT_RTT_BOX = 20


def lags_for_box(R1: int, R2: int, split2: str = "uplink") -> tuple[int, int]:
    """Smallest (La, Ls) [samples] with every one-way delay of rtt1 <= R1, rtt2 <= R2 inside."""
    if split2 not in SPLITS:
        raise ValueError(f"split2 must be one of {SPLITS}, got {split2!r}")
    R1, R2 = int(R1), int(R2)
    la = R1 // 2
    ls = max(R1 - R1 // 2, R2 if split2 == "uplink" else R2 - R2 // 2)
    return la, ls


def box_for_lags(La: int, Ls: int, split2: str = "uplink") -> tuple[int, int]:
    """Largest (R1, R2) [samples] whose round trips' one-way delays stay within (La, Ls)."""
    if split2 not in SPLITS:
        raise ValueError(f"split2 must be one of {SPLITS}, got {split2!r}")
    La, Ls = int(La), int(Ls)
    r1 = min(2 * La + 1, 2 * Ls)          # floor(q/2) <= La and ceil(q/2) <= Ls
    r2 = Ls if split2 == "uplink" else 2 * Ls
    return r1, r2


class ActuatorBuffer:
    """The actuator node of law (T): commands buffered by apply tick, one applied per tick.

    ``receive(apply_tick, ts, u)`` stores a command (a command for a tick already past is
    late: counted, dropped); ``apply(t)`` returns (ts, u) of the command scheduled for t, or
    the last applied one (``missed`` += 1) if none arrived. ``ts`` is the tick the command was
    computed at (what the node echoes in its measurement packets). size: ring length [ticks],
    larger than the largest lead of a command over its apply tick.
    """

    def __init__(self, size: int = 1024) -> None:
        self.size = int(size)
        self.reset()

    def reset(self) -> None:
        self._tag = [-1] * self.size
        self._cmd: list = [None] * self.size
        self.ts, self.u = -1, None
        self.t = -1
        self.missed = 0
        self.late = 0
        self.applied = 0

    def receive(self, apply_tick: int, ts: int, u) -> None:
        a = int(apply_tick)
        if a <= self.t:
            self.late += 1
            return
        i = a % self.size
        if self._tag[i] != a or self._cmd[i][0] < ts:   # a newer computation for that tick wins
            self._tag[i] = a
            self._cmd[i] = (int(ts), u)

    def step(self, t: int, packets) -> tuple:
        """The node's tick t: receive the (ts, u, apply_tick) packets delivered by t, then
        ``apply(t)``."""
        for ts, u, a in packets:
            self.receive(a, ts, u)
        return self.apply(t)

    def apply(self, t: int):
        """(ts, u) acting from tick t (hold the last applied one if none is scheduled)."""
        self.t = int(t)
        i = self.t % self.size
        if self._tag[i] == self.t:
            self.ts, self.u = self._cmd[i]
            self._tag[i] = -1
            self.applied += 1
        elif self.ts >= 0:
            self.missed += 1
        return self.ts, self.u


class SampleBuffer:
    """The controller's measurements of law (T) by sample tick (ring of ``size`` ticks).

    ``record(rows, sample, value, ts, node)`` stores a node's rows for its sample tick (and, for
    node 0, the echoed command ts); ``take(s)`` returns (values (p,) list, have (p,) list, echo)
    for sample s. A sample older than the last taken one is late (counted, dropped).
    """

    def __init__(self, p: int, size: int = 512) -> None:
        self.p, self.size = int(p), int(size)
        self.reset()

    def reset(self) -> None:
        p = self.p
        self._tag = [-1] * self.size
        self._y = [[0.0] * p for _ in range(self.size)]
        self._have = [[False] * p for _ in range(self.size)]
        self._echo = [-1] * self.size
        self.taken = -1
        self.late = 0

    def record(self, rows, sample: int, value, ts: int, node: int) -> None:
        s = int(sample)
        if s <= self.taken:
            self.late += 1
            return
        i = s % self.size
        if self._tag[i] != s:
            self._tag[i] = s
            self._have[i] = [False] * self.p
            self._echo[i] = -1
        y, have = self._y[i], self._have[i]
        for j, r in enumerate(rows):
            y[r] = float(value[j])
            have[r] = True
        if node == 0:
            self._echo[i] = int(ts)

    def take(self, s: int):
        self.taken = max(self.taken, int(s))
        i = int(s) % self.size
        if s < 0 or self._tag[i] != s:
            return [0.0] * self.p, [False] * self.p, -1
        return self._y[i], self._have[i], self._echo[i]


# ----------------------------------------------------------------------------- the Controller's parts

def setup(ctrl, entry: dict | None, la: int | None, ls: int | None) -> dict | None:
    """Law T's part of ``Controller.__init__`` (``ctrl``: the Controller): lags, sample buffer
    and S_N K; returns the region entry, certified only if its lags match the Controller's."""
    entry = dict(entry or {})
    if la is None or ls is None:
        if "lag_actuator_samples" in entry:
            dla, dls = int(entry["lag_actuator_samples"]), int(entry["lag_sensor_samples"])
        else:
            dla, dls = lags_for_box(DEFAULT_RTT_BOX, DEFAULT_RTT_BOX)
        la = dla if la is None else la
        ls = dls if ls is None else ls
    ctrl.La, ctrl.Ls = int(la), int(ls)
    if ctrl.La < 0 or ctrl.Ls < 0:
        raise ValueError("law T: lags must be >= 0")
    ctrl.NT = ctrl.Ls + ctrl.La + ctrl.L - 1      # prediction steps from xhat[k-Ls+1]
    if ctrl.NT < 0:
        raise ValueError("law T: needs Ls + La + L >= 1 (the predictor-form filter)")
    if ctrl.NT > ctrl.hmax or 2 * (ctrl.Ls + ctrl.La + ctrl.L) >= ctrl.nb:
        raise ValueError(f"law T: lags {ctrl.La}, {ctrl.Ls} exceed horizon_max/buffer")
    if ctrl.estimator_kind != "kalman":
        raise ValueError("law T needs the Kalman estimator (16)")
    ctrl.samples = SampleBuffer(ctrl.p, ctrl.nb)
    S = np.zeros((ctrl.n, ctrl.n))
    for j in range(ctrl.NT):
        S += ctrl.Apow[j]
    ctrl.SK = S @ ctrl.K
    ctrl._nu = np.zeros(ctrl.p)
    ctrl._t_reason = ""
    if entry.get("certified") and (
            int(entry.get("lag_actuator_samples", -1)) != ctrl.La
            or int(entry.get("lag_sensor_samples", -1)) != ctrl.Ls):
        ctrl._t_reason = (f"the gain file certifies law T for lags "
                          f"{entry.get('lag_actuator_samples')}, "
                          f"{entry.get('lag_sensor_samples')}, not {ctrl.La}, {ctrl.Ls}")
        entry = {"certified": False}
    return entry


def fuse(ctrl, k: int) -> tuple[np.ndarray, bool]:
    """Law T's tick (``ctrl``: the Controller): fuse sample k - Ls in (16), predict to k + La + L
    by (19); -> (x_T, inside)."""
    s = k - ctrl.Ls
    y, have, echo = ctrl.samples.take(s)
    yv, hv = np.array(y), np.array(have)
    nu = np.where(hv, yv - ctrl.C @ ctrl.est.x, 0.0)
    allrows = all(have)
    ctrl.est.update(yv, hv, ctrl._u_at(s - ctrl.La - ctrl.L), allrows)
    ctrl.xhat = ctrl.est.x
    ctrl._nu = nu
    xl = ctrl._predict19(ctrl.xhat, ctrl.NT, k)
    # inside: every row of sample s arrived by now and the actuator applied, at s - 1, the
    # command scheduled for it (node 0's echo)
    return xl, allrows and echo == s - 1 - ctrl.La


# ----------------------------------------------------------------------------- the wire

_TCMD = struct.Struct("<cIIf")


def encode_timed_command(ts: int, apply_tick: int, u: float) -> bytes:
    """'T' | ts u32 | apply tick u32 | u f32 (13 bytes): law (T)'s command packet."""
    if not math.isfinite(u):
        raise ValueError("a command must be finite")
    return _TCMD.pack(b"T", ts & 0xFFFFFFFF, apply_tick & 0xFFFFFFFF, u)


def decode_timed_command(b: bytes) -> tuple[int, int, float]:
    """-> (ts, apply_tick, u); ValueError naming the field on a malformed datagram."""
    if len(b) != _TCMD.size or b[:1] != b"T":
        raise ValueError(f"timed command packet: expected {_TCMD.size} bytes starting with 'T', "
                         f"got {len(b)} bytes")
    _, ts, a, u = _TCMD.unpack(b)
    return ts, a, u
