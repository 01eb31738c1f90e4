"""Excitation signals and simulated identification experiments on the joint model (31).

Signals (u in rad, sample time h in s): a maximum-length PRBS held for ``clock`` samples per bit,
a logarithmic chirp, and a random staircase of steps. ``simulate_experiment`` applies one to the
sampled plant x[k+1] = Ad x[k] + Bd u[k - L] (exact ZOH (5), the delay L in samples), theta of
(31) and optionally alpha of (32)-(34), and adds white Gaussian measurement noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from ..errors import InputError
from ..lti.plant import delay_augmented, zoh

SIGNALS = ("prbs", "chirp", "steps")


def natural_frequency(a2: float) -> float:
    """omega_n = sqrt(a2) [rad/s] of (31); 1 rad/s when a2 <= 0."""
    return math.sqrt(a2) if a2 > 0 else 1.0


def default_clock(h: float, a2: float) -> int:
    """PRBS bit length in samples: about 1/omega_n, so the spectrum covers the joint's band."""
    return max(1, int(round(1.0 / (natural_frequency(a2) * h))))


def prbs(n: int, clock: int, amplitude: float, rng: np.random.Generator) -> np.ndarray:
    """Maximum-length PRBS (+-amplitude), each bit held ``clock`` samples; n samples."""
    bits_needed = int(math.ceil(n / clock))
    nbits = max(3, int(math.ceil(math.log2(bits_needed + 1))))
    nbits = min(nbits, 24)
    state = rng.integers(0, 2, nbits)
    if not state.any():
        state[0] = 1
    seq, _ = signal.max_len_seq(nbits, state=state)
    seq = np.resize(seq, bits_needed)
    return amplitude * (2.0 * np.repeat(seq, clock)[:n] - 1.0)


def chirp(n: int, h: float, amplitude: float, f0: float, f1: float) -> np.ndarray:
    """Logarithmic sine sweep from f0 to f1 [Hz] over n samples."""
    t = np.arange(n) * h
    return amplitude * signal.chirp(t, f0=f0, t1=t[-1] if n > 1 else h, f1=f1,
                                    method="logarithmic", phi=-90)


def steps(n: int, h: float, amplitude: float, rng: np.random.Generator,
          hold: tuple[float, float] = (0.3, 1.5)) -> np.ndarray:
    """Random staircase: levels uniform in [-amplitude, amplitude], each held hold[0..1] s."""
    u = np.empty(n)
    k = 0
    while k < n:
        m = max(1, int(round(rng.uniform(*hold) / h)))
        u[k: k + m] = rng.uniform(-amplitude, amplitude)
        k += m
    return u


def make_signal(kind: str, n: int, h: float, a2: float, amplitude: float,
                rng: np.random.Generator) -> np.ndarray:
    """One of SIGNALS, n samples at h [s], scaled to the joint's band (omega_n = sqrt(a2))."""
    if kind == "prbs":
        return prbs(n, default_clock(h, a2), amplitude, rng)
    if kind == "chirp":
        fn = natural_frequency(a2) / (2 * math.pi)
        return chirp(n, h, amplitude, f0=min(0.05, 0.1 * fn), f1=min(3.0 * fn, 0.4 / h))
    if kind == "steps":
        return steps(n, h, amplitude, rng)
    raise InputError(f"signal must be one of {', '.join(SIGNALS)}, not {kind!r}")


@dataclass
class SimulatedLog:
    """A simulated experiment: time t (N,) [s], input u (N,), outputs name -> (N,) [rad]."""

    t: np.ndarray
    u: np.ndarray
    outputs: dict
    noise_std: dict
    h: float
    L: int


def simulate_experiment(
    Ad: np.ndarray, Bd: np.ndarray, C: np.ndarray, names: tuple[str, ...], h: float, L: int,
    u: np.ndarray, noise: float | str = 0.0, rng: np.random.Generator | None = None,
) -> SimulatedLog:
    """Response of the sampled plant x[k+1] = Ad x[k] + Bd u[k - L] from rest, outputs C x[k]
    plus white Gaussian noise. u[k] = 0 for k < 0.

    noise : absolute std [rad] of each output, or "X%" for X percent of that output's
    noise-free range (max - min).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    u = np.asarray(u, dtype=float)
    Bd = np.asarray(Bd, dtype=float).reshape(Ad.shape[0], -1)
    Aa, Ba = delay_augmented(Ad, Bd, L)
    n = Ad.shape[0]
    N = u.size
    Ca = np.hstack([C, np.zeros((C.shape[0], Aa.shape[0] - n))])
    _, y, _ = signal.dlsim((Aa, Ba, Ca, np.zeros((C.shape[0], 1)), h), u.reshape(-1, 1))
    y = np.asarray(y).reshape(N, -1).T
    outs, stds = {}, {}
    for i, name in enumerate(names):
        clean = y[i]
        std = noise_std(noise, clean)
        outs[name] = clean + (rng.normal(0.0, std, N) if std > 0 else 0.0)
        stds[name] = std
    return SimulatedLog(np.arange(N) * h, u, outs, stds, h, L)


def noise_std(noise: float | str, clean: np.ndarray) -> float:
    """Absolute noise std [rad] from a number or from "X%" of the clean signal's range."""
    if isinstance(noise, str):
        s = noise.strip()
        try:
            std = (float(s[:-1]) / 100.0 * float(np.ptp(clean)) if s.endswith("%")
                   else float(s))
        except ValueError:
            raise InputError(f"noise must be a std in rad or 'X%' of the range, not {noise!r}"
                             ) from None
    else:
        std = float(noise)
    if not math.isfinite(std) or std < 0:
        raise InputError(f"noise std must be a finite number >= 0, got {noise!r}")
    return std


