"""Runtime monitor of the certified RTT region (issue 14, item 6). numpy-free, stdlib only.

The gain file's group ``running_loop/<law>`` holds the certified region of the running loop in
the network's terms: ``certified`` (bool, numpy re-verified), ``rtt_min_samples`` and
``rtt_max_samples`` (per node, the box of per-packet round trips q_i, as in a trace). Every
tick the controller knows the age of the newest data it holds per node,
``age_i[k] = k - ts_newest_i`` (eq. (3), the echoed timestamp). In the simulator's tick order
(``sim.simulate``: nodes sample before the tick's command and poll are delivered) a packet
whose round trip is q arrives with age q + 1, and while every round trip stays in
[lo_i, hi_i] the age stays in [lo_i + 1, hi_i + 1] (hold-last: the packet sent hi_i ticks ago
has arrived). So a tick is *inside* when, for every node, a packet has arrived and
``lo_i + age_offset <= age_i <= hi_i + age_offset`` (``age_offset`` = 1); otherwise it is
*outside* (late, lost or too fresh data, or no data yet).

Without a certified region (no ``running_loop`` entry for the law, ``certified`` false, or a
box for another number of nodes) every tick counts as outside and ``certified`` says why:
the monitor never reports a tick as inside a region nobody certified.

Law T (``runtime.lawt``) decides inside/outside itself and passes it to ``check_flag``: a tick is
inside when every node's sample k - Ls has arrived and node 0's echo says the actuator applied
the command scheduled for the sample before it (its region entry also holds the lags; a
Controller with other lags than the certified ones gets no certified region).

Actions while outside (chosen in the spec, ``monitor.action``): "alarm" (flag and count
only, the default), "hold" (send the last command again), "switch" (compute u by another law,
``monitor.law``, until the ages are back inside); without a certified region the action is
never taken (every tick is outside: holding would never act). Per tick: a few integer compares.
"""

from __future__ import annotations

from collections.abc import Sequence

ACTIONS = ("alarm", "hold", "switch")
AGE_OFFSET = 1


class Monitor:
    """Counts the ticks the controller runs outside its certified region.

    region : the gain file's ``running_loop[law]`` dict (or None/{}: no certified region).
    nnodes : nodes of the controller. action : one of ACTIONS. age_offset : see module doc.
    Attributes (read by ``Controller.state``): ``certified`` (bool), ``reason`` (str),
    ``lo``/``hi`` (per-node age bounds [ticks]), ``inside`` (this tick), ``ticks_outside``,
    ``excursion`` (current run of outside ticks), ``longest`` (longest run).
    """

    def __init__(self, region: dict | None, nnodes: int, action: str = "alarm",
                 age_offset: int = AGE_OFFSET) -> None:
        if action not in ACTIONS:
            raise ValueError(f"monitor action must be one of {', '.join(ACTIONS)}, got {action!r}")
        self.action = action
        self.nnodes = int(nnodes)
        self.lo: list[int] = []
        self.hi: list[int] = []
        region = dict(region or {})
        self.certified, self.reason = False, "no certified running-loop region in the gain file"
        if region and not bool(region.get("certified", False)):
            self.reason = "the gain file's running-loop region is not certified"
        elif region:
            try:
                hi = [int(v) for v in _seq(region["rtt_max_samples"])]
                lo = [int(v) for v in _seq(region.get("rtt_min_samples", [0] * len(hi)))]
            except (KeyError, TypeError, ValueError):
                self.reason = "the running-loop region has no valid rtt_max_samples"
            else:
                if len(hi) != self.nnodes or len(lo) != self.nnodes:
                    self.reason = (f"the running-loop region has {len(hi)} nodes, the "
                                   f"controller {self.nnodes}")
                elif any(a > b for a, b in zip(lo, hi, strict=True)):
                    self.reason = "the running-loop region has rtt_min_samples > rtt_max_samples"
                else:
                    off = int(age_offset)
                    self.lo = [a + off for a in lo]
                    self.hi = [b + off for b in hi]
                    self.certified, self.reason = True, "certified"
        self._two = self.certified and self.nnodes == 2
        if self._two:
            (self._lo0, self._lo1), (self._hi0, self._hi1) = self.lo, self.hi
        self.reset()

    def reset(self) -> None:
        self.inside = False
        self.ticks_outside = 0
        self.excursion = 0
        self.longest = 0

    def check(self, k: int, ts_newest: Sequence[int]) -> bool:
        """Tick k with the newest echoed timestamp per node (-1: none yet) -> inside?"""
        if self._two:  # the two-node loop of the paper, unrolled: a few integer compares
            t0, t1 = ts_newest
            inside = (self._lo0 <= k - t0 <= self._hi0 and self._lo1 <= k - t1 <= self._hi1
                      and t0 >= 0 and t1 >= 0)
        elif self.certified:
            inside = all(t >= 0 and lo <= k - t <= hi
                         for t, lo, hi in zip(ts_newest, self.lo, self.hi, strict=True))
        else:
            inside = False
        return self.check_flag(inside)

    def check_flag(self, inside: bool) -> bool:
        """Count a tick whose inside/outside the controller decided itself (law T: every
        node's sample k - Ls present and the command applied on schedule); -> inside."""
        inside = bool(inside) and self.certified
        self.inside = inside
        if inside:
            if self.excursion:
                self.excursion = 0
            return True
        self.ticks_outside += 1
        e = self.excursion = self.excursion + 1
        if e > self.longest:
            self.longest = e
        return False

    def state(self) -> dict:
        """The monitor's entries of ``Controller.state``."""
        return {"region_certified": self.certified, "region_reason": self.reason,
                "inside_region": self.inside, "ticks_outside": self.ticks_outside,
                "excursion": self.excursion, "longest_excursion": self.longest,
                "monitor_action": self.action}


def _seq(v) -> list:
    if hasattr(v, "tolist"):
        v = v.tolist()
    return list(v) if isinstance(v, (list, tuple)) else [v]
