"""Plausibility guards of the runtime controller: what a packet or a reference must satisfy
before it may touch the controller's state. numpy and the standard library only.

- output bounds: a measured value y_i with |y_i| > bound_i is implausible (a finite 3e38 is
  as poisonous as a NaN): rejected and counted, the state untouched. The bounds come from the
  gain file (``output_bounds``, written from the spec's ``plant.output_bounds``, whose default
  is derived from the plant; see ``spec.loader``), else ``DEFAULT_OUTPUT_BOUND``.
- references: a non-finite r, or |r_j| above the bound of the tracked output j, is rejected at
  the door; the last good reference is held (0 before the first).
- timestamps: the echoed ts is a u32 on the wire; it is unwrapped against the tick k by
  serial-number arithmetic (RFC 1982), so a run longer than 2**32 ticks (248 days at 5 ms)
  keeps its RTTs. Non-integer or non-finite ts are rejected before they touch anything.
- node clocks: a sample tick up to ``clock_tolerance`` ticks ahead of k (a node clock a tick
  ahead) is accepted and read as k.
- integrator: w is frozen (not integrated) while the newest packet of every tracked output is
  older than ``integrator_max_age`` ticks (an outage would add the same stale error each tick).
"""

from __future__ import annotations

import math

import numpy as np

#: fallback bound on |y| in the gain file's units when neither gain file nor caller gives one:
#: far above any plant scale the tools design for, far below float32's 3.4e38
DEFAULT_OUTPUT_BOUND = 1e6
SERIAL = 1 << 32
_HALF = 1 << 31


def unwrap_serial(ts: int, k: int) -> int:
    """The full tick of a u32 echoed timestamp ``ts`` nearest to (at or before, or up to 2**31
    after) the current tick ``k``: serial-number arithmetic (RFC 1982) on 32 bits. A ts below
    2**32 and within 2**31 of k is returned unchanged."""
    d = (k - ts) % SERIAL
    return k - d if d < _HALF else k + (SERIAL - d)


def as_tick(v) -> int | None:
    """An integer tick from a packet field, or None (non-integral, non-finite, wrong type)."""
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return int(v)
    if isinstance(v, (float, np.floating)) and math.isfinite(v) and float(v).is_integer():
        return int(v)
    return None


class Guards:
    """Per-output bounds, reference hold and counters of one controller.

    bounds : (p,) positive bound on |y_i| per row of C (inf: none).
    track_rows : the rows of C that measure the tracked outputs (None: not all measured).
    clock_tolerance : ticks a node's sample clock may run ahead of the controller.
    integrator_max_age : freeze w while the tracked outputs' data is older (ticks).
    """

    COUNTERS = ("implausible", "bad_ts", "clock_ahead", "bad_reference", "integrator_frozen")

    def __init__(self, bounds, q: int, track_rows, clock_tolerance: int = 1,
                 integrator_max_age: int = 200) -> None:
        self.bounds = np.asarray(bounds, dtype=float).reshape(-1)
        if not np.all(self.bounds > 0):   # inf: no bound (a study of linear growth)
            raise ValueError("output bounds must be positive (inf: none)")
        self.q = int(q)
        # the bound on the reference: that of the measured tracked output, else the largest
        self.r_bound = (self.bounds[list(track_rows)] if track_rows is not None
                        else np.full(self.q, self.bounds.max(initial=DEFAULT_OUTPUT_BOUND)))
        self._rb = self.r_bound.tolist()
        self._bl = self.bounds.tolist()
        self.clock_tolerance = int(clock_tolerance)
        self.integrator_max_age = int(integrator_max_age)
        if self.clock_tolerance < 0 or self.integrator_max_age < 0:
            raise ValueError("clock_tolerance and integrator_max_age must be >= 0")
        self.r_good = np.zeros(self.q)
        self.reset()

    def reset(self) -> None:
        self.counts = dict.fromkeys(self.COUNTERS, 0)
        self.r_good[:] = 0.0

    def plausible_scalar(self, row: int, v: float) -> bool:
        if -self._bl[row] <= v <= self._bl[row]:
            return True
        self.counts["implausible"] += 1
        return False

    def plausible(self, rows, v: np.ndarray) -> bool:
        if bool(np.all(np.abs(v) <= self.bounds[rows])):
            return True
        self.counts["implausible"] += 1
        return False

    def reference(self, r) -> np.ndarray:
        """The reference to use this tick: ``r`` if finite and within bounds, else the last
        good one (counted). Returns an array owned by the guard (copy before keeping)."""
        rg = self.r_good
        if isinstance(r, (float, int)) and self.q == 1:
            if -self._rb[0] <= r <= self._rb[0] and math.isfinite(r):
                rg[0] = r
            else:
                self.counts["bad_reference"] += 1
            return rg
        try:
            rv = np.broadcast_to(np.asarray(r, dtype=float), (self.q,))
        except (TypeError, ValueError):
            self.counts["bad_reference"] += 1
            return rg
        if bool(np.all(np.abs(rv) <= self.r_bound)) and bool(np.isfinite(rv).all()):
            rg[:] = rv
        else:
            self.counts["bad_reference"] += 1
        return rg
