"""Identification of the joint model (31) (wncs_design.identify: joint, arx, fit, spec_io, excite;
wncs identify, gen-io).

Acceptance (issue 5): logs from known parameters, noise std 0.5 % of the output range, 5-sample
delay -> a1, a2, b1 within 1 % and L exactly, for several parameter sets.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import PAPER_AD, PAPER_BD, SPECS

from wncs_design.errors import DataError
from wncs_design.formats.iolog import Experiment
from wncs_design.identify import fit as I
from wncs_design.identify import joint as J
from wncs_design.identify.arx import arx_fit
from wncs_design.identify.excite import gen_joint_log, make_signal, noise_std
from wncs_design.identify.spec_io import write_identified_spec
from wncs_design.lti.plant import zoh

H = 0.005
SPEC = SPECS / "pendulum_manipulator.yaml"

# (a1, a2, b1): the paper's Table 1 values and joints that are slower, faster, overdamped,
# lightly damped and stiffer (omega_n = sqrt(a2) from 12 to 50 rad/s, zeta 0.13 to 1.4).
PARAM_SETS = [
    (35.18, 361.7, 361.7),   # Table 1 (zeta = 0.92)
    (12.0, 150.0, 90.0),     # slow, zeta = 0.49, DC gain 0.6
    (60.0, 400.0, 800.0),    # overdamped (zeta = 1.5), DC gain 2
    (8.0, 900.0, 500.0),     # lightly damped (zeta = 0.13)
    (80.0, 2500.0, 2500.0),  # stiff joint (omega_n = 50 rad/s)
]


def _exp(p, L=5, kind="prbs", duration=30.0, seed=7, noise="0.5%"):
    g = gen_joint_log(*p, H, L, kind=kind, duration=duration, noise=noise, seed=seed)
    return Experiment(g.u, g.outputs["theta"], H, f"{kind}-{seed}")


def _rel_err(res, p):
    return np.array([getattr(res, k) / v - 1.0 for k, v in zip(J.PARAMS, p, strict=True)])


# ---------------------------------------------------------------------------- the sampled model
@pytest.mark.parametrize("p", PARAM_SETS + [(20.0, 100.0, 50.0)])  # last: critically damped
def test_joint_zoh_matches_scipy_expm(p):
    # the fast Taylor/squaring ZOH against plant.zoh (scipy expm, Pade): agree to rounding
    Ad, Bd = J.joint_zoh(*p, H)
    Ar, Br = J.joint_zoh_reference(*p, H)
    np.testing.assert_allclose(Ad, Ar, rtol=0, atol=1e-13)
    np.testing.assert_allclose(Bd, Br, rtol=0, atol=1e-13)


def test_casadi_symbolic_expm_matches_scipy():
    import casadi as ca

    p = np.array([35.18, 361.7, 361.7])
    M = np.array([[0.0, 1.0, 0.0], [-p[1], -p[0], p[2]], [0.0, 0.0, 0.0]]) * H
    E = np.array(I.casadi_expm(ca.DM(M), squarings=J.expm_squarings(p, H)))
    Ad, Bd = zoh(M[:2, :2] / H, M[:2, 2:] / H, H)
    np.testing.assert_allclose(E[:2, :2], Ad, atol=1e-13)
    np.testing.assert_allclose(E[:2, 2:], Bd, atol=1e-13)


def test_joint_model_is_the_theta_block_of_eq35(paper_spec):
    # (33)-(34): the joint rows do not involve alpha, so the theta block of (35) IS model (31)
    Ad, Bd = J.joint_zoh(35.18, 361.7, 361.7, H)
    np.testing.assert_allclose(Ad, PAPER_AD[2:, 2:], atol=5e-5)  # (35) printed to 4 decimals
    np.testing.assert_allclose(Bd, PAPER_BD[2:, 0], atol=5e-5)
    np.testing.assert_allclose(Ad, paper_spec.plant.Ad[2:, 2:], atol=1e-13)


def test_simulate_joint_matches_a_plain_loop():
    rng = np.random.default_rng(1)
    u = rng.normal(size=300)
    L, x0 = 5, np.array([0.1, -2.0])
    y = J.simulate_joint(12.0, 150.0, 90.0, H, L, u, x0=x0)
    Ad, Bd = J.joint_zoh_reference(12.0, 150.0, 90.0, H)
    x, ref = x0.copy(), []
    for k in range(u.size):  # x[k+1] = Ad x[k] + Bd u[k-L], u[k<0] = 0
        ref.append(x[0])
        x = Ad @ x + Bd * (u[k - L] if k >= L else 0.0)
    np.testing.assert_allclose(y, ref, rtol=0, atol=1e-12)


def test_noise_is_half_a_percent_of_the_range():
    g = gen_joint_log(35.18, 361.7, 361.7, H, 5, duration=20.0, noise="0.5%", seed=3)
    clean = gen_joint_log(35.18, 361.7, 361.7, H, 5, duration=20.0, noise=0.0, seed=3)
    std = 0.005 * np.ptp(clean.outputs["theta"])
    assert g.noise_std["theta"] == pytest.approx(std, rel=1e-12)
    # the realised noise has that std (24 000 samples: +-1.5 % at 3 sigma)
    assert np.std(g.outputs["theta"] - clean.outputs["theta"]) == pytest.approx(std, rel=0.015)
    assert noise_std("0.002", clean.outputs["theta"]) == 0.002


@pytest.mark.parametrize("kind", ["prbs", "chirp", "steps"])
def test_signals_have_the_requested_amplitude(kind):
    u = make_signal(kind, 4000, H, 361.7, 0.3, np.random.default_rng(0))
    assert u.shape == (4000,) and np.max(np.abs(u)) <= 0.3 + 1e-12
    assert np.ptp(u) > 0.3  # it moves over most of the range


# ---------------------------------------------------------------------------- acceptance
@pytest.mark.parametrize("p", PARAM_SETS)
def test_recovers_parameters_within_1_percent(p):
    res = I.identify([_exp(p)], 5)
    err = _rel_err(res, p)
    assert np.all(np.abs(err) < 0.01), err  # issue 5 acceptance: within 1 %
    assert res.L == 5 and res.method.endswith("casadi+IPOPT")
    # the standard errors are honest: the errors are within 4.5 of them (deterministic seed)
    z = [(getattr(res, k) - v) / res.stderr[k] for k, v in zip(J.PARAMS, p, strict=True)]
    assert np.all(np.abs(z) < 4.5), z
    for k, v in zip(J.PARAMS, p, strict=True):
        lo, hi = res.ci95[k]
        assert lo < getattr(res, k) < hi and hi - lo < 0.02 * v
    assert res.whiteness["white"]  # right model: white residuals
    # held-out NRMSE is the noise floor: noise std / std(theta) ~ 2 %
    assert res.nrmse_on == "held-out" and 0.5 < res.nrmse_percent < 5.0


@pytest.mark.parametrize("p", [PARAM_SETS[0], PARAM_SETS[1], PARAM_SETS[3]])
def test_estimates_the_5_sample_delay_exactly(p):
    res = I.identify([_exp(p, seed=11)], None, estimate_delay=True, max_delay=20, method="scipy")
    assert res.L == 5 and res.delay_estimated
    assert min(res.delay_costs, key=res.delay_costs.get) == 5
    assert np.all(np.abs(_rel_err(res, p)) < 0.01)


@pytest.mark.parametrize("L", [0, 13])
def test_estimates_other_delays(L):
    p = (20.0, 250.0, 150.0)
    res = I.identify([_exp(p, L=L, seed=4)], 5, estimate_delay=True, max_delay=20,
                     method="scipy")
    assert res.L == L
    assert np.all(np.abs(_rel_err(res, p)) < 0.01)


def test_casadi_and_scipy_agree():
    # two independent optimizers of the same output-error cost reach the same minimizer
    e = _exp(PARAM_SETS[1], seed=5)
    a = I.identify([e], 5, method="casadi")
    b = I.identify([e], 5, method="scipy")
    assert a.method != b.method
    for k in J.PARAMS:
        # both converge to ~1e-8 relative; the minimizer is determined to far better than its
        # 1e-3 standard error, so 1e-6 separates "same minimizer" from "different"
        assert getattr(a, k) == pytest.approx(getattr(b, k), rel=1e-6)
        assert a.stderr[k] == pytest.approx(b.stderr[k], rel=1e-4)


def test_several_experiments_and_signals():
    p = PARAM_SETS[3]
    exps = [_exp(p, kind="steps", duration=20.0, seed=1), _exp(p, kind="chirp", duration=20.0)]
    res = I.identify(exps, 5)
    assert np.all(np.abs(_rel_err(res, p)) < 0.01)
    assert res.x0s.shape == (2, 2) and res.n_samples == 8000


def test_arx_start_and_steiglitz_mcbride_reduce_bias():
    # plain ARX is biased by output noise; SM iterations bring the start close to the truth
    p = PARAM_SETS[0]
    e = _exp(p, seed=2)
    plain = arx_fit([e], 5)
    sm = arx_fit([e], 5, sm_iters=20)
    assert sm.p is not None
    err_sm = abs(sm.p[0] / p[0] - 1)
    assert err_sm < 0.05
    assert plain.p is None or abs(plain.p[0] / p[0] - 1) > err_sm


# ---------------------------------------------------------------------------- residual tests
def test_wrong_delay_gives_coloured_residuals_and_worse_fit():
    e = _exp(PARAM_SETS[0], seed=6)
    right = I.identify([e], 5, method="scipy")
    wrong = I.identify([e], 2, method="scipy")
    assert right.whiteness["white"] and not wrong.whiteness["white"]
    assert wrong.whiteness["ljung_box_p"] < 1e-6
    assert wrong.nrmse_percent > 1.5 * right.nrmse_percent


def test_whiteness_on_known_sequences():
    rng = np.random.default_rng(0)
    white = rng.normal(size=5000)
    assert I.whiteness([white])["white"]
    ar = np.zeros(5000)
    for k in range(1, 5000):
        ar[k] = 0.5 * ar[k - 1] + white[k]
    w = I.whiteness([ar])
    assert not w["white"] and w["autocorr"][0] == pytest.approx(0.5, abs=0.05)
    # Ljung-Box by hand for the first lags
    n = ar.size
    e = ar - ar.mean()
    r = np.array([e[:-k] @ e[k:] for k in range(1, 26)]) / (e @ e)
    Q = n * (n + 2) * np.sum(r**2 / (n - np.arange(1, 26)))
    assert w["ljung_box_Q"] == pytest.approx(Q, rel=1e-12)


# ---------------------------------------------------------------------------- bad logs
def test_constant_input_is_not_exciting():
    e = Experiment(np.full(2000, 0.1), np.random.default_rng(0).normal(size=2000), H, "c.csv")
    with pytest.raises(DataError, match=r"c\.csv.*not exciting enough.*constant"):
        I.identify([e], 5)


def test_single_sine_is_not_exciting_enough_with_condition_number():
    t = np.arange(8000) * H
    u = 0.2 * np.sin(2 * np.pi * 2 * t)
    y = J.simulate_joint(35.18, 361.7, 361.7, H, 5, u)
    u, y = u[3000:], y[3000:] + np.random.default_rng(0).normal(0, 2e-3, 5000)  # steady state
    with pytest.raises(DataError, match=r"sine\.csv: not exciting enough.*condition number"):
        I.identify([Experiment(u, y, H, "sine.csv")], 5)


def test_too_short():
    e = _exp(PARAM_SETS[0], duration=0.3)
    with pytest.raises(DataError, match="too short"):
        I.identify([e], 5)


# ---------------------------------------------------------------------------- the commands
def _cli(capsys, *argv):
    from wncs_cli.main import main

    with pytest.raises(SystemExit) as ex:
        main([str(a) for a in argv])
    out = capsys.readouterr()
    return ex.value.code, out.out, out.err


@pytest.fixture(scope="module")
def gen_log(tmp_path_factory):
    """A 30 s gen-io log of the paper's spec (PRBS, 0.5 % noise, L = 5)."""
    from wncs_cli.main import main

    path = tmp_path_factory.mktemp("io") / "run.csv"
    with pytest.raises(SystemExit) as ex:
        main(["gen-io", str(SPEC), "--duration", "30", "--seed", "2", "-o", str(path)])
    assert ex.value.code == 0
    return path


