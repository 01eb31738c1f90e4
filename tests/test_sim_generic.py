"""Generic loops (issue 15): any n, m, q and any assignment of outputs to nodes; the paper's
system gives the same figures as before the change."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent / "data"))
from make_sim_regression import ARRAYS, CASES, fingerprint, run  # noqa: E402

NAN = float("nan")
INF = float("inf")

# Produced on the tree BEFORE the generic-loop change (commit 4549cc8) by
#     .venv/bin/python tests/data/make_sim_regression.py
# Per case/controller: stable, diverged_at_s, rms_tracking_deg, max_abs_alpha_deg, max_abs_u,
# then a fingerprint (finite count, sum, weighted sum) of x, u, u_plant, alpha_meas, xhat, H.
BEFORE = {'calm/A': [True,
                      NAN,
                      1.3283483145803114,
                      0.7329118800281128,
                      0.11282664679417488,
                      [6400, 98.2700226946773, 396.6774345446864],
                      [1600, 82.26737268233776, 330.22441466791963],
                      [1600, 81.72826041639463, 328.4631694502337],
                      [1600, 0.2649813777416953, -0.4047814871415958],
                      [6400, 100.00812625794629, 367.662867245343],
                      [1600, 0.0, 0.0]],
           'calm/B': [True,
                      NAN,
                      1.3920909337863159,
                      0.7226405882859196,
                      0.11490562319479238,
                      [6400, 97.33593402999011, 393.3654431727022],
                      [1600, 81.4075412828586, 326.90705639440307],
                      [1600, 80.87328746264757, 325.1546578119908],
                      [1600, 0.28502727118311927, -0.3230499803396405],
                      [6400, 99.07317817250023, 364.24179347951303],
                      [1600, 8000.0, 31970.0]],
           'calm/C': [True,
                      NAN,
                      1.3920909337863159,
                      0.7226405882859196,
                      0.11490562319479238,
                      [6400, 97.33593402999011, 393.3654431727022],
                      [1600, 81.4075412828586, 326.90705639440307],
                      [1600, 80.87328746264757, 325.1546578119908],
                      [1600, 0.28502727118311927, -0.3230499803396405],
                      [6400, 99.07317817250023, 364.24179347951303],
                      [1600, 8000.0, 31970.0]],
           'calm/D': [True,
                      NAN,
                      1.3424058687064193,
                      0.526449416262565,
                      0.11683580587068078,
                      [6400, 98.13598345117316, 399.40460680654246],
                      [1600, 82.45361520038037, 331.41709979248856],
                      [1600, 81.90660347965826, 328.4157990520338],
                      [1600, 0.331204824260268, -0.15068122650382199],
                      [6400, 100.9148907595856, 370.28262430011773],
                      [1600, 11369.0, 45498.0]],
           'calm/C:oracle': [True,
                             NAN,
                             1.3920909337863159,
                             0.7226405882859196,
                             0.11490562319479238,
                             [6400, 97.33593402999011, 393.3654431727022],
                             [1600, 81.4075412828586, 326.90705639440307],
                             [1600, 80.87328746264757, 325.1546578119908],
                             [1600, 0.28502727118311927, -0.3230499803396405],
                             [6400, 99.07317817250023, 364.24179347951303],
                             [1600, 8000.0, 31970.0]],
           'moderate/A': [False,
                          3.39,
                          INF,
                          29.44389800332085,
                          1.078547864245803,
                          [2712, 62.40558642223458, 252.0308650996703],
                          [678, 35.33837479804321, 143.2346934120714],
                          [678, 29.03999150373619, 116.94900457447072],
                          [678, 17.681751172045523, 70.0503882211385],
                          [2712, -7.811301967552381, -11.043790065860327],
                          [1600, -922.0, -3685.0]],
           'moderate/B': [False,
                          3.455,
                          INF,
                          29.28387922849859,
                          0.9991145457912599,
                          [2764, 77.26300912376834, 303.0898260517945],
                          [691, 35.722386962887796, 142.3054001033473],
                          [691, 30.490713581973615, 120.3235564988736],
                          [691, 19.607086415642275, 78.77252224972723],
                          [2764, -23.221406037058575, -51.4116361825194],
                          [1600, 2546.0, 10160.0]],
           'moderate/C': [False,
                          3.305,
                          INF,
                          28.93299377722368,
                          0.8388389511788605,
                          [2644, 29.309273182050628, 126.297538540103],
                          [661, 26.918690976320203, 106.76274584465666],
                          [661, 21.990396105722024, 85.73017215863234],
                          [661, 12.237098193445144, 50.01281938949072],
                          [2644, -18.398064782186456, -48.08598207216331],
                          [1600, 8416.0, 33593.0]],
           'moderate/D': [True,
                          NAN,
                          1.7108196992430988,
                          1.43117969844849,
                          0.1311151497503048,
                          [6400, 99.20854922326052, 395.5862515189806],
                          [1600, 85.233778723863, 338.9685743904462],
                          [1600, 84.68613076432925, 338.3887834843025],
                          [1600, 0.28814414798146804, 2.2866260571650754],
                          [6400, 91.58187942587774, 362.5665559849156],
                          [1600, 18240.0, 72859.0]],
           'moderate/C:oracle': [False,
                                 3.315,
                                 INF,
                                 29.748408165514643,
                                 0.9201950758826801,
                                 [2652, 36.96203572087728, 141.13140679221513],
                                 [663, 30.732829708003848, 122.96964617615367],
                                 [663, 25.435434317314886, 100.56709668370345],
                                 [663, 11.74659670558378, 47.45673824604772],
                                 [2652, -12.41264050265069, -39.63637325421462],
                                 [1600, 8355.0, 33381.0]],
           'severe/A': [True,
                        NAN,
                        10.525241219478055,
                        19.518067939311226,
                        0.6311853426605455,
                        [6400, 117.48531776815202, 466.1113801201724],
                        [1600, 114.05671206245586, 455.1438199698147],
                        [1600, 113.93563532507494, 454.0493557285194],
                        [1600, -0.15660342876794164, 0.06222002047655195],
                        [6400, 7.60379029298619, 91.84078978130711],
                        [1600, 0.0, 0.0]],
           'severe/B': [True,
                        NAN,
                        9.107012342872997,
                        17.638731053818923,
                        0.5406099762657615,
                        [6400, 116.21516752340582, 460.56985005711135],
                        [1600, 112.84781098920192, 450.16591045749203],
                        [1600, 112.7272943989696, 449.11026722461435],
                        [1600, -0.17505575506899262, -0.014006942190633254],
                        [6400, 28.866678258730417, 175.39758577705626],
                        [1600, 8000.0, 31970.0]],
           'severe/C': [True,
                        NAN,
                        13.436762267815542,
                        19.277993805925693,
                        0.7667209885536393,
                        [6400, 123.15011555169242, 487.8701177790261],
                        [1600, 125.10496047487487, 499.30615948036467],
                        [1600, 125.16291897915362, 498.45925463562446],
                        [1600, 0.07323541432690206, 0.9724609293602029],
                        [6400, -9.315064445186906, 30.249391660047536],
                        [1600, 12859.0, 51374.0]],
           'severe/D': [True,
                        NAN,
                        1.3845037264917177,
                        1.1950638097130115,
                        0.11925062042366286,
                        [6400, 102.54586742152063, 403.88337726580306],
                        [1600, 87.91925242316512, 349.5605197246921],
                        [1600, 87.38688813800296, 347.4046678803998],
                        [1600, -0.6778254779289269, -2.0281517546511276],
                        [6400, 99.328295486643, 468.53687072880774],
                        [1600, 16609.0, 66338.0]],
           'severe/C:oracle': [True,
                               NAN,
                               15.122437957845609,
                               21.78245904445163,
                               0.8504573820502701,
                               [6400, 125.66786626052159, 498.35645095907194],
                               [1600, 129.5542348590505, 517.1916070521837],
                               [1600, 129.67701705856467, 516.6687407997756],
                               [1600, 0.1626395531539604, 1.3333933914243303],
                               [6400, -20.99347915159592, -19.653338160161468],
                               [1600, 12658.0, 50606.0]]}


def _close(a, b, rtol=1e-9, atol=1e-9):
    if isinstance(a, bool) or isinstance(b, bool):
        return a == b
    if isinstance(a, list):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b, strict=True))
    if math.isnan(b):
        return math.isnan(a)
    return a == b or abs(a - b) <= atol + rtol * abs(b)


@pytest.mark.parametrize("case", list(CASES))
def test_paper_system_same_figures_as_before(case):
    res = run(case)
    for name, r in res.runs.items():
        s = r.summary()
        got = [s["stable"], s["diverged_at_s"], s["rms_tracking_deg"], s["max_abs_alpha_deg"],
               s["max_abs_u"]] + [fingerprint(getattr(r, a)) for a in ARRAYS]
        want = BEFORE[f"{case}/{name}"]
        assert _close(got, want), (case, name, got, want)


# ------------------------------------------------------------------ generic plants

DC_MOTOR = """\
name: dc_motor
plant:
  type: state_space
  domain: continuous
  h: 0.01
  L: 1
  states: [angle, speed, current]
  inputs: [voltage]
  outputs: [angle]
  tracked: [angle]
  units: {angle: rad, speed: rad/s, current: A, voltage: V}
  A: [[0, 1, 0], [0, -10, 1], [0, -0.02, -2]]
  B: [[0], [0], [2]]
  C: [[1, 0, 0]]
  C_track: [[1, 0, 0]]
  u_min: -12
  u_max: 12
