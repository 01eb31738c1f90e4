"""Law T (timestamped commands applied at a fixed lag, samples fused at a fixed lag; issue 14).

- the runtime Controller + the actuator buffer on a noise-free plant reproduce law T's LTI model
  (lti.loop.law_t_model) to 1e-9 for random per-packet delays inside the lags (packets overtake
  each other), and outside the lags (a packet later than its lag) the monitor flags it;
- with the exact model the loop separates: the spectrum is the delay-free loop's and the
  filter's (plus zeros);
- the certificate (lmi.law_t) re-verifies in numpy from the gain file and fails when tampered;
- the simulator: law T holds constant 50/70 RTTs and the issue's 2 <-> 50 switching, where
  law D diverges near 3 s; with lags too small for the RTTs it diverges;
- the falsifier finds no growth inside law T's certified box and growth outside it.
"""

from __future__ import annotations

import numpy as np
import pytest

from wncs_design.formats.gainfile import read_gains, write_gains
from wncs_design.lmi import law_t
from wncs_design.lmi import running_loop as rl
from wncs_design.lti import loop
from wncs_design.runtime.controller import Controller
from wncs_design.runtime.lawt import (
    ActuatorBuffer,
    box_for_lags,
    decode_timed_command,
    encode_timed_command,
    lags_for_box,
)
from wncs_design.sim.simulate import LinkDelays, run_simulation

BASE = "tests/data/baseline_default.h5"
SPEC_KALMAN = "tests/data/baseline_spec_kalman.h5"   # the same F0, G; K of the spec's (W, V)


@pytest.fixture(scope="module")
def gs():
    return read_gains(BASE)


@pytest.fixture(scope="module")
def certified(gs):
    """The default gains with law T certified for lags (10, 20) (rtt1 <= 21, rtt2 <= 20)."""
    reg = rl.certified_region(gs, "T", lags=(10, 20))
    return gs.replace(running_loop={"T": rl.certificate_entry(reg, gs.h)}), reg


def _delays(rng, steps, La, Ls, over=None):
    """Random per-packet delays inside the lags (any order of arrival, 20 % of the polls to
    node 1 lost); ``over`` = (which,
    tick): one packet later than its lag ("ca": the command, "sc1": node 1's sample)."""
    ca = rng.integers(0, La + 1, steps)
    sc = [rng.integers(0, Ls + 1, steps), rng.integers(0, Ls + 1, steps)]
    cs = [np.zeros(steps, dtype=int), rng.integers(0, 5, steps)]
    cs[1][rng.random(steps) < 0.2] = -1     # lost polls: law T does not use node 1's echo
    if over is not None:
        which, k = over
        if which == "ca":
            ca[k] = La + 3
        else:
            sc[1][k] = Ls + 3
    return ca, sc, cs


def _run(gs, La, Ls, seed, steps=500, over=None):
    ctrl = Controller(gs, (), "T", lag_actuator=La, lag_sensor=Ls)
    mdl = loop.law_t_model(ctrl)
    rng = np.random.default_rng(seed)
    ca, sc, cs = _delays(rng, steps, La, Ls, over)
    dist = np.zeros((steps, gs.n))
    dist[150] = rng.normal(size=gs.n) * np.array([0.02, 0.1, 0.02, 0.1])
    dist[200:210] = rng.normal(size=(10, gs.n)) * 1e-3
    run = loop.run_runtime_loop(ctrl, gs.Ad, gs.Bd, gs.L, ca, sc, cs, steps, disturbance=dist)
    Z = mdl.simulate({}, steps, dist)
    return ctrl, mdl, run, Z