def test_gen_io_writes_a_readable_log(gen_log):
    from wncs_design.formats.iolog import read_log

    lg = read_log(gen_log, h=H)
    assert lg.N == 6000 and lg.h == pytest.approx(H) and set(lg.outputs) == {"theta"}
    assert lg.t[0] == 0.0 and np.allclose(np.diff(lg.t), H)
    assert set(np.round(np.unique(lg.u), 12)) == {-0.2, 0.2}  # PRBS at the default amplitude


def test_identify_cli_writes_a_spec_that_loads_and_designs(capsys, gen_log, tmp_path):
    from wncs_design.spec.loader import load_spec

    out = tmp_path / "identified.yaml"
    code, stdout, err = _cli(capsys, "identify", gen_log, "--spec", SPEC, "-o", out, "--json")
    assert code == 0, err
    d = json.loads(stdout)
    for k, v in zip(J.PARAMS, PARAM_SETS[0], strict=True):
        assert d[k] == pytest.approx(v, rel=0.01)
    assert d["L"] == 5 and d["whiteness"]["white"] and d["output"] == str(out)
    s = load_spec(out)
    assert [s.plant.params[k] for k in J.PARAMS] == pytest.approx([d[k] for k in J.PARAMS],
                                                                  rel=1e-9)
    prov = s.plant.raw["provenance"]["identify"]
    import hashlib

    assert prov["logs"][0]["sha256"] == hashlib.sha256(gen_log.read_bytes()).hexdigest()
    assert prov["source_spec_sha256"] == load_spec(SPEC).sha256 and prov["L"] == 5
    assert "casadi" in prov["method"] and prov["tool_version"]
    # comments of the source spec are kept
    assert "Table 1 prints l1 = 0.594" in out.read_text()
    # the identified spec feeds the downstream design (the plant build and the nominal servo)
    p = s.plant.build()
    assert p.Ad.shape == (4, 4) and p.L == 5
    # a1, a2, b1 within 1 % -> every entry of Ad within ~1 % of the paper's (35)
    np.testing.assert_allclose(p.Ad, load_spec(SPEC).plant.Ad, rtol=0.01, atol=1e-4)
    code, _, err = _cli(capsys, "design", out, "-o", tmp_path / "gains.h5")
    assert code == 0, err
    # identifying again from the identified spec replaces the provenance block, not appends
    out2 = tmp_path / "again.yaml"
    code, _, err = _cli(capsys, "identify", gen_log, "--spec", out, "-o", out2)
    assert code == 0, err
    assert out2.read_text().count("provenance:") == 1


