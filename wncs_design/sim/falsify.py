"""Falsifier of the running loop: delay sequences inside an RTT band against the runtime
``Controller`` and the noise-free linear plant, searching for growth (issue 14, item 5).

What runs: exactly the closed loop of ``sim.simulate.simulate_loops`` (the plant (35) from the
gain file's Ad, Bd with its L-sample input delay, Sensor1 carrying C's theta row and echoing the
command the plant holds, Sensor2 the alpha row echoing the newest poll, hold-last (3) at both
ends, the per-packet delays of ``LinkDelays.from_samples``: link 1 split d_ca = floor(q1/2),
d_sc1 = q1 - d_ca; link 2 ``split2``), with zero reference, zero noise and a seeded random
initial plant state x0 (unit norm). The loop is linear in (x0, history), so growth does not
depend on the scale of x0.

A candidate is a pair of per-send-tick round trips (q1[k], q2[k]) in samples, each inside its
link's band [lo_i, hi_i] (the trace RTTs of ``wncs simulate``; the controller's measured age of
the newest echo is then q + 1 in steady state, up to hi + 1 under hold-last).

Growth measure (chosen): with z[k] = [x[k]; xhat[k]] (plant state and the controller's
estimate), the log of the max-envelope of ||z|| over windows of W ticks
(W = max(25, 2 max(hi) + 2), longer than the loop's delay) on the last half of the horizon,
fitted by least squares against time: ``rate`` [1/sample] is its slope (> 0: the state norm
grows exponentially; the loop is not stable for that sequence), ``rate_per_s = rate / h``.
A run stops early once some output |y_i| = |C_i x| exceeds ``STOP_GROWTH`` ||C_i|| (x0 has unit
norm: a growth by that factor is divergence beyond doubt, and stopping there saves most of the
horizon's ticks on clearly unstable sequences); its rate is then the same fit over the last half
of the ticks it ran (over all of them when that half holds fewer than two windows).

Search families (deterministic given ``seed``; budgets in candidates and iterations):
constant per link (every pair, or an even grid with the extremes when there are more than
``max_constant`` pairs), periodic switching between the extremes (several periods, both links
in and out of phase, one link switching with the other at either extreme), hold-last
sawtooths (round trip falling by one per tick, packets bunching then the age ramping, and the
rising ramp), seeded random walks, and a seeded greedy random search over piecewise-constant
switching sequences started from the worst candidate found (batches of mutations, keep the
worst). Candidates run through ``_util.executor.map_tasks`` (local pool, or Dask).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._util.executor import map_tasks
from ..errors import InputError
from ..runtime.controller import LAWS, Controller
from .simulate import LinkDelays, make_predictors, simulate_loops

FAMILIES = ("constant", "switching", "sawtooth", "random_walk", "optimizer")

Band = tuple[tuple[int, int], tuple[int, int]]
"""((lo1, hi1), (lo2, hi2)): per-link round trips in samples, inclusive."""

#: a run stops when an output exceeds this factor times its largest value from a unit state
STOP_GROWTH = 1e6


@dataclass(frozen=True)
class Problem:
    """What every candidate shares (picklable: plain arrays, no files)."""

    gains: Any
    law: str
    horizon: int = 1200
    seed: int = 0
    split2: str = "uplink"
    predictors: str = "persistence"
    window: int = 25
    plant_gain: float = 1.0     # the plant's input is plant_gain x the command (model error)

    def x0(self) -> np.ndarray:
        rng = np.random.default_rng(self.seed)
        v = rng.standard_normal(np.asarray(self.gains.Ad).shape[0])
        return v / np.linalg.norm(v)


@dataclass
class Candidate:
    """One delay sequence: family, a short description, q1, q2 (horizon,) int samples."""

    family: str
    desc: str
    q1: np.ndarray
    q2: np.ndarray
    rate: float = float("nan")
    ratio: float = float("nan")

    def compact(self, h: float) -> dict[str, Any]:
        """The whole sequence run-length encoded: runs [[q1, q2, ticks], ...] (replay it with
        ``np.repeat``), with its rate [1/sample], rate_per_s and tail growth ratio."""
        runs: list[list[int]] = []
        for a, b in zip(self.q1.tolist(), self.q2.tolist(), strict=True):
            if runs and runs[-1][0] == a and runs[-1][1] == b:
                runs[-1][2] += 1
            else:
                runs.append([a, b, 1])
        return {"family": self.family, "desc": self.desc, "rate": self.rate,
                "rate_per_s": self.rate / h, "ratio": self.ratio, "n_runs": len(runs),
                "runs": runs}


@dataclass
class FalsifyResult:
    """A search's outcome: the band [samples] and where it came from, the number of distinct
    sequences run, the worst candidate, the worst rate of each family [1/sample] and the
    plant's input gain (1: the gain file's model)."""

    law: str
    band: Band
    band_source: str
    h: float
    horizon: int
    seed: int
    evaluated: int
    worst: Candidate
    by_family: dict[str, float] = field(default_factory=dict)
    plant_gain: float = 1.0

    @property
    def grows(self) -> bool:
        return bool(self.worst.rate > 0)

    def summary(self) -> dict[str, Any]:
        (lo1, hi1), (lo2, hi2) = self.band
        return {
            "law": self.law, "rtt1": [lo1, hi1], "rtt2": [lo2, hi2],
            "band_source": self.band_source, "h": self.h, "horizon": self.horizon,
            "seed": self.seed, "evaluated": self.evaluated, "grows": self.grows,
            "plant_gain": self.plant_gain,
            "worst_rate": self.worst.rate, "worst_rate_per_s": self.worst.rate / self.h,
            "worst_by_family": self.by_family,
            "measure": "slope of log max-envelope of ||[x; xhat]|| over the last half "
                       "(1/sample; > 0 = exponential growth)",
            "worst": self.worst.compact(self.h),
        }


# ----------------------------------------------------------------------------- one candidate


def _window(band: Band) -> int:
    return max(25, 2 * max(band[0][1], band[1][1]) + 2)


def growth_rate(norms: np.ndarray, window: int) -> tuple[float, float]:
    """(rate [1/sample], ratio) of a norm trajectory (N,) (NaN after an overflow or an early stop): the
    least-squares slope of log max||z|| per window over the last half, and the last window's
    max over the first window's max of that half."""
    ok = np.isfinite(norms)
    n = int(np.argmin(ok)) if not ok.all() else len(norms)
    z = np.maximum(norms[:n], 1e-300)
    start = n // 2 if n == len(norms) or (n - n // 2) // window >= 2 else 0
    tail = z[start:]
    nw = len(tail) // window
    if nw < 2:
        if n < len(norms) and n > 0:  # overflowed early: average rate from the start
            return float(math.log(z.max() / z[0]) / n), float("inf")
        return float("nan"), float("nan")
    env = np.log(tail[: nw * window].reshape(nw, window).max(axis=1))
    t = start + window * (np.arange(nw) + 0.5)
    slope = float(np.polyfit(t, env, 1)[0])
    return slope, float(math.exp(min(env[-1] - env[0], 700.0)))


