"""The schema of a system spec (YAML): every section's keys with type, default, unit, allowed
values and meaning. The loader (``spec.loader``) takes its allowed and required keys from here
(:func:`keys`, :func:`required`), and ``docs/specs.md`` is generated from it
(:func:`render_markdown`; ``python -m wncs_design.spec.schema > docs/specs.md``; a test fails
when the page is stale), so the page and the validation cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Field:
    """One key: ``type`` in words, ``default`` ("" = required or none), ``unit``, ``allowed``."""

    key: str
    type: str
    doc: str
    default: str = ""
    unit: str = ""
    allowed: tuple[str, ...] = ()
    required: bool = False
    only: str = ""          # "pendulum_manipulator" / "state_space": the plant type it belongs to


PLANT_TYPES = ("pendulum_manipulator", "state_space", "transfer_function")
DOMAINS = ("continuous", "discrete")
REFERENCE_TYPES = ("step", "ramp", "trapezoid", "sine", "csv", "zero")
NOTE = Field("note", "string", "free text, ignored")

#: section path -> (title, fields); paths of list items end in "[]"
SECTIONS: dict[str, tuple[str, tuple[Field, ...]]] = {
    "": ("top level", (
        Field("name", "string", "short name of the system"),
        Field("description", "string", "one line shown in reports"),
        Field("plant", "mapping", "the plant (section `plant`)", required=True),
        Field("design", "mapping", "servo, LQR, Kalman and LMI settings (section `design`)"),
        Field("network", "mapping", "network nodes and their RTT models or traces"),
        Field("requirements", "mapping", "acceptance thresholds checked by `wncs check`"),
        Field("logs", "list of paths", "I/O logs for `wncs identify` (relative to the spec)"),
        Field("simulation", "mapping", "options of `wncs simulate` / the simulate stage"),
        Field("monitor", "mapping", "runtime monitor of the certified RTT region"),
        Field("deployment", "mapping", "the law the runtime runs and law T's lags"),
        Field("rtt", "mapping", "RTT predictor choice of `wncs run` (section `rtt`)"),
        Field("provenance", "mapping", "where the spec came from (free)"),
        NOTE)),
    "plant": ("plant", (
        Field("type", "string", "the plant model", allowed=PLANT_TYPES, required=True),
        Field("h", "number > 0", "sample time", unit="s", required=True),
        Field("L", "integer >= 0", "constant input delay", unit="samples", required=True),
        Field("domain", "string", "A, B (or num, den) are continuous (sampled by ZOH (5)) or "
              "discrete", allowed=DOMAINS, required=True, only="state_space,transfer_function"),
        Field("num", "list of numbers", "numerator coefficients, highest power first "
              "(strictly proper); realized in controllable canonical form x1.., C = num",
              required=True, only="transfer_function"),
        Field("den", "list of numbers", "denominator coefficients, highest power first",
              required=True, only="transfer_function"),
        Field("A", "(n, n) matrix", "state matrix", required=True, only="state_space"),
        Field("B", "(n, m) matrix", "input matrix", required=True, only="state_space"),
        Field("C", "(p, n) matrix", "measured outputs, rows in node order", required=True,
              only="state_space"),
        Field("C_track", "(q, n) matrix", "tracked outputs (q = m)", "the first row of C",
              only="state_space"),
        Field("states", "list of n names", "state names", "x1, x2, ... (pendulum: alpha, "
              "alpha_dot, theta, theta_dot)", only="state_space"),
        Field("params", "mapping", "the pendulum's physical parameters (section plant.params)",
              required=True, only="pendulum_manipulator"),
        Field("outputs", "list of p names", "measured output names (pendulum: state names, "
              "which select the rows of C)", "y1, y2, ... (pendulum: [theta, alpha])"),
        Field("tracked", "list of q names", "tracked output names", "r1, ... (pendulum: [theta])"),
        Field("inputs", "list of m names", "input names", "u1, u2, ... (pendulum: u)"),
        Field("units", "mapping name -> unit", "display unit of any state, input or output; "
              "deg, deg/s, mm, mm/s are converted from the model's rad, m (x 180/pi, x 1000), "
              "any other unit is a label only", "none (pendulum: angles deg, rates deg/s)"),
        Field("nodes", "list of lists of output names", "which outputs each network node "
              "carries; node 0 also holds the actuator; every output on exactly one node",
              "one node per output, in order"),
        Field("output_bounds", "list of p numbers > 0", "|y_i| beyond it is implausible "
              "(the runtime rejects the packet)", "pendulum: 52.4 rad / rates; else none"),
        Field("u_min", "number or list of m", "actuator saturation, lower", "none",
              unit="units of u"),
        Field("u_max", "number or list of m", "actuator saturation, upper", "none",
              unit="units of u"),
        Field("u_rate", "number > 0 or list of m", "max |u[k] - u[k-1]| per tick", "none",
              unit="units of u per sample"),
        Field("provenance", "mapping", "where the plant came from (free)"),
        NOTE)),
    "plant.params": ("plant.params (pendulum_manipulator)", (
        Field("m1", "number > 0", "pendulum mass", unit="kg", required=True),
        Field("l1", "number > 0", "distance from O2 to the centre of gravity", unit="m",
              required=True),
        Field("J1", "number >= 0", "moment of inertia about the centre of gravity",
              unit="kg m^2", required=True),
        Field("L0", "number > 0", "distance between origins O1 and O2", unit="m", required=True),
        Field("a1", "number", "joint model (31)", unit="1/s", required=True),
        Field("a2", "number", "joint model (31)", unit="1/s^2", required=True),
        Field("b1", "number", "joint model (31)", unit="1/s^2", required=True),
        Field("D", "number >= 0", "viscous friction", "0", unit="kg m^2/s"),
        Field("g", "number > 0", "gravity", "9.81", unit="m/s^2"),
        NOTE)),
    "design": ("design", (
        Field("d_m", "integer >= 0", "smallest loop delay", "plant.L", unit="samples"),
        Field("d_M_range", "[low, high] integers", "search range of the largest certified "
              "delay d_M", "[d_m, d_m + 60]", unit="samples"),
        Field("lqr", "mapping", "J1 (8): Q (n x n or diagonal list), R (m x m or diagonal)"),
        Field("integral", "mapping", "J2 (9): Omega (q x q), Theta (m x m)"),
        Field("kalman", "mapping", "(16): W, V (p x p), input_noise"),
        Field("G_bracket", "[low, high] numbers", "search bracket of G", "[-0.05, 0.05]"),
        Field("criterion", "string", "LMI criterion name (see `wncs synth-lmi --help`)",
              "wirtinger"),
        Field("solver", "mapping", "SDP solver: name, fallback, eps, max_iters, verbose, margin"),
        Field("max_time_constant_s", "number > 0", "slowest closed-loop time constant allowed",
              "none", unit="s"),
        NOTE)),
    "design.lqr": ("design.lqr", (
        Field("Q", "(n, n) matrix or diagonal list", "state weight of J1 (8)",
              "pendulum [10, 1, 10, 1], else 1"),
        Field("R", "(m, m) matrix or diagonal list", "input weight of J1 (8)", "1000"),)),
    "design.integral": ("design.integral", (
        Field("Omega", "(q, q) matrix or diagonal list", "integral-state weight of J2 (9)", "1"),
        Field("Theta", "(m, m) matrix or diagonal list", "input weight of J2 (9)", "2.5e5"),)),
    "design.kalman": ("design.kalman", (
        Field("W", "(n, n) matrix or diagonal list", "process noise covariance", "0"),
        Field("V", "(p, p) matrix or diagonal list", "measurement noise covariance", "1"),
        Field("input_noise", "number >= 0", "adds input_noise * Bd Bd' to W", "1000"),
        NOTE)),
    "design.solver": ("design.solver", (
        Field("name", "string", "SDP solver of the synthesis: IPM (built in), CLARABEL, SCS or "
              "another of cvxpy's; the rest of the defaults follow it and its fallback", "IPM"),
        Field("fallback", "string", "solver tried when the first fails or does not verify",
              "CLARABEL"),
        Field("eps", "number", "accepted, not used (each solver's own tolerance applies)"),
        Field("max_iters", "integer", "accepted, not used (each solver's own budget applies)"),
        Field("verbose", "boolean", "accepted, not used", "false"),
        Field("margin", "number", "accepted, not used (the numpy re-verification's margins are "
              "lmi.verify's)"),)),
    "network": ("network", (
        Field("nodes", "list of nodes", "one per network node, in the order of plant.nodes "
              "(section network.nodes[])", required=True),
        Field("correlated", "boolean", "links congest together (Section II-A)", "true"),
        Field("rtt1_doubled", "boolean", "RTT1 counted twice on the Sensor1 path (V-D)", "true"),
        Field("seed", "integer >= 0", "seed of the generated traces", "0"),
        Field("h", "number > 0", "clock of the network models", "plant.h", unit="s"),
        Field("auth", "mapping", "shared key of authenticated packets (runtime.auth): exactly "
              "one of key_env (an environment variable's name) or key_file (a path relative to "
              "the spec); never the key itself"),
        NOTE)),
    "network.nodes[]": ("network.nodes[]", (
        Field("name", "string", "node name", required=True),
        Field("model", "mapping", "RTT model: preset (see `wncs net --help`), params"),
        Field("trace", "mapping", "RTT trace: file, column (exactly one of model / trace)"),
        NOTE)),
    "network.nodes[].model": ("network.nodes[].model", (
        Field("preset", "string", "a preset of network.models (e.g. wifi-5ghz)"),
        Field("params", "mapping", "parameters overriding the preset"),)),
    "network.nodes[].trace": ("network.nodes[].trace", (
        Field("file", "path", "trace file (CSV or HDF5)", required=True),
        Field("column", "string", "column of the file", "the node's index"),)),
    "requirements": ("requirements", (
        Field("min_d_M", "integer", "smallest acceptable certified d_M", unit="samples"),
        Field("max_rho", "number", "largest acceptable rho(Phi(d_M)) (15)"),
        Field("stable_delays", "list of integers", "constant delays that must be stable",
              unit="samples"),
        NOTE)),
    "monitor": ("monitor", (
        Field("action", "string", "what the runtime does outside the certified region",
              "alarm", allowed=("alarm", "hold", "switch")),
        Field("law", "string", "law switched to (only with action: switch)",
              allowed=("A", "B", "C", "D")),
        NOTE)),
    "deployment": ("deployment", (
        Field("law", "string", "the law the deployed runtime controller runs", "A",
              allowed=("A", "B", "C", "D", "T")),
        Field("t_rtt_max", "integer >= 0 or auto", "law T: the round trip R on both links its "
              "lags cover, La = floor(R / 2), Ls = R (the simulator's split; every delay "
              "sequence inside is one LTI loop); auto: the largest R whose certified input "
              "margin is at least min_margin (design.law_t_band), stored in the gain file",
              "20", unit="samples"),
        Field("min_margin", "number in (0, 1)", "law T, t_rtt_max: auto: the certified input "
              "margin the band must keep (0.1: stable for every actuator gain error within "
              "+-10 %)", "0.1"),
        Field("t_rtt_cap", "integer in 1..400", "law T, t_rtt_max: auto: the largest R the "
              "band search tries", "60", unit="samples"),
        Field("kalman", "string", "law T: the filter gain K of (16). margin: the Kalman gain "
              "for (beta W, V), beta on a fixed grid, that maximises law T's certified input "
              "margin at t_rtt_max (design.kalman_margin); spec: the Kalman gain for (W, V)",
              "margin", allowed=("margin", "spec")),
        Field("tune", "string", "law T: what the synthesis tunes for law T's certified input "
              "margin. kalman: K alone (F0 and G stay the idealised models' designs); joint: F0, "
              "G and K together by Nelder-Mead (design.law_t_joint), under the time-constant "
              "guard and design.G_bracket (with t_rtt_max: auto, band and joint searches "
              "alternate while the band widens, at most 3 rounds); (14) is re-certified for the "
              "new F0, and its idealised d_M may fall far (default spec: 36 to 10)", "kalman",
              allowed=("kalman", "joint")),
        Field("joint_evals", "integer in 0..100000", "law T, tune: joint: the search's budget "
              "in margin evaluations (a count, not a time)", "400"),
        NOTE)),
    "simulation": ("simulation", (
        Field("duration", "number > 0", "seconds simulated by `wncs run`", "60", unit="s"),
        Field("controllers", "list of laws", "laws run side by side", "[A, B, C]",
              allowed=("A", "B", "C", "D", "T")),
        Field("seed", "integer", "seed of trace and noise"),
        Field("predictors", "string", "RTT predictor of laws B/C, forced (persistence, "
              "oracle, const:N, gru, a file; ar, markov, rfc6298: fitted on the selection "
              "trace of section `rtt`)", "the predictor stage's choice (section `rtt`)"),
        Field("reference", "mapping or list of q mappings", "the reference per tracked output "
              "(section simulation.reference[])", "pendulum: the +-5 deg trapezoid; else a "
              "unit step at 1 s"),
        Field("noise", "number or list of p", "half-width of uniform measurement noise per "
              "output", "pendulum: [0, 1] (1 deg on alpha); else 0", unit="display units"),
        Field("diverge", "number or list of p (null: not checked)", "a run diverges when "
              "|y_i| exceeds it", "pendulum: [null, 30] (|alpha| > 30 deg); else 100",
              unit="display units"),
        NOTE)),
    "simulation.reference[]": ("simulation.reference[]", (
        Field("type", "string", "shape", required=True, allowed=REFERENCE_TYPES),
        Field("amplitude", "number", "step / trapezoid / sine amplitude", "0 (trapezoid 1)",
              unit="display units"),
        Field("start_s", "number", "start time", "1", unit="s"),
        Field("ramp_s", "number > 0", "trapezoid ramp time", "2", unit="s"),
        Field("hold_s", "number > 0", "trapezoid hold time", "8", unit="s"),
        Field("period_s", "number > 0", "sine period", "10", unit="s"),
        Field("slope", "number", "ramp slope", "0", unit="display units per s"),
        Field("file", "path", "csv: file with columns t [s], value (relative to the spec)"),
        Field("column", "string", "csv: value column", "the last"),
        NOTE)),
    # the RTT predictor stage of `wncs run` (issue 20; wncs_design.pipeline.predictor)
    "rtt": ("rtt", (
        Field("select", "boolean", "pick each node's RTT predictor for laws B/C among "
              "`candidates` on a generated trace of the spec's network (fit on its first 80 %, "
              "scored on the rest); false: simulation.predictors, else the shipped GRU where "
              "it fits (h = 5 ms, 2 nodes), else persistence. An explicit simulation.predictors "
              "(or `wncs run --predictors`) forces a predictor and skips the selection",
              "true"),
        Field("candidates", "list of strings", "predictors compared (gru: the shipped file as "
              "it is, never retrained by `wncs run`; used only where it fits)",
              "[persistence, rfc6298, markov, ar, gru]",
              allowed=("persistence", "rfc6298", "markov", "ar", "gru")),
        Field("duration", "number > 0", "length of the generated selection trace", "60",
              unit="s"),
        Field("seed", "integer", "seed of the selection trace", "network.seed + 1"),
        Field("closed_loop_runs", "integer >= 0", "Monte Carlo of law C per predictor: "
              "generated congestion traces per severity (mild, moderate, severe); 0: not run",
              "2"),
        Field("closed_loop_duration", "number > 0", "length of each Monte Carlo run", "6",
              unit="s"),
        NOTE)),
}


def keys(path: str, only: str = "") -> set[str]:
    """Allowed keys of a section (``only``: the plant type, for ``plant``)."""
    return {f.key for f in SECTIONS[path][1] if not f.only or not only or only in f.only.split(",")}


def required(path: str, only: str = "") -> set[str]:
    """Required keys of a section."""
    return {f.key for f in SECTIONS[path][1]
            if f.required and (not f.only or not only or only in f.only.split(","))}


def hint(path: str, key: str) -> str:
    """What a key expects, for error messages: allowed values, else type (and unit)."""
    for f in SECTIONS.get(path, ("", ()))[1]:
        if f.key == key:
            if f.allowed:
                return "one of " + ", ".join(repr(a) for a in f.allowed)
            return f.type + (f" [{f.unit}]" if f.unit else "")
    return ""


def render_markdown() -> str:
    """docs/specs.md: every section and key (type, default, unit, allowed values)."""
    out = ["# The system spec format", "",
           "<!-- generated by `python -m wncs_design.spec.schema > docs/specs.md` from "
           "wncs_design/spec/schema.py, the schema the loader validates against; do not edit -->",
           "",
           "A spec is a YAML file (`wncs spec SPEC` validates it; `wncs init KIND -o SPEC` writes "
           "a commented start). Errors name the file, the line and the field, and list the "
           "allowed values. Matrices are lists of rows; a weight may be a diagonal list or a "
           "number. Values are in the model's units (those of A, B, C); `plant.units` sets how "
           "they are displayed.", ""]
    for path, (title, fields) in SECTIONS.items():
        out += [f"## `{title}`" if path else "## top level", "",
                "| key | type | required | default | unit | allowed | meaning |",
                "|---|---|---|---|---|---|---|"]
        for f in fields:
            only = f" ({f.only} only)" if f.only else ""
            out.append(f"| `{f.key}` | {f.type} | {'yes' if f.required else ''} | {f.default} | "
                       f"{f.unit} | {', '.join(f.allowed)} | {f.doc}{only} |")
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":  # pragma: no cover
    print(render_markdown())