@pytest.mark.slow
def test_identify_then_synth_lmi(capsys, gen_log, tmp_path):
    # issue 5 acceptance: the identified spec feeds straight into synth-lmi. A narrow d_M range
    # and no LQR scan keep the synthesis to ~10 s of CPU; the certificate is still verified.
    from wncs_cli.main import cli

    from wncs_design.formats.gainfile import read_gains

    if "synth-lmi" not in cli.commands:
        pytest.skip("synth-lmi is not available; identify -> design is tested above")
    src = tmp_path / "spec.yaml"
    src.write_text(SPEC.read_text().replace("d_M_range: [6, 45]", "d_M_range: [6, 10]", 1))
    out = tmp_path / "identified.yaml"
    assert _cli(capsys, "identify", gen_log, "--spec", src, "-o", out)[0] == 0
    code, _, err = _cli(capsys, "synth-lmi", out, "--no-scan", "--max-iters", "1",
                        "--time-budget", "5", "--quiet", "-o", tmp_path / "g.h5")
    assert code == 0, err
    gs = read_gains(tmp_path / "g.h5")
    assert gs.L == 5 and 6 <= gs.d_M <= 10 and gs.certificate.get("certified")
    # the gain file carries the identified plant: its Ad is the ZOH of the identified a1, a2, b1
    from wncs_design.spec.loader import load_spec

    np.testing.assert_allclose(gs.Ad, load_spec(out).plant.Ad, rtol=0, atol=1e-12)


