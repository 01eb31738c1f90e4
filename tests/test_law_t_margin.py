"""Law T's certified robustness at the plant input (lmi.law_t.input_margin; issue 14).

- ||T_u||_inf (SLICOT AB13DD) against an independent dense frequency sweep in numpy;
- the bounded-real certificate re-verifies in numpy and fails below the norm or when tampered;
- the runtime Controller on a plant whose input gain is off by g reproduces the model
  A_T + (g - 1) B_u C_u to 1e-9 (so the model's statements are about the code that runs);
  inside the certified margin the loop is stable for constant and time-varying gain errors,
  the first constant gain at which it loses stability lies outside the margin, and just beyond
  it the loop grows (so the test can fail);
- the gain-file entry, `wncs check`'s baseline item and the CLI lines.
"""

from __future__ import annotations

import numpy as np
import pytest

from wncs_design.analysis.loop_check import loop_items
from wncs_design.formats.gainfile import read_gains, write_gains
from wncs_design.lmi import law_t
from wncs_design.lmi import running_loop as rl
from wncs_design.lti import loop
from wncs_design.runtime.controller import Controller

BASE = "tests/data/baseline_default.h5"


@pytest.fixture(scope="module")
def gs():
    return read_gains(BASE)


@pytest.fixture(scope="module")
def margins(gs):
    return {lags: law_t.input_margin(gs, lags) for lags in ((2, 4), (10, 20))}


def _channel(gs, lags):
    mdl = law_t.model(gs, lags)
    Bu, Cu = law_t.input_channel(mdl, gs.Bd)
    return mdl, Bu, Cu


def _rho(A):
    return float(np.max(np.abs(np.linalg.eigvals(A))))


@pytest.mark.parametrize("lags", [(2, 4), (10, 20)])
def test_norm_against_a_frequency_sweep(gs, margins, lags):
    mdl, Bu, Cu = _channel(gs, lags)
    im = margins[lags]
    A, nz = mdl.A0, mdl.nz

    def sigma(theta):
        T = Cu @ np.linalg.solve(np.exp(1j * theta) * np.eye(nz) - A, Bu)
        return float(np.linalg.svd(T, compute_uv=False)[0])

    grid = np.concatenate([np.logspace(-5, np.log10(np.pi), 1500),
                           im.theta_peak * np.linspace(0.9, 1.1, 101)])
    s = np.array([sigma(t) for t in grid])
    assert s.max() <= im.gamma_peak * (1 + 1e-8)          # AB13DD's norm is not exceeded
    assert s.max() >= im.gamma_peak * (1 - 1e-6)          # and is attained near its peak
    assert sigma(im.theta_peak) == pytest.approx(im.gamma_peak, rel=1e-6)


def test_certificate_verifies_and_fails_below_the_norm(gs, margins):
    for lags, im in margins.items():
        assert im.ok, im.message
        assert im.gamma_peak <= im.gamma <= 1.2 * im.gamma_peak
        assert im.margin == 1.0 / im.gamma
        ok, chk, _ = law_t.verify_input_margin(gs, lags, im.gamma, im.P, im.sz, im.steps)
        assert ok and chk < 0
        # no matrix proves a bound below the norm: the same P at 0.999 x the peak fails
        assert not law_t.verify_input_margin(gs, lags, 0.999 * im.gamma_peak, im.P, im.sz,
                                             im.steps)[0]
        P = im.P.copy()
        P[0, 0] *= -1.0
        assert not law_t.verify_input_margin(gs, lags, im.gamma, P, im.sz, im.steps)[0]
    # the longer prediction of the unstable plant leaves less margin
    assert margins[(10, 20)].margin < margins[(2, 4)].margin


def _lost_gain(A, Bu, Cu, sign):
    """The first |delta| (grid 0.002, then bisection to 1e-6) at which A + delta Bu Cu, delta of
    the given sign, has spectral radius >= 1."""
    d = 0.0
    while _rho(A + sign * (d + 0.002) * Bu @ Cu) < 1.0:
        d += 0.002
        assert d < 3.0
    lo, hi = d, d + 0.002
    while hi - lo > 1e-6:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _rho(A + sign * mid * Bu @ Cu) < 1.0 else (lo, mid)
    return hi