def run_candidate(problem: Problem, qq: tuple[np.ndarray, np.ndarray]) -> tuple[float, float]:
    """Run the real Controller on the linear plant under round trips (q1, q2); -> (rate, ratio)."""
    q1, q2 = qq
    gs = problem.gains
    T = len(q1)
    preds = [] if problem.law in ("A", "D", "T") else make_predictors(problem.predictors, gs.h)
    ctrl = Controller(gs, preds, problem.law)
    delays = LinkDelays.from_samples(q1, q2, problem.split2)
    z = np.zeros(T)
    C = np.atleast_2d(np.asarray(gs.C, float))
    lim = STOP_GROWTH * np.maximum(np.linalg.norm(C, axis=1), 1e-300)
    Bd = np.asarray(gs.Bd, float) * float(problem.plant_gain)   # the Controller keeps gs.Bd
    lp = simulate_loops({"c": ctrl}, gs.Ad, Bd, C, gs.L, delays, np.zeros(T), z,
                        diverge=lim, x0=problem.x0())["c"]
    norms = np.sqrt(np.sum(lp.X**2, axis=1) + np.sum(lp.XH**2, axis=1))
    return growth_rate(norms, problem.window)


# ----------------------------------------------------------------------------- families


def _grid(lo: int, hi: int, n: int) -> list[int]:
    if hi - lo + 1 <= n:
        return list(range(lo, hi + 1))
    return sorted({int(round(v)) for v in np.linspace(lo, hi, n)})