def test_identify_cli_text_and_estimated_delay(capsys, gen_log):
    code, out, err = _cli(capsys, "identify", gen_log, "--spec", SPEC, "--estimate-delay",
                          "--method", "scipy", "--max-delay", "12")
    assert code == 0, err
    assert "L = 5 samples (estimated)" in out and "a1 = 35." in out and "NRMSE" in out
    assert "residuals white" in out and "condition number" in out


def test_identify_cli_bad_log_is_one_line_exit_2(capsys, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,u,theta\n0,0,0\n0.005,0.1,\n")
    code, out, err = _cli(capsys, "identify", bad, "--spec", SPEC)
    assert code == 2 and err.strip().count("\n") == 0
    assert f"{bad}:3:" in err and "missing value" in err and "Traceback" not in err


def test_identify_cli_wrong_plant_type(capsys, tmp_path, gen_log):
    spec = tmp_path / "ss.yaml"
    spec.write_text("plant:\n  type: state_space\n  domain: discrete\n  h: 0.005\n  L: 5\n"
                    "  A: [[0.9]]\n  B: [[0.1]]\n  C: [[1]]\n")
    code, _, err = _cli(capsys, "identify", gen_log, "--spec", spec)
    assert code == 2 and "plant.type" in err and "pendulum_manipulator" in err


def test_gen_io_alpha_is_refused_when_it_diverges(capsys, tmp_path):
    code, _, err = _cli(capsys, "gen-io", SPEC, "--outputs", "theta,alpha", "-o",
                        tmp_path / "a.csv")
    assert code == 2 and "open-loop unstable" in err


def test_gen_io_h5_and_identify(capsys, tmp_path):
    log = tmp_path / "run.h5"
    code, _, err = _cli(capsys, "gen-io", SPEC, "--signal", "chirp", "--duration", "30",
                        "--noise", "0.001", "-o", log)
    assert code == 0, err
    code, out, err = _cli(capsys, "identify", log, "--spec", SPEC, "--json")
    assert code == 0, err
    d = json.loads(out)
    for k, v in zip(J.PARAMS, PARAM_SETS[0], strict=True):
        assert d[k] == pytest.approx(v, rel=0.01)



def test_identify_uses_the_specs_logs_and_resamples_when_told(capsys, tmp_path):
    from wncs_design.formats.iolog import write_log_csv

    g = gen_joint_log(*PARAM_SETS[1], H, 5, duration=30.0, seed=9)
    keep = np.ones(g.t.size, bool)
    keep[100] = False  # a dropped sample: the step before sample 100 (line 102) is 2 h
    write_log_csv(tmp_path / "run.csv", g.t[keep], g.u[keep], {"theta": g.outputs["theta"][keep]})
    spec = tmp_path / "s.yaml"
    spec.write_text(SPEC.read_text().replace("\nrequirements:", "\nlogs: [run.csv]\n\n"
                                             "requirements:", 1))
    code, _, err = _cli(capsys, "identify", "--spec", spec)
    assert code == 2 and "run.csv:102: non-uniform time: step 0.01 s" in err and "--resample" in err
    code, out, err = _cli(capsys, "identify", "--spec", spec, "--resample", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["logs"] == [str(tmp_path / "run.csv")]
    for k, v in zip(J.PARAMS, PARAM_SETS[1], strict=True):
        assert d[k] == pytest.approx(v, rel=0.01)


@pytest.mark.parametrize(("num", "den"), [([0.0, 0.0043, 0.0041], [1.0, -1.83, 0.84]),
                                          ([1.0], [1.0, -1.999, 0.9991]),  # |z| = 0.9995
                                          ([0.3, 0.2, 0.1], [1.0, 0.5, 0.2])])
def test_banded_lfilter_matches_scipy_signal(num, den):
    from scipy import signal

    x = np.random.default_rng(0).normal(size=12000)
    ref = signal.lfilter(num, den, x)
    # the same recursion in another order of operations: rounding only (grows with the
    # impulse response's length near the unit circle)
    np.testing.assert_allclose(J.lfilter(num, den, x), ref, rtol=0,
                               atol=1e-10 * np.abs(ref).max())


def test_falls_back_to_scipy_without_casadi(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "casadi", None)  # import casadi -> ImportError
    p = PARAM_SETS[2]
    res = I.identify([_exp(p, duration=20.0)], 5, method="casadi")
    assert res.method.endswith("scipy least_squares")
    assert any("casadi not installed" in n for n in res.notes)
    assert np.all(np.abs(_rel_err(res, p)) < 0.01)


def test_identified_spec_from_a_flow_style_spec(tmp_path):
    from wncs_design.spec.loader import load_spec

    src = tmp_path / "flow.yaml"
    src.write_text("plant: {type: pendulum_manipulator, h: 0.005, L: 5, params: {m1: 0.224, "
                   "l1: 0.297, J1: 6.6008e-3, L0: 0.85, a1: 30, a2: 300, b1: 300}}\n"
                   "design: {d_m: 5, d_M_range: [5, 20]}\n")
    spec = load_spec(src)
    g = gen_joint_log(*PARAM_SETS[1], H, 7, duration=20.0, seed=8)
    e = Experiment(g.u, g.outputs["theta"], H, "x.csv")
    res = I.identify([e], None, estimate_delay=True, max_delay=10, method="scipy")
    assert res.L == 7

    class _Log:  # the fields write_identified_spec records from an IOLog
        path, sha256, N, resampled = "x.csv", "0" * 64, e.N, False

    out = write_identified_spec(spec, res, [_Log()], tmp_path / "out.yaml")
    back = load_spec(out)
    assert back.plant.L == 7 and back.design.d_m == 7  # d_m follows L (it equalled the old L)
    assert back.design.d_M_range == (7, 20)
    assert back.plant.params["a2"] == pytest.approx(res.a2, rel=1e-9)
    assert back.plant.raw["provenance"]["identify"]["previous"]["L"] == 5


def test_identified_spec_elsewhere_keeps_naming_the_same_files(capsys, tmp_path):
    from wncs_design.formats.iolog import write_log_csv
    from wncs_design.spec.loader import load_spec

    src_dir, out_dir = tmp_path / "project", tmp_path / "results" / "run1"
    src_dir.mkdir()
    out_dir.parent.mkdir()  # only the last folder of an output path is created
    g = gen_joint_log(*PARAM_SETS[0], H, 5, duration=20.0, seed=12)
    write_log_csv(src_dir / "run.csv", g.t, g.u, g.outputs)
    text = SPEC.read_text().replace("\nrequirements:", "\nlogs:\n  - run.csv   # the log\n\n"
                                    "requirements:", 1)
    text = text.replace("model: {preset: wifi-5ghz}\n    - name: sensor2",
                        "trace: {file: traces/rtt1.csv, column: rtt1}\n    - name: sensor2", 1)
    (src_dir / "s.yaml").write_text(text)
    out = out_dir / "identified.yaml"
    code, _, err = _cli(capsys, "identify", "--spec", src_dir / "s.yaml", "-o", out)
    assert code == 0, err
    back = load_spec(out)
    assert [p.resolve() for p in back.logs] == [(src_dir / "run.csv").resolve()]
    trace = back.raw["network"]["nodes"][0]["trace"]["file"]
    assert (out_dir / trace).resolve() == (src_dir / "traces" / "rtt1.csv").resolve()
    assert "# the log" in out.read_text()  # edited in place, comments kept


def test_delay_search_agrees_with_brute_force():
    # every L in 0..7 fitted in full (output error, common samples): the search picks its argmin
    # (L > true + 2 is left out: there the fit runs off towards an infinitely fast joint)
    p = PARAM_SETS[4]
    e = _exp(p, L=5, duration=20.0, seed=21)
    res = I.identify([e], None, estimate_delay=True, max_delay=7, method="scipy")
    est = [e.split(0.3)[0]]
    k0 = 7 + 2
    brute = {}
    for d in range(8):
        brute[d] = I.delay_cost(est, d, k0, np.array(p), max_nfev=500)
    assert res.L == min(brute, key=brute.get) == 5
    for d, c in res.delay_costs.items():
        assert c == pytest.approx(brute[d], rel=1e-6)


def test_standard_errors_match_monte_carlo_spread():
    # 12 noise realisations: the spread of the estimates vs the mean reported standard error.
    # With 12 draws the sample std / sigma has a chi(11)/sqrt(11) law: 99.9 % within [0.4, 1.7].
    p = PARAM_SETS[1]
    est, se = [], []
    for seed in range(12):
        r = I.identify([_exp(p, duration=15.0, seed=200 + seed)], 5, method="scipy")
        est.append([getattr(r, k) for k in J.PARAMS])
        se.append([r.stderr[k] for k in J.PARAMS])
    ratio = np.std(est, axis=0, ddof=1) / np.mean(se, axis=0)
    assert np.all((ratio > 0.4) & (ratio < 1.7)), ratio
    # and no bias beyond 3 standard errors of the mean
    bias = np.mean(est, axis=0) - np.array(p)
    assert np.all(np.abs(bias) < 3 * np.mean(se, axis=0) / np.sqrt(12) + 1e-12), bias