def test_runtime_inside_and_beyond_the_margin(gs, margins):
    lags = (10, 20)
    r = margins[lags].margin
    mdl, Bu, Cu = _channel(gs, lags)
    A = mdl.A0
    rng = np.random.default_rng(3)
    steps = 400
    ca = rng.integers(0, lags[0] + 1, steps)
    sc = [rng.integers(0, lags[1] + 1, steps), rng.integers(0, lags[1] + 1, steps)]
    cs = [np.zeros(steps, dtype=int), rng.integers(0, 5, steps)]
    dist = np.zeros((steps, gs.n))
    dist[30] = np.array([0.02, 0.1, 0.02, 0.1])
    for g in (1 - 0.95 * r, 1 + 0.95 * r):
        # the runtime Controller (the gain file's model) on a plant with input gain g
        ctrl = Controller(gs, (), "T", lag_actuator=lags[0], lag_sensor=lags[1])
        run = loop.run_runtime_loop(ctrl, gs.Ad, g * np.asarray(gs.Bd), gs.L, ca, sc, cs, steps,
                                    disturbance=dist)
        pert = loop.LoopModel("T", A + (g - 1) * Bu @ Cu, [], mdl.Fu, mdl.parts, mdl.horizon, 0,
                              dict(mdl.facts))
        Z = pert.simulate({}, steps, dist)
        err = np.max(np.abs(run.X - Z[:, mdl.parts["x"]]))
        assert err < 1e-9 * max(1.0, np.max(np.abs(run.X)))
        assert _rho(pert.A0) < 1.0
    # a gain error that changes every 1..20 ticks, anywhere in +-0.95 r: still decays
    z = rng.normal(size=A.shape[0])
    z0 = np.linalg.norm(z)
    k = 0
    while k < 8000:
        hold = int(rng.integers(1, 21))
        Ak = A + rng.uniform(-0.95 * r, 0.95 * r) * Bu @ Cu
        for _ in range(hold):
            z = Ak @ z
        k += hold
    assert np.linalg.norm(z) < 1e-3 * z0
    # the exact constant-gain limits lie outside the certified margin (small gain is
    # conservative, not wrong), and just beyond them the loop grows
    for sign in (-1.0, 1.0):
        lost = _lost_gain(A, Bu, Cu, sign)
        assert lost >= r
        assert _rho(A + sign * 1.02 * lost * Bu @ Cu) > 1.0


def test_entry_stored_reverified_and_judged_against_the_baseline(gs, tmp_path):
    reg = rl.law_t_region(gs, (10, 20))
    entry = rl.certificate_entry(reg, gs.h)
    assert entry["input_margin"] == pytest.approx(reg.input_margin.margin)
    p = write_gains(tmp_path / "g.h5", gs.replace(running_loop={"T": entry}))
    g2 = read_gains(p)
    chk = rl.verify_entry(g2, "T", g2.running_loop["T"])
    assert chk.ok and chk.input_margin == pytest.approx(reg.input_margin.margin, rel=1e-15)
    # a claimed larger margin (a smaller bound) does not re-verify
    bad = dict(g2.running_loop["T"])
    bad["input_hinf_bound"] = 0.99 * bad["input_hinf_peak"]
    bad["input_margin"] = 1.0 / bad["input_hinf_bound"]
    assert not rl.verify_entry(g2, "T", bad).ok
    bad = dict(g2.running_loop["T"], input_margin=0.5)
    assert "not 1 / the stored bound" in rl.verify_entry(g2, "T", bad).message
    bad = dict(g2.running_loop["T"])
    bad["matrices"] = {"P": bad["matrices"]["P"]}
    assert "incomplete" in rl.verify_entry(g2, "T", bad).message
    # a hostile file cannot make the re-check lift the loop over 10^6 ticks, or divide by 0
    bad = dict(g2.running_loop["T"], input_lift_steps=10**6)
    assert "lifting steps" in rl.verify_entry(g2, "T", bad).message
    bad = dict(g2.running_loop["T"], input_sz=np.zeros(84))
    assert "balancing scales" in rl.verify_entry(g2, "T", bad).message
    # wncs check: the same gains hold the baseline's margin; slower gains lose it and fail
    same = {i.name: i for i in loop_items(g2, baseline=read_gains(BASE), deployed_law="T")}
    assert same["running loop T input margin vs baseline"].ok
    slow = gs.replace(F0=np.asarray(gs.F0) * 0.9)
    reg2 = rl.law_t_region(slow, (10, 20))
    assert reg2.certified and reg2.input_margin.margin < reg.input_margin.margin
    worse = slow.replace(running_loop={"T": rl.certificate_entry(reg2, gs.h)})
    items = {i.name: i for i in loop_items(worse, baseline=read_gains(BASE), deployed_law="T")}
    assert items["running loop T (deployed)"].ok
    assert not items["running loop T input margin vs baseline"].ok