def gen_joint_log(
    a1: float, a2: float, b1: float, h: float, L: int, *, kind: str = "prbs",
    duration: float = 60.0, amplitude: float = 0.2, noise: float | str = "0.5%", seed: int = 0,
) -> SimulatedLog:
    """Simulated experiment on (31) alone: output 'theta' (the joint angle)."""
    rng = np.random.default_rng(seed)
    N = int(round(duration / h))
    u = make_signal(kind, N, h, a2, amplitude, rng)
    Ad, Bd = zoh(np.array([[0.0, 1.0], [-a2, -a1]]), np.array([[0.0], [b1]]), h)
    return simulate_experiment(Ad, Bd, np.array([[1.0, 0.0]]), ("theta",), h, L, u, noise, rng)


#: Largest |alpha| [rad] a simulated open-loop log may reach before gen-io refuses it.
ALPHA_LIMIT = 1.0


def gen_io_from_spec(
    spec, *, kind: str = "prbs", duration: float = 60.0, amplitude: float = 0.2,
    noise: float | str = "0.5%", seed: int = 0, outputs: tuple[str, ...] | None = None,
) -> SimulatedLog:
    """Simulated open-loop excitation experiment on ``spec``'s plant (its h, L, Ad, Bd).

    For the pendulum template the theta output is exactly the joint model (31) (the pendulum does
    not act back on the joint, eq. (33)); ``outputs`` defaults to ("theta",) there and to all of
    plant.outputs otherwise. alpha of the upright pendulum is open-loop unstable, so a log with
    alpha is refused when |alpha| would exceed ALPHA_LIMIT rad (shorten the duration).
    """
    if not (duration > 0 and math.isfinite(duration)):
        raise InputError(f"duration must be a positive number of seconds, got {duration}")
    if not (amplitude > 0 and math.isfinite(amplitude)):
        raise InputError(f"amplitude must be a positive number of rad, got {amplitude}")
    p = spec.plant.build()
    h, L = p.h, p.L
    names = tuple(p.outputs)
    if outputs is None:
        outputs = ("theta",) if spec.plant.kind == "pendulum_manipulator" else names
    state_names = tuple(p.states)
    rows = []
    for o in outputs:
        if o in names:
            rows.append(p.C[names.index(o)])
        elif o in state_names:
            rows.append(np.eye(len(state_names))[state_names.index(o)])
        else:
            raise InputError(f"unknown output {o!r}; the plant's outputs are {list(names)}")
    C = np.array(rows)
    N = int(round(duration / h))
    if N < 10:
        raise InputError(f"duration {duration} s gives {N} samples at h = {h} s; need >= 10")
    rng = np.random.default_rng(seed)
    if spec.plant.kind == "pendulum_manipulator":
        prm = spec.plant.params
        a2 = prm["a2"]
        u = make_signal(kind, N, h, a2, amplitude, rng)
        # theta: the joint model (31) alone, exact ZOH (its rows of (33) do not involve alpha)
        Ad, Bd = zoh(np.array([[0.0, 1.0], [-a2, -prm["a1"]]]), np.array([[0.0], [prm["b1"]]]),
                     h)
        sel = {"theta": np.array([1.0, 0.0]), "theta_dot": np.array([0.0, 1.0])}
        joint = [o for o in outputs if o in sel]
        log = simulate_experiment(Ad, Bd, np.array([sel[o] for o in joint]).reshape(-1, 2),
                                  tuple(joint), h, L, u, noise, rng) if joint else None
        others = [o for o in outputs if o not in sel]
        outs, stds = {}, {}
        if others:
            full = simulate_experiment(p.Ad, p.Bd, np.array([rows[outputs.index(o)]
                                                             for o in others]),
                                       tuple(others), h, L, u, 0.0, rng)
            _check_alpha(full, h)
            for o in others:
                s = noise_std(noise, full.outputs[o])
                full.noise_std[o] = s
                full.outputs[o] = full.outputs[o] + (rng.normal(0.0, s, N) if s > 0 else 0.0)
        for o in outputs:
            src = log if o in sel else full
            outs[o], stds[o] = src.outputs[o], src.noise_std[o]
        log = SimulatedLog(np.arange(N) * h, u, outs, stds, h, L)
    else:
        ev = np.linalg.eigvals(p.Ad).astype(complex)
        ev = ev[np.abs(ev) > 0]
        w = np.abs(np.log(ev)) / h if ev.size else np.array([1.0])
        u = make_signal(kind, N, h, float(np.max(w)) ** 2, amplitude, rng)
        log = simulate_experiment(p.Ad, p.Bd, C, tuple(outputs), h, L, u, noise, rng)
    return log


def _check_alpha(log: SimulatedLog, h: float) -> None:
    if "alpha" in log.outputs:
        big = np.flatnonzero(np.abs(log.outputs["alpha"]) > ALPHA_LIMIT)
        if big.size:
            t_big = big[0] * h
            raise InputError(f"alpha (upright pendulum, open-loop unstable) exceeds "
                             f"{ALPHA_LIMIT} rad at t = {t_big:.3f} s; use --duration "
                             f"{max(t_big * 0.8, h):.2f} or less, or leave alpha out")