design:
  d_m: 1
  d_M_range: [2, 10]
  lqr: {Q: [100, 1, 1], R: 0.01}
  integral: {Omega: 1, Theta: 1}
  kalman: {input_noise: 1, V: [0.0001]}
simulation:
  reference: {type: step, amplitude: 1.0, start_s: 0.5}
  noise: [0.001]
  diverge: [50]
"""

TWO_INPUT = """\
name: two_tanks
plant:
  type: state_space
  domain: continuous
  h: 0.05
  L: 1
  states: [h1, h2, h3]
  inputs: [q1, q2]
  outputs: [h1, h2, h3]
  tracked: [h1, h2]
  units: {h1: m, h2: m, h3: m, q1: m3/s, q2: m3/s}
  nodes: [[h1, h3], [h2]]
  A: [[-0.5, 0.1, 0], [0.1, -0.4, 0.1], [0, 0.1, -0.3]]
  B: [[1, 0], [0, 1], [0.2, 0.2]]
  C: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
  C_track: [[1, 0, 0], [0, 1, 0]]
design:
  d_m: 1
  d_M_range: [2, 10]
  lqr: {Q: [10, 10, 1], R: [1, 1]}
  integral: {Omega: [1, 1], Theta: [1, 1]}
  kalman: {input_noise: 1, V: [0.001, 0.001, 0.001]}