@pytest.mark.parametrize("La, Ls, seed", [(10, 20, 1), (3, 7, 2), (0, 1, 3), (4, 0, 4)])
def test_runtime_reproduces_the_lti_model(gs, La, Ls, seed):
    ctrl, mdl, run, Z = _run(gs, La, Ls, seed)
    p = mdl.parts
    assert mdl.channels == [] and mdl.nz == 2 * gs.n + 1 + (Ls + La + gs.L) + 2 * Ls
    scale = max(1.0, float(np.abs(run.X).max()))
    np.testing.assert_allclose(Z[:, p["x"]], run.X, rtol=0, atol=1e-9 * scale)
    # the runtime's xhat after tick k's fusion is the model's filter state at k + 1
    np.testing.assert_allclose(Z[1:, p["xhat"]], run.Xhat, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose((mdl.Fu @ Z[:-1].T).T, run.U, rtol=0,
                               atol=1e-9 * max(1.0, float(np.abs(run.U).max())))
    assert float(np.abs(run.X[151:]).max()) > 1e-3
    if Ls > 1:   # packets did overtake each other: arrival order is not sample order
        assert ctrl.samples.late == 0


@pytest.mark.parametrize("which", ["ca", "sc1"])
def test_a_packet_later_than_its_lag_is_flagged(gs, certified, which):
    """One command (or one sample) later than its lag: the monitor counts ticks outside, and
    the loop leaves the LTI model (so the equality above is not trivially true)."""
    g2, _ = certified
    steps, k_late = 500, 240
    ctrl = Controller(g2, (), "T")
    assert (ctrl.La, ctrl.Ls) == (10, 20) and ctrl.monitor.certified
    rng = np.random.default_rng(5)
    ca, sc, cs = _delays(rng, steps, 10, 20, (which, k_late))
    dist = np.zeros((steps, gs.n))
    dist[150] = [0.02, 0.1, 0.02, 0.1]
    run = loop.run_runtime_loop(ctrl, gs.Ad, gs.Bd, gs.L, ca, sc, cs, steps, disturbance=dist)
    Z = loop.law_t_model(ctrl).simulate({}, steps, dist)
    assert np.abs(Z[:, :gs.n] - run.X).max() > 1e-6
    st = ctrl.state
    assert st["region_certified"] and st["ticks_outside"] > 0
    # outside only at start-up (nothing heard yet) and around the late packet
    ctrl2 = Controller(g2, (), "T")
    run2 = loop.run_runtime_loop(ctrl2, gs.Ad, gs.Bd, gs.L, *_delays(np.random.default_rng(5),
                                 steps, 10, 20), steps, disturbance=dist)
    assert np.abs(Z[:, :gs.n] - run2.X).max() < 1e-9 * max(1.0, float(np.abs(run2.X).max()))
    assert st["ticks_outside"] > ctrl2.state["ticks_outside"] > 0
    if which == "sc1":
        assert st["late_samples"] == 1


def test_actuator_buffer_and_wire():
    act = ActuatorBuffer(size=16)
    assert act.step(0, [(0, 1.0, 2)]) == (-1, None)     # nothing scheduled yet
    assert act.step(1, []) == (-1, None)
    assert act.step(2, [(1, 2.0, 3)]) == (0, 1.0)
    assert act.step(3, []) == (1, 2.0)
    assert act.step(4, []) == (1, 2.0) and act.missed == 1     # hold the last applied
    act.step(5, [(2, 9.0, 4)])                                  # for a tick already past
    assert act.late == 1 and act.applied == 2
    b = encode_timed_command(70000, 70010, 0.25)
    assert len(b) == 13 and decode_timed_command(b) == (70000, 70010, 0.25)
    with pytest.raises(ValueError, match="13 bytes"):
        decode_timed_command(b[:-1])


def test_lags_and_box_follow_the_split_rule():
    assert lags_for_box(20, 20) == (10, 20) and box_for_lags(10, 20) == (21, 20)
    assert lags_for_box(21, 20, "half") == (10, 11) and box_for_lags(10, 11, "half") == (21, 22)
    for R1 in range(0, 30):
        for R2 in range(0, 30, 7):
            la, ls = lags_for_box(R1, R2)
            b1, b2 = box_for_lags(la, ls)
            assert b1 >= R1 and b2 >= R2
            # every round trip in the box has its one-way delays inside the lags
            assert all(q // 2 <= la and q - q // 2 <= ls for q in range(b1 + 1))


def test_separation_of_the_spectrum(gs):
    """Exact model: eig(A_T) = eig(delay-free (12)-(13) loop) + eig(Ad - K C) + zeros."""
    ctrl = Controller(gs, (), "T", lag_actuator=2, lag_sensor=3)
    mdl = loop.law_t_model(ctrl)
    ev = np.linalg.eigvals(mdl.A0)
    ref = np.concatenate([np.linalg.eigvals(loop.delay_free_loop(ctrl)),
                          np.linalg.eigvals(gs.Ad - gs.K @ gs.C)])
    for r in ref:
        assert np.min(np.abs(ev - r)) < 1e-6
    rest = np.sort(np.abs(ev))[: len(ev) - len(ref)]
    # the buffers' zero eigenvalue is defective: a Jordan block of size k computed in floating
    # point spreads to a circle of radius ~ (eps ||A||)^(1/k) (0.054 here with k up to 16, so a
    # fixed bound depends on the LAPACK build); the bound with the largest possible block
    k = len(rest)
    assert rest.max() < (k * np.finfo(float).eps * np.linalg.norm(mdl.A0, 2)) ** (1 / k)
    assert np.max(np.abs(ev)) == pytest.approx(np.max(np.abs(ref)), abs=1e-9)
    assert law_t.separation_error(gs, mdl) < 1e-9


def test_certificate_stored_and_reverified(certified, tmp_path):
    g2, reg = certified
    assert reg.certified and reg.box == [21, 20]
    c = reg.t_certificate
    assert c.rho < 1 and c.margin >= law_t.SAFETY * c.required
    e = g2.running_loop["T"]
    assert e["lag_actuator_samples"] == 10 and e["lag_sensor_samples"] == 20
    p = tmp_path / "g.h5"
    write_gains(p, g2)
    g3 = read_gains(p)
    chk = rl.verify_entry(g3, "T", g3.running_loop["T"])
    assert chk.ok and chk.margin > 0
    bad = dict(g3.running_loop["T"])
    P = np.array(bad["matrices"]["P"])
    P[0, 0] = -1.0
    bad["matrices"] = {"P": P}
    assert not rl.verify_entry(g3, "T", bad).ok
    bad = dict(g3.running_loop["T"], rtt_max_samples=np.array([40, 40]))
    assert "does not follow" in rl.verify_entry(g3, "T", bad).message
    # other gains (F0 of another design) do not re-verify with this P
    other = g3.replace(G=np.asarray(g3.G) * 3.0)
    assert not rl.verify_entry(other, "T", g3.running_loop["T"]).ok
    # a Controller with other lags than the certified ones is not "inside" a certified region
    ctrl = Controller(g3, (), "T", lag_actuator=12, lag_sensor=20)
    assert not ctrl.monitor.certified and "lags" in ctrl.monitor.reason


def _switching(n, lo, hi, period, phase):
    t = np.arange(n)
    return np.where(((t + phase) // period) % 2 == 0, lo, hi).astype(float)


def test_simulated_cases_of_the_issue():
    """Law T (lags covering 50) holds the issue's switching case where law D diverges near 3 s
    (links switching 2 <-> 50 samples every 0.3 s, out of phase); T with lags covering 70
    holds constant 70/70; T with lags too small for the switching RTTs (2, 5 samples) diverges.
    On the gains the issue was observed with: K of the spec's own filter (deployment.kalman:
    spec; law T's margin-chosen K of the current baseline also keeps law D here)."""
    gs = read_gains(SPEC_KALMAN)
    n, per = int(6.0 / gs.h), int(0.3 / gs.h)
    d = LinkDelays.from_samples(_switching(n, 2, 50, per, 0), _switching(n, 2, 50, per, per))
    res = run_simulation(gs, d, ["D", "T"], controller_options={"lag_actuator": 25,
                                                               "lag_sensor": 50})
    assert not res.runs["D"].stable and 2.0 < res.runs["D"].diverged_at_s < 4.0
    assert res.runs["T"].stable and res.runs["T"].max_abs_alpha_deg < 10
    const = LinkDelays.from_samples(np.full(n, 70.0), np.full(n, 70.0))
    res = run_simulation(gs, const, ["T"], controller_options={"lag_actuator": 35,
                                                              "lag_sensor": 70})
    assert res.runs["T"].stable
    # lags (2, 5) on the switching links: half the time outside (commands held, samples late)
    res = run_simulation(gs, d, ["T"], controller_options={"lag_actuator": 2, "lag_sensor": 5})
    assert not res.runs["T"].stable


def test_falsifier_inside_and_outside_the_certified_box(certified):
    from wncs_design.sim.falsify import falsify

    g2, _ = certified
    res = falsify(g2, "T", None, horizon=8 * 44, families=("constant",
                  "switching", "random_walk"), max_constant=3, random_walks=2, iterations=1,
                  batch=2, workers=1, progress=False)
    assert res.band == ((0, 21), (0, 20)) and not res.grows, res.summary()
    out = falsify(g2, "T", ((30, 40), (30, 40)), horizon=8 * 82, families=("constant",),
                  max_constant=2, workers=1, progress=False)
    assert out.grows, out.summary()


def test_spec_deployment_keys(tmp_path):
    from wncs_design.errors import SpecError
    from wncs_design.spec.loader import load_spec

    base = ("plant: {type: state_space, h: 0.01, L: 0, domain: discrete, A: [[0.9]], "
            "B: [[1.0]], C: [[1.0]]}\n")
    p = tmp_path / "s.yaml"
    p.write_text(base + "deployment: {law: T, t_rtt_max: 20}\n")
    assert load_spec(p).deployment == {"law": "T", "t_rtt_max": 20, "t_lags": (10, 20),
                                       "min_margin": 0.1, "t_rtt_cap": 60,
                                       "kalman": "margin", "tune": "kalman",
                                       "joint_evals": 400}
    p.write_text(base)
    assert load_spec(p).deployment["t_lags"] == (10, 20)
    for bad, field in (("{law: Q}", "deployment.law"), ("{t_rtt_max: -3}", "deployment.t_rtt_max"),
                       ("{lags: 3}", "deployment")):
        p.write_text(base + f"deployment: {bad}\n")
        with pytest.raises(SpecError, match=field):
            load_spec(p)
    p.write_text(base + "monitor: {action: switch, law: T}\n")
    with pytest.raises(SpecError, match="monitor.law"):
        load_spec(p)


def test_cli_certify_law_t_and_verify(tmp_path):
    import json
    import shutil
    import subprocess
    import sys

    g = tmp_path / "g.h5"
    shutil.copy(BASE, g)
    wncs = [sys.executable, "-m", "wncs_cli.main"]
    r = subprocess.run([*wncs, "certify", str(g), "--law", "T", "--t-rtt-max", "10",
                        "--no-idealised", "--json", "-o", str(g)], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["idealised_14"] == {"d_m": 5, "criteria": [], "searched": False, "source": "none"}
    (t,) = out["laws"]
    assert t["law"] == "T" and t["certified"]
    assert (t["lag_actuator_samples"], t["lag_sensor_samples"]) == (5, 10)
    assert (t["rtt1_max_samples"], t["rtt2_max_samples"]) == (11, 10)
    assert t["rtt2_max_ms"] == pytest.approx(50.0) and t["spectral_radius"] < 1
    # robustness at the plant input: r = 1 / the certified bound on ||T_u||inf, >= the peak
    assert t["input_margin"] == pytest.approx(1.0 / t["input_hinf_bound"])
    assert t["input_hinf_peak"] <= t["input_hinf_bound"] <= 1.2 * t["input_hinf_peak"]
    assert t["input_gain_range"] == pytest.approx([1 - t["input_margin"], 1 + t["input_margin"]])
    r = subprocess.run([*wncs, "verify", str(g)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "law T: certified rtt1 <= 11, rtt2 <= 10 samples, re-verified in numpy" in r.stdout
    assert f"robust to actuator gain errors within +-{100 * t['input_margin']:.2f} %, re-verified" \
        in r.stdout
    r = subprocess.run([*wncs, "certify", str(g), "--law", "T", "--no-idealised"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "certified rtt1 <= 11 (55 ms), rtt2 <= 10 (50 ms)" in r.stdout
    assert (f"stable for any actuator gain error within +-{100 * t['input_margin']:.2f} %, "
            "constant or time-varying") in r.stdout
    assert "idealised (14): not searched (--idealised none)" in r.stdout
    assert "d in [" not in r.stdout
    # the Controller built on that file runs law T at the certified lags, its monitor certified
    ctrl = Controller(read_gains(g), (), "T")
    assert (ctrl.La, ctrl.Ls) == (5, 10) and ctrl.monitor.certified


def test_actuator_limits_apply_to_law_t(gs):
    """The limited u is what law T sends and what its prediction (19) uses; a non-finite
    sample is rejected before it reaches the sample buffer."""
    ctrl = Controller(gs, (), "T", lag_actuator=2, lag_sensor=3, u_max=0.01, u_min=-0.01)
    from wncs_design.runtime.controller import Arrival

    us = []
    for k in range(60):
        arr = [Arrival(0, k - 3, 0.3, k - 1), Arrival(1, k - 1, 0.5, k - 1)] if k > 3 else []
        us.append(ctrl.step(k, arr, 0.0)[0])
        ctrl.prepare_next()
    assert max(abs(u) for u in us) == pytest.approx(0.01) and ctrl.state["u_limited"] > 0
    assert np.array_equal(ctrl._u_at(59), np.array([us[59]]))
    rej = ctrl.rejected
    ctrl.step(60, [Arrival(1, 59, float("nan"), 59)], 0.0)
    assert ctrl.rejected == rej + 1 and ctrl.samples.take(59)[1][1] is False


def test_wncs_run_with_deployment_law_t(tmp_path):
    """The default spec (it deploys law T): the kalman stage certifies law T's running loop for the final
    gains at the spec's lags, the simulate stage runs T beside A-C, the report states the box."""
    from wncs_design.pipeline.run import Options, run_pipeline
    from wncs_design.spec.loader import default_spec_path

    gp = tmp_path / "start.h5"
    write_gains(gp, read_gains(BASE))
    spec = tmp_path / "spec.yaml"
    text = default_spec_path().read_text()   # the default spec deploys T, t_rtt_max 20
    assert "law: T" in text and "t_rtt_max: 20" in text
    spec.write_text(text)
    opts = Options(gains=str(gp), delays="0:20", duration_s=2.0, predictors="persistence",
                   solvers=("CLARABEL",), workers=1, progress=False)
    res = run_pipeline(spec, tmp_path / "out", options=opts)
    assert res.ok
    st = res.manifest["stages"]
    sim = (next(x for x in st if x["name"] == "simulate") if isinstance(st, list)
           else st["simulate"])["facts"]
    assert sim["controllers"][-1] == "T" and sim["summary"]["T"]["stable"]
    g = read_gains(tmp_path / "out" / "gains.h5")
    e = g.running_loop["T"]
    assert e["certified"] and list(e["rtt_max_samples"]) == [21, 20]
    assert rl.verify_entry(g, "T", e).ok
    html = (tmp_path / "out" / "report.html").read_text()
    assert "max [21, 20] samples" in html