def _square(lo: int, hi: int, T: int, period: int, phase: int) -> np.ndarray:
    """lo for the first half of each period, hi for the second, shifted by ``phase`` ticks."""
    k = np.arange(T) + phase
    return np.where((k % period) < period // 2, lo, hi).astype(np.int64)


def _saw(lo: int, hi: int, T: int, falling: bool, phase: int = 0) -> np.ndarray:
    """Round trips hi, hi-1, ..., lo (falling: the packets of a period arrive together and
    the held value then ages, the hold-last sawtooth) or lo, ..., hi (rising)."""
    k = (np.arange(T) + phase) % (hi - lo + 1)
    return (hi - k if falling else lo + k).astype(np.int64)


def constant_family(band: Band, T: int, max_constant: int = 36) -> list[Candidate]:
    """Every constant pair (q1, q2) in the band, or an even grid with the extremes."""
    (lo1, hi1), (lo2, hi2) = band
    per = max(2, int(math.isqrt(max_constant)))
    n1, n2 = hi1 - lo1 + 1, hi2 - lo2 + 1
    g1, g2 = ((list(range(lo1, hi1 + 1)), list(range(lo2, hi2 + 1))) if n1 * n2 <= max_constant
              else (_grid(lo1, hi1, per), _grid(lo2, hi2, per)))
    f = lambda v: np.full(T, v, dtype=np.int64)  # noqa: E731
    return [Candidate("constant", f"q1={a} q2={b}", f(a), f(b)) for a in g1 for b in g2]


def switching_family(band: Band, T: int, periods: Sequence[int] = (2, 6, 20, 60, 160)
                     ) -> list[Candidate]:
    """Square waves between the extremes: both links in and out of phase, and one link
    switching while the other sits at its low or high extreme."""
    (lo1, hi1), (lo2, hi2) = band
    out = []
    c = lambda v: np.full(T, v, dtype=np.int64)  # noqa: E731
    for P in periods:
        s1, s2 = _square(lo1, hi1, T, P, 0), _square(lo2, hi2, T, P, 0)
        out.append(Candidate("switching", f"both P={P} in phase", s1, s2))
        out.append(Candidate("switching", f"both P={P} out of phase", s1,
                             _square(lo2, hi2, T, P, P // 2)))
        for v2, tag in ((lo2, "lo"), (hi2, "hi")):
            out.append(Candidate("switching", f"q1 P={P}, q2={tag}", s1, c(v2)))
        for v1, tag in ((lo1, "lo"), (hi1, "hi")):
            out.append(Candidate("switching", f"q2 P={P}, q1={tag}", c(v1), s2))
    return [x for x in out if len(set(x.q1.tolist())) > 1 or len(set(x.q2.tolist())) > 1]


def sawtooth_family(band: Band, T: int) -> list[Candidate]:
    """Hold-last sawtooths: falling and rising ramps over the band, per link and together."""
    (lo1, hi1), (lo2, hi2) = band
    c = lambda v: np.full(T, v, dtype=np.int64)  # noqa: E731
    out = []
    for falling in (True, False):
        tag = "falling" if falling else "rising"
        a1, a2 = _saw(lo1, hi1, T, falling), _saw(lo2, hi2, T, falling)
        out.append(Candidate("sawtooth", f"both {tag} in phase", a1, a2))
        out.append(Candidate("sawtooth", f"both {tag} out of phase", a1,
                             _saw(lo2, hi2, T, falling, (hi2 - lo2 + 1) // 2)))
        out.append(Candidate("sawtooth", f"q1 {tag}, q2=hi", a1, c(hi2)))
        out.append(Candidate("sawtooth", f"q2 {tag}, q1=hi", c(hi1), a2))
    return [x for x in out if len(set(x.q1.tolist())) > 1 or len(set(x.q2.tolist())) > 1]


def _walk(lo: int, hi: int, T: int, rng: np.random.Generator, step: int) -> np.ndarray:
    q = np.empty(T, dtype=np.int64)
    v = int(rng.integers(lo, hi + 1))
    for k in range(T):
        v = int(np.clip(v + rng.integers(-step, step + 1), lo, hi))
        q[k] = v
    return q


def random_walk_family(band: Band, T: int, seed: int, n: int = 8) -> list[Candidate]:
    """Seeded random walks (steps of up to 1..3 samples per tick, clipped to the band)."""
    (lo1, hi1), (lo2, hi2) = band
    out = []
    for i in range(n):
        rng = np.random.default_rng([seed, 1, i])
        step = 1 + i % 3
        out.append(Candidate("random_walk", f"seed=({seed},1,{i}) step<={step}",
                             _walk(lo1, hi1, T, rng, step), _walk(lo2, hi2, T, rng, step)))
    return out


def _segments(c: Candidate, seg: int) -> tuple[np.ndarray, np.ndarray]:
    return c.q1[::seg].copy(), c.q2[::seg].copy()


def _mutate(s1: np.ndarray, s2: np.ndarray, band: Band, rng: np.random.Generator
            ) -> tuple[np.ndarray, np.ndarray]:
    """Change a random block of segments on one or both links: to an extreme (3/4) or a
    random value of the band (1/4)."""
    (lo1, hi1), (lo2, hi2) = band
    a, b = s1.copy(), s2.copy()
    n = len(a)
    i = int(rng.integers(0, n))
    j = min(n, i + 1 + int(rng.integers(0, max(1, n // 8))))
    which = int(rng.integers(0, 3))
    for arr, lo, hi, w in ((a, lo1, hi1, 0), (b, lo2, hi2, 1)):
        if which not in (w, 2):
            continue
        if rng.random() < 0.75:
            arr[i:j] = hi if rng.random() < 0.5 else lo
        else:
            arr[i:j] = rng.integers(lo, hi + 1)
    return a, b


# ----------------------------------------------------------------------------- the search


def parse_band(text: str, what: str) -> tuple[int, int]:
    """'a:b' (or 'a') -> (a, b), integers 0 <= a <= b, in samples."""
    parts = str(text).split(":")
    try:
        vals = [int(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) not in (1, 2) or min(vals) < 0 or vals[0] > vals[-1]:
        raise InputError(f"{what}: expected 'LO:HI' in samples with 0 <= LO <= HI, got {text!r}")
    return vals[0], vals[-1]


def default_band(gains: Any, law: str) -> tuple[Band, str]:
    """The certified running-loop box of ``law`` from the gain file if there is one (per node
    ``rtt_min_samples`` / ``rtt_max_samples``), else the root [d_m, d_M] of model (14) on both
    links, labelled "idealised (14)"."""
    rl = (getattr(gains, "running_loop", None) or {}).get(law) or {}
    if rl.get("certified") and "rtt_max_samples" in rl:
        hi = [int(v) for v in np.atleast_1d(rl["rtt_max_samples"])]
        lo = [int(v) for v in np.atleast_1d(rl.get("rtt_min_samples", [0] * len(hi)))]
        hi, lo = hi + hi[-1:] * (2 - len(hi)), lo + lo[-1:] * (2 - len(lo))
        return ((lo[0], hi[0]), (lo[1], hi[1])), f"certified running loop, law {law}"
    d = (int(gains.d_m), int(gains.d_M))
    return (d, d), "gain file d_m..d_M, idealised (14)"


def falsify(
    gains: Any,
    law: str = "A",
    band: Band | None = None,
    *,
    horizon: int = 1200,
    seed: int = 0,
    iterations: int = 4,
    batch: int = 8,
    segment: int = 10,
    max_constant: int = 36,
    random_walks: int = 8,
    families: Sequence[str] = FAMILIES,
    periods: Sequence[int] = (2, 6, 20, 60, 160),
    split2: str = "uplink",
    predictors: str = "persistence",
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool | None = None,
    plant_gain: float = 1.0,
) -> FalsifyResult:
    """Search delay sequences in ``band`` for growth of the running loop of ``law``.

    gains : a GainSet. band : ((lo1, hi1), (lo2, hi2)) round trips [samples]; None: see
    ``default_band``. horizon : ticks per candidate. iterations x batch : the greedy search's
    budget (candidates), over sequences piecewise constant on ``segment`` ticks.
    predictors : for laws B, C ("persistence", "oracle" is not available here: no trace).
    families : a subset of FAMILIES. periods : of the switching family [ticks]. Identical
    sequences run once. plant_gain : the plant's input is plant_gain x the command (a model
    error the Controller does not know; law T's certified input margin, ``lmi.law_t``, says
    how far from 1 it may be).
    Returns the worst candidate (largest growth rate) and the worst rate of each family.
    """
    law = law.upper()
    bad = [f for f in families if f not in FAMILIES]
    if bad:
        raise InputError(f"unknown search families {bad}; allowed: {', '.join(FAMILIES)}")
    if law not in LAWS:
        raise InputError(f"law must be one of {', '.join(LAWS)}, got {law!r}")
    source = "given"
    if band is None:
        band, source = default_band(gains, law)
    (lo1, hi1), (lo2, hi2) = band
    if not (0 <= lo1 <= hi1 and 0 <= lo2 <= hi2):
        raise InputError(f"band must be 0 <= lo <= hi per link, got {band}")
    if horizon < 8 * _window(band):
        raise InputError(f"horizon {horizon} too short for the band: at least {8 * _window(band)}")
    T = int(horizon)
    if not (np.isfinite(plant_gain) and plant_gain > 0):
        raise InputError(f"plant gain must be a number > 0, got {plant_gain}")
    prob = Problem(gains, law, T, seed, split2, predictors, _window(band), float(plant_gain))
    fn = functools.partial(run_candidate, prob)
    make = {"constant": lambda: constant_family(band, T, max_constant),
            "switching": lambda: switching_family(band, T, periods),
            "sawtooth": lambda: sawtooth_family(band, T),
            "random_walk": lambda: random_walk_family(band, T, seed, random_walks)}
    cands = [c for f in families if f in make for c in make[f]()]
    seen: dict[bytes, tuple[float, float]] = {}

    def evaluate(cs: list[Candidate], desc: str) -> int:
        keys = [c.q1.tobytes() + c.q2.tobytes() for c in cs]
        todo = list({k: c for k, c in zip(keys, cs, strict=True) if k not in seen}.items())
        out = map_tasks(fn, [(c.q1, c.q2) for _, c in todo], scheduler=scheduler,
                        workers=workers, desc=desc, progress=progress)
        for (k, _), (rate, ratio) in zip(todo, out, strict=True):
            seen[k] = (float(rate) if not math.isnan(rate) else math.inf, ratio)
        for k, c in zip(keys, cs, strict=True):
            c.rate, c.ratio = seen[k]
        return len(todo)

    if not cands:  # only the optimizer: start from the constant extremes
        cands = constant_family(band, T, 4)
    evaluated = evaluate(cands, f"falsify {law}: families")
    key = lambda c: c.rate  # noqa: E731
    best = max(cands, key=key)
    by_family: dict[str, float] = {}
    for c in cands:
        by_family[c.family] = max(by_family.get(c.family, -math.inf), c.rate)
    if "optimizer" not in families:
        iterations = 0
    # greedy seeded random search over sequences piecewise constant on ``segment`` ticks,
    # from the worst switching or constant candidate
    rng = np.random.default_rng([seed, 2])
    pool = [c for c in cands if c.family in ("switching", "constant")] or cands
    start = max(pool, key=key)
    s1, s2 = _segments(start, segment)
    cur = Candidate("optimizer", f"from {start.family} {start.desc}", start.q1, start.q2,
                    start.rate, start.ratio)
    for it in range(iterations):
        trials = []
        for _ in range(batch):
            a, b = _mutate(s1, s2, band, rng)
            q1, q2 = np.repeat(a, segment)[:T], np.repeat(b, segment)[:T]
            trials.append((Candidate("optimizer", f"seed=({seed},2) iteration {it + 1}",
                                     q1, q2), a, b))
        evaluated += evaluate([t[0] for t in trials],
                              f"falsify {law}: search {it + 1}/{iterations}")
        top = max(trials, key=lambda t: t[0].rate)
        if top[0].rate > cur.rate:
            cur, s1, s2 = top
    if iterations:
        by_family["optimizer"] = cur.rate
    if cur.rate > best.rate:
        best = cur
    return FalsifyResult(law, band, source, float(gains.h), T, seed, evaluated, best, by_family,
                         float(plant_gain))


#: the small deterministic budget of ``worst_case`` (``wncs certify`` for uncertified laws)
QUICK = {"families": ("constant", "switching"), "max_constant": 9, "periods": (6, 60)}


def worst_case(gains: Any, law: str, band: Band | None = None, *, seed: int = 0,
               workers: int | None = None, scheduler: str | None = None) -> dict[str, Any]:
    """The falsifier's worst case for a law with no certificate, on a small fixed budget
    (``QUICK``: 3 x 3 constant pairs and square waves of periods 6 and 60 ticks between the
    band's extremes, the shortest horizon the band allows, at least 600 ticks).

    band : as ``falsify`` (None: ``default_band``, the law's certified box or the gain file's
    d_m..d_M, idealised (14)). Returns the band [samples] and its source, the sequences run,
    the worst growth rate [1/sample and 1/s] of the real Controller's state norm (> 0: it grows
    for that sequence), and the worst sequence (family, description, first runs
    [q1, q2, ticks]). Evidence of instability where it grows; no growth found is no proof.
    """
    if band is None:
        band, source = default_band(gains, law.upper())
    else:
        source = "given"
    T = max(600, 8 * _window(band))
    res = falsify(gains, law, band, horizon=T, seed=seed, iterations=0, random_walks=0,
                  workers=workers, scheduler=scheduler, progress=False, **QUICK)
    s = res.summary()
    w = s["worst"]
    return {"rtt1": s["rtt1"], "rtt2": s["rtt2"], "band_source": source,
            "evaluated": res.evaluated, "horizon": T, "seed": seed, "grows": res.grows,
            "worst_growth": w["rate"], "worst_growth_per_s": w["rate_per_s"],
            "worst_sequence": {"family": w["family"], "desc": w["desc"], "n_runs": w["n_runs"],
                               "runs": w["runs"][:12]}}