simulation:
  reference:
    - {type: step, amplitude: 0.5, start_s: 0.5}
    - {type: sine, amplitude: 0.2, period_s: 5, start_s: 1}
"""


def _spec(tmp_path, text, name="s.yaml"):
    from wncs_design.spec.loader import load_spec

    p = tmp_path / name
    p.write_text(text)
    return load_spec(p)


def _run(spec, ctrls=("A", "C", "D"), delays=None, seconds=6.0, **kw):
    from wncs_design.design.gainset import nominal_gainset
    from wncs_design.sim.setup import setup_from_spec
    from wncs_design.sim.simulate import LinkDelays, run_simulation

    gs = nominal_gainset(spec)
    su = setup_from_spec(spec)
    n = int(round(seconds / gs.h))
    d = delays or LinkDelays.constant(n, 1, 1, 0, 2, nnodes=len(su.node_rows))
    return gs, su, run_simulation(gs, d, list(ctrls), seed=1, setup=su, **kw)


def test_one_input_one_output_one_node_tracks_its_reference(tmp_path):
    spec = _spec(tmp_path, DC_MOTOR)
    gs, su, res = _run(spec, seconds=12.0)
    assert [s.name for s in su.outputs] == ["angle"] and su.node_rows == ((0,),)
    for name, r in res.runs.items():
        s = r.summary()
        assert s["stable"], name
        assert set(s) >= {"rms_tracking_rad", "max_abs_angle_rad", "max_abs_voltage_V"}
        assert r.u.shape == (len(res.t),) and r.y_meas.shape == (len(res.t), 1)
        # the step of 1 rad at 0.5 s is reached: the last second within 2 %
        tail = r.x[-int(1 / gs.h):, 0]
        assert np.all(np.abs(tail - 1.0) < 0.02), (name, tail.min(), tail.max())
        assert np.nanmax(np.abs(r.u)) <= 12 + 1e-12  # the spec's saturation


def test_two_inputs_a_node_carrying_two_outputs(tmp_path):
    from wncs_design.sim.simulate import LinkDelays

    spec = _spec(tmp_path, TWO_INPUT)
    n = 200
    # node 0 (h1, h3 and the actuator) on a calm link, node 1 (h2) with a longer varying one
    Q = np.column_stack([np.full(n, 2.0), 2.0 + (np.arange(n) % 5)])
    d = LinkDelays.from_round_trips(Q)
    gs, su, res = _run(spec, ctrls=("C", "D"), delays=d, seconds=n * 0.05)  # A: unstable here
    assert su.node_rows == ((0, 2), (1,))
    ref = res.reference
    assert ref.shape == (n, 2)
    for name, r in res.runs.items():
        s = r.summary()
        assert s["stable"], name
        assert {"rms_tracking_h1_m", "rms_tracking_h2_m", "max_abs_q2_m3_per_s"} <= set(s)
        assert r.u.shape == (n, 2) and r.rtt.shape[1] == 2
        y = r.x @ gs.C_track.T
        assert abs(y[-1, 0] - 0.5) < 0.02, (name, y[-1])     # step on h1 reached
        c = np.corrcoef(y[-100:, 1], ref[-100:, 1])[0, 1]
        assert c > 0.8, (name, c)  # the sine on h2 is followed (with some phase lag)


def test_one_node_per_output_equals_the_paper_layout_on_constant_delays():
    """The same loop through the generic node code with the paper's gains and setup but
    built from generic_setup's nodes: identical to the paper's default setup (both node 0 =
    theta, node 1 = alpha)."""
    from test_runtime import paper_gains

    from wncs_design.sim.setup import generic_setup, paper_setup
    from wncs_design.sim.simulate import LinkDelays, run_simulation

    gs = paper_gains()
    d = LinkDelays.constant(600, 1, 1, 0, 2)
    a = run_simulation(gs, d, ["C"], seed=2)
    g = generic_setup(gs)
    ps = paper_setup()
    b = run_simulation(gs, d, ["C"], seed=2, setup=g.replace(
        reference=ps.reference, tracked=ps.tracked, outputs=ps.outputs, noise=ps.noise,
        diverge=ps.diverge))
    np.testing.assert_array_equal(a.runs["C"].x, b.runs["C"].x)


def test_rate_limit_and_anti_windup(tmp_path):
    """Saturation + rate limit in the runtime controller; with conditional integration the
    integrator does not wind up: the overshoot is smaller than with a frozen-free integrator
    (same limits, no anti-windup through a huge u_rate only on the clamp test)."""
    from wncs_design.runtime.controller import Controller

    spec = _spec(tmp_path, DC_MOTOR.replace("u_min: -12", "u_min: -1.5").replace(
        "u_max: 12", "u_max: 1.5\n  u_rate: 0.2"))
    gs, su, res = _run(spec, ctrls=("A",), seconds=12.0)
    r = res.runs["A"]
    assert np.nanmax(np.abs(r.u)) <= 1.5 + 1e-12
    assert np.nanmax(np.abs(np.diff(r.u))) <= 0.2 + 1e-12
    assert r.summary()["stable"]
    overshoot_aw = float(np.nanmax(r.x[:, 0]) - 1.0)
    # the same limits without anti-windup: clamp disabled by never reporting an excess
    class NoAW(Controller):
        def _finish(self):
            self._u_excess = None
            super()._finish()

    from wncs_design.sim import simulate as simmod

    orig = simmod.Controller
    simmod.Controller = NoAW
    try:
        _, _, res2 = _run(spec, ctrls=("A",), seconds=12.0)
    finally:
        simmod.Controller = orig
    overshoot_plain = float(np.nanmax(res2.runs["A"].x[:, 0]) - 1.0)
    assert overshoot_aw < overshoot_plain, (overshoot_aw, overshoot_plain)


def test_spec_errors_list_allowed_values(tmp_path):
    from wncs_design.errors import SpecError

    with pytest.raises(SpecError, match="continuous.*discrete"):
        _spec(tmp_path, DC_MOTOR.replace("  domain: continuous\n", ""))
    with pytest.raises(SpecError, match="outputs are"):
        _spec(tmp_path, TWO_INPUT.replace("[[h1, h3], [h2]]", "[[h1, h4], [h2]]"))
    with pytest.raises(SpecError, match="exactly one node"):
        _spec(tmp_path, TWO_INPUT.replace("[[h1, h3], [h2]]", "[[h1], [h2]]"))
    from wncs_design.sim.setup import setup_from_spec

    bad = _spec(tmp_path, DC_MOTOR.replace("type: step", "type: square"))
    with pytest.raises(SpecError, match="step, ramp, trapezoid, sine, csv"):
        setup_from_spec(bad)


def test_reference_shapes_and_csv(tmp_path):
    from wncs_design.sim.setup import Reference, reference_signal

    h, n = 0.01, 500
    st = reference_signal(Reference("step", 2.0, 1.0), n, h)
    assert st[99] == 0 and st[100] == 2.0
    rp = reference_signal(Reference("ramp", start_s=1.0, slope=0.5), n, h)
    assert abs(rp[300] - 1.0) < 1e-12
    sn = reference_signal(Reference("sine", 1.0, 0.0, period_s=4.0), n, h)
    assert abs(sn[100] - 1.0) < 1e-12
    (tmp_path / "r.csv").write_text("t,value\n0,0\n1.5,3\n")
    cs = reference_signal(Reference("csv", file="r.csv"), n, h, str(tmp_path))
    assert cs[149] == 0 and cs[150] == 3 and cs[-1] == 3


def test_monte_carlo_single_node_plant(tmp_path):
    from wncs_design.design.gainset import nominal_gainset
    from wncs_design.sim.montecarlo import monte_carlo
    from wncs_design.sim.setup import setup_from_spec

    spec = _spec(tmp_path, DC_MOTOR)
    mc = monte_carlo(nominal_gainset(spec), ["calm"], 2, ["A", "C"], duration_s=3.0,
                     start_s=1.0, workers=1, progress=False, setup=setup_from_spec(spec))
    assert mc["table"]["calm"]["A"]["runs"] == 2


def test_plot_generic(tmp_path):
    from wncs_design.sim.plots import plot_run

    spec = _spec(tmp_path, TWO_INPUT)
    _, _, res = _run(spec, seconds=3.0)
    p = plot_run(res, tmp_path / "f.png")
    assert p.stat().st_size > 10_000


# ------------------------------------------------------------------ the spec format


def test_docs_specs_md_is_generated_from_the_schema():
    """docs/specs.md is rendered from spec/schema.py, whose keys the loader validates against;
    regenerate with `python -m wncs_design.spec.schema > docs/specs.md`."""
    from wncs_design.spec import schema

    page = Path(__file__).parents[1] / "docs" / "specs.md"
    assert page.read_text() == schema.render_markdown() + "\n", "docs/specs.md is stale"


def test_loader_rejects_keys_outside_the_schema_and_accepts_every_documented_one(tmp_path):
    from wncs_design.errors import SpecError
    from wncs_design.spec import schema

    with pytest.raises(SpecError, match="unknown key 'bogus'"):
        _spec(tmp_path, DC_MOTOR.replace("  h: 0.01\n", "  h: 0.01\n  bogus: 1\n"))
    assert {"u_min", "u_max", "u_rate", "units", "nodes", "inputs"} <= schema.keys("plant")
    e = pytest.raises(SpecError, _spec, tmp_path, "plant:\n  h: 0.1\n  L: 0\n").value
    assert "missing required field 'type'" in str(e) and "state_space" in str(e)


def test_transfer_function_plant(tmp_path):
    """G(s) = 2 / (s^2 + 3 s + 2): the realization has the same DC gain and poles."""
    spec = _spec(tmp_path, "plant:\n  type: transfer_function\n  domain: continuous\n"
                           "  h: 0.01\n  L: 0\n  num: [2]\n  den: [1, 3, 2]\n")
    pl = spec.plant
    assert sorted(np.linalg.eigvals(pl.A).real) == pytest.approx([-2, -1])
    dc = (pl.C @ np.linalg.solve(-pl.A, pl.B))[0, 0]
    assert dc == pytest.approx(1.0)


def test_shipped_gru_not_used_silently_at_another_h():
    from wncs_design.formats.predictor import default_predictor_path
    from wncs_design.sim.simulate import default_predictor_kind

    if not default_predictor_path().exists():
        pytest.skip("no shipped predictor in this tree")
    assert default_predictor_kind(0.005, 2) == "gru"
    with pytest.warns(UserWarning, match="trained at h = 5 ms"):
        assert default_predictor_kind(0.01, 2) == "persistence"
    with pytest.warns(UserWarning, match="1 node"):
        assert default_predictor_kind(0.005, 1) == "persistence"


def test_paper_spec_setup_reproduces_the_figures_before():
    """The names, units, nodes, reference, noise and divergence written in
    specs/pendulum_manipulator.yaml give the same figures as before the change."""
    from wncs_design.formats.gainfile import read_gains
    from wncs_design.sim.montecarlo import make_trace
    from wncs_design.sim.setup import paper_setup, setup_from_spec
    from wncs_design.sim.simulate import LinkDelays, run_simulation
    from wncs_design.spec.loader import default_spec_path, load_spec

    su = setup_from_spec(load_spec(default_spec_path()))
    assert su.reference == paper_setup().reference and su.node_rows == ((0,), (1,))
    gs = read_gains(Path(__file__).parent / "data" / "baseline_spec_kalman.h5")  # the figures' K
    sev, seed, dur, start = CASES["moderate"]
    d = LinkDelays.from_trace(make_trace(sev, seed, dur, gs.h, start), gs.h)
    res = run_simulation(gs, d, ["A", "D"], seed=seed, predictors="persistence", setup=su)
    for name, r in res.runs.items():
        s = r.summary()
        got = [s["stable"], s["diverged_at_s"], s["rms_tracking_deg"], s["max_abs_alpha_deg"],
               s["max_abs_u"]] + [fingerprint(getattr(r, a)) for a in ARRAYS]
        assert _close(got, BEFORE[f"moderate/{name}"]), name


def test_run_file_names_noise_and_divergence_by_the_specs_outputs(tmp_path):
    """RUN.h5 of a generic plant: per-output noise/divergence attributes under the spec's names
    and units, y_meas (N, p), no pendulum-named dataset or attribute (issue 15 item 2)."""
    import json

    import h5py

    from wncs_design.formats.run import read_run, write_run

    spec = _spec(tmp_path, DC_MOTOR)
    _, su, res = _run(spec, ctrls=("A",), seconds=1.0)
    p = write_run(tmp_path / "run.h5", res)
    with h5py.File(p) as f:
        attrs = dict(f.attrs)
        ds = set(f["controllers/A"])
    outs = json.loads(attrs["outputs"])
    assert [o["name"] for o in outs] == ["angle"] and outs[0]["unit"] == su.outputs[0].unit
    assert attrs[su.outputs[0].key("noise")] == outs[0]["noise"] == su.noise[0]
    assert attrs[su.outputs[0].key("diverge")] == su.diverge[0]
    assert not any("deg" in k or "alpha" in k for k in attrs)
    assert "alpha_meas" not in ds and "y_meas" in ds
    back = read_run(p)["controllers"]["A"]
    assert back["y_meas"].shape == (len(res.t), 1)