def test_falsifier_with_a_plant_gain_error(gs, margins):
    """`wncs falsify --plant-gain`: the runtime Controller against a plant whose input gain is
    off. Inside the certified margin no sequence in the certified box grows; at x0.6, beyond
    the exact limit, every one grows at the model's rate log rho(A_T + (g - 1) B_u C_u)."""
    from wncs_design.sim.falsify import falsify

    r = margins[(10, 20)].margin
    kw = dict(horizon=1200, families=("constant", "switching"), max_constant=2,
              periods=(6, 60), workers=1, progress=False)
    inside = falsify(gs, "T", ((0, 21), (0, 20)), plant_gain=1 - 0.95 * r, **kw)
    assert not inside.grows and inside.summary()["plant_gain"] == 1 - 0.95 * r
    out = falsify(gs, "T", ((0, 21), (0, 20)), plant_gain=0.6, **kw)
    mdl, Bu, Cu = _channel(gs, (10, 20))
    rate = np.log(_rho(mdl.A0 - 0.4 * Bu @ Cu))
    assert out.grows and out.worst.rate == pytest.approx(rate, rel=0.05)
    with pytest.raises(Exception, match="plant gain must be a number > 0"):
        falsify(gs, "T", ((0, 21), (0, 20)), plant_gain=-1.0, **kw)


# ------------------------------------------------------------------ the search score
def _random_stable(rng, n, m, p, radius):
    A = rng.standard_normal((n, n))
    A *= radius / np.max(np.abs(np.linalg.eigvals(A)))
    return A, rng.standard_normal((n, m)), rng.standard_normal((p, n))


@pytest.mark.parametrize("seed", range(6))
def test_grid_norm_is_a_lower_bound_that_meets_ab13dd(seed):
    """A second method for ||.||inf: the refined frequency grid never exceeds SLICOT's AB13DD
    and, for poles within radius 0.95 (peaks wider than the grid's 5 % spacing), meets it."""
    rng = np.random.default_rng(seed)
    m, p = (1, 1) if seed % 2 == 0 else (2, 3)
    A, B, C = _random_stable(rng, 12, m, p, 0.95)
    exact, _ = law_t.hinf_norm(A, B, C)
    grid, w = law_t.grid_hinf(A, B, C)
    assert grid <= exact * (1 + 1e-9)
    assert grid == pytest.approx(exact, rel=1e-4)
    assert 0.0 <= w <= np.pi


def test_screened_margin_is_the_computed_one_on_the_default_loop():
    gs = read_gains(BASE)
    assert law_t.screened_input_margin(gs, (10, 20)) == pytest.approx(
        law_t.computed_input_margin(gs, (10, 20)), rel=1e-6)
    # an unstable loop screens to 0, as it computes to 0
    bad = gs.replace(K=np.zeros_like(gs.K), F0=-gs.F0)
    assert law_t.screened_input_margin(bad, (10, 20)) == 0.0 == law_t.computed_input_margin(bad, (10, 20))
