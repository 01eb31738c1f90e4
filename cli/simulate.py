"""`wncs simulate` (closed loop on a trace, Monte Carlo) and `wncs hil` (UDP on loopback)."""

from __future__ import annotations

import click

from wncs_design.pipeline.stages import DEFAULT_CONTROLLERS

from .options import (
    duration_option,
    echo_json,
    json_option,
    key_options,
    load_key_opt,
    output_option,
    scheduler_option,
    seed_option,
    workers_option,
)


def _split(s: str) -> list[str]:
    return [x.strip() for x in s.split(",") if x.strip()]


@click.command("simulate")
@click.argument("gains", type=click.Path(dir_okay=False))
@click.option("--trace", "trace", type=click.Path(dir_okay=False), default=None,
              help="RTT trace (CSV or HDF5, wncs-trace/1): rtt1 = Sensor1 link, rtt2 = Sensor2.")
@click.option("--controllers", default=",".join(DEFAULT_CONTROLLERS), show_default=True,
              help="Laws to run side by side (A, B, C, D, T; 'C:oracle' overrides predictors).")
@duration_option("Seconds to simulate (default: the trace's length; Monte Carlo: 8 s).")
@seed_option()
@click.option("--runs", type=int, default=0,
              help="Monte Carlo: N generated traces per severity (0: single run on --trace).")
@click.option("--severities", default="mild,moderate,severe", show_default=True,
              help="Monte Carlo severities: calm, mild, moderate, severe.")
@click.option("--predictors", default=None,
              help="RTT predictors: a predictor file (or 'P1,P2'), 'persistence', 'oracle', "
                   "'const:N' (default: the shipped GRU if present, else persistence).")
@click.option("--split2", type=click.Choice(["uplink", "half"]), default="uplink",
              show_default=True, help="How RTT2 splits between the poll and Sensor2's packet.")
@click.option("--spec", "spec", type=click.Path(dir_okay=False), default=None,
              help="System spec: signal names and units, nodes, reference, noise, divergence, "
                   "actuator limits (docs/specs.md). Default: the names, units, nodes and "
                   "limits the gain file stores, with the paper's reference, noise and "
                   "divergence for the pendulum's layout, else a unit step on each tracked "
                   "output, no noise, divergence at |y| > 100.")
@click.option("--diverge-deg", type=float, default=None,
              help="Paper layout: |alpha| [deg] beyond which a run counts as diverged "
                   "(default 30; other plants: the spec's simulation.diverge).")
@click.option("--monitor", "monitor", default="alarm", show_default=True,
              help="Runtime monitor's action outside the gain file's certified RTT region: "
                   "alarm, hold, or switch:LAW (as the spec's monitor section).")
@scheduler_option("Dask scheduler address for Monte Carlo.")
@workers_option("Local pool size for Monte Carlo.")
@output_option("RUN.h5 (schema wncs-run/1).", required=False)
@click.option("--plot", "plot", type=click.Path(dir_okay=False), default=None,
              help="Figure like Fig. 9b/10b (png/pdf/svg).")
@json_option("Print the figures as JSON.")
def simulate_cmd(gains, trace, controllers, duration, seed, runs, severities, predictors,
                 split2, spec, diverge_deg, monitor, scheduler, workers, output, plot, as_json) -> None:
    """Closed-loop WNCS simulation (Section V-C/V-D): the gain file's plant on a trace's delays, laws A-D."""
    import h5py  # noqa: F401  (heavy import inside the command)

    from wncs_design.errors import InputError
    from wncs_design.formats.gainfile import read_gains
    from wncs_design.formats.run import write_output
    from wncs_design.sim import simulate as sim
    from wncs_design.sim.plots import plot_run

    ctrls = _split(controllers)
    setup = None
    if spec is not None:
        from wncs_design.sim.setup import setup_from_spec
        from wncs_design.spec.loader import load_spec

        setup = setup_from_spec(load_spec(spec))
    out: dict = {}
    res = None
    if trace is None and runs <= 0:
        raise InputError("give --trace TRACE for a single run, or --runs N for Monte Carlo")
    if trace is not None:
        from wncs_design.runtime.controller import LAWS as ALL_LAWS
        from wncs_design.runtime.monitor import ACTIONS

        LAWS = tuple(x for x in ALL_LAWS if x != "T")   # law T is not a switch target

        action, _, mlaw = monitor.partition(":")
        if action not in ACTIONS or (action == "switch") != bool(mlaw) \
                or (mlaw and mlaw.upper() not in LAWS):
            raise InputError(f"--monitor: expected {', '.join(ACTIONS)} (switch:LAW, LAW one of "
                             f"{', '.join(LAWS)}), got {monitor!r}")
        res = sim.simulate(gains, trace, ctrls, duration_s=duration, seed=seed,
                           predictors=predictors, split2=split2, diverge_deg=diverge_deg,
                           controller_options={"monitor": action, "monitor_law": mlaw or None},
                           setup=setup)
        out.update(res.summary())
    mc = None
    if runs > 0:
        from wncs_design.sim.montecarlo import monte_carlo

        gs = read_gains(gains)
        mc = monte_carlo(gs, _split(severities), runs, ctrls, seed=seed,
                         duration_s=duration or 8.0,
                         predictors=predictors or sim.default_predictor_kind(), split2=split2,
                         diverge_deg=diverge_deg, scheduler=scheduler, workers=workers,
                         setup=setup)
        out["montecarlo"] = mc["table"]
    if output:
        write_output(output, res, mc)
    if plot and res is not None:
        plot_run(res, plot)
    if output:
        what = []
        if res is not None:
            what.append(f"{len(res.runs)} run(s) ({', '.join(res.runs)}), {len(res.t)} ticks of "
                        f"{res.h * 1e3:g} ms ({len(res.t) * res.h:g} s) each")
        if mc is not None:
            what.append(f"the Monte Carlo table ({runs} traces per severity)")
    if output and not as_json:  # --json: the JSON alone
        click.echo(f"wrote {output} (RUN.h5, wncs-run/1): " + "; ".join(what)
                   + (f"; figure {plot}" if plot and res is not None else ""))
    elif plot and res is not None and not as_json:
        click.echo(f"wrote {plot}")
    if as_json:
        echo_json(out)
    else:
        for name, s in out.items():
            if name == "montecarlo":
                for sev, row in s.items():
                    for c, v in row.items():
                        if not c.startswith("_"):
                            click.echo(f"{sev:9s} {c:10s} P(stable) = {v['p_stable']:.2f} "
                                       f"({v['stable']}/{v['runs']}), 95% CI "
                                       f"[{v['ci95'][0]:.2f}, {v['ci95'][1]:.2f}]")
            else:
                st = "stable" if s["stable"] else f"DIVERGED at {s['diverged_at_s']:.2f} s"
                mon = (f", outside the certified region {s['time_outside_s']:.2f} s (longest "
                       f"{s['longest_excursion_s']:.2f} s)" if s.get("region_certified")
                       else ", no certified region")
                figs = ", ".join(sim.describe_figures(s, res.setup if res else None))
                click.echo(f"{name:10s} {st:22s} {figs}{mon}")


@click.command("hil")
@click.argument("gains", type=click.Path(dir_okay=False))
@click.option("--trace", "trace", type=click.Path(dir_okay=False), required=True,
              help="RTT trace replayed by the relays: node i's link takes column i (the last "
                   "column for nodes beyond).")
@click.option("--law", default="C", show_default=True, help="Controller law (A, B, C, D).")
@duration_option("Seconds.", default=60.0)
@seed_option()
@click.option("--predictors", default="persistence", show_default=True,
              help="RTT predictors of laws B, C: persistence, oracle, const:N, a predictor "
                   "file or 'P1,P2' (the shipped GRU: 2 nodes, trained at h = 5 ms).")
@click.option("--compare/--no-compare", default=True, show_default=True,
              help="Also run `simulate` on the same trace and report both.")
@key_options("every packet of the loop")
@click.option("--spec", "spec", type=click.Path(dir_okay=False), default=None,
              help="System spec: nodes, signal names and units, reference, noise, divergence, "
                   "actuator limits (as `wncs simulate --spec`), and network.auth naming the "
                   "key (key_env or key_file). Default: the paper's layout for a gain file of "
                   "the pendulum's shape, else one node per output.")
@click.option("--fault", "fault", multiple=True, metavar="KIND:T0-T1",
              help="Inject a fault (repeatable; seconds): loss, duplicate, reorder, replay, "
                   "forge at every relay (KIND:T0-T1), kill_node:T_KILL-T_RESTART (node 1's "
                   "process), restart_controller:T_KILL[-T_RESUME] (the controller process "
                   "SIGKILLed, a new process resumes from its log; needs --log-dir).")
@click.option("--log-dir", "log_dir", type=click.Path(file_okay=False), default=None,
              help="Folder of the per-process logs (one flushed line per tick): "
                   "controller.jsonl, plant.csv, sensor2.csv ... (replaced by each run).")
@json_option()
def hil_cmd(gains, trace, law, duration, seed, predictors, compare, key_file, key_env, spec,
            fault, log_dir, as_json) -> None:
    """Real-time loop over UDP on 127.0.0.1 (Fig. 8) for any plant: the controller, the plant
    with node 0 (actuator), one process per other sensor node and one trace-driven relay per
    node, at h, each an OS process; logs the achieved timing: missed ticks (command sent more
    than h/2 late) split by cause (woke more than h/4 late, i.e. host stalls, or compute), the
    host's CPU steal during the run (Linux), wake-up lateness and the step's p50/p99."""
    from wncs_design.formats.gainfile import read_gains
    from wncs_design.network.traces import read_trace
    from wncs_design.sim.hil import parse_faults, run_hil
    from wncs_design.sim.simulate import describe_figures

    key = load_key_opt(key_file, key_env)
    setup = None
    if spec is not None:
        from wncs_design.sim.setup import setup_from_spec
        from wncs_design.spec.loader import load_spec, spec_key

        sp = load_spec(spec)
        setup = setup_from_spec(sp)
        if key is None:
            key = spec_key(sp)
    gs = read_gains(gains)
    if setup is None:
        from wncs_design.sim.setup import default_setup

        setup = default_setup(gs)
    tr = read_trace(trace)
    res = run_hil(gs, tr, law, duration, predictors=predictors, seed=seed, setup=setup, key=key,
                  faults=parse_faults(fault, float(gs.h)), log_dir=log_dir)
    out = {k: v for k, v in res.items()
           if k not in ("x", "u", "late_us", "wake_us", "pid", "inside_region")}
    if compare:
        from wncs_design.sim import simulate as sim

        s = sim.simulate(gs, tr, [law], duration_s=duration, seed=seed,
                         predictors=predictors, setup=setup)
        out["simulate"] = s.summary()[law]
    if as_json:
        echo_json(out)
    else:
        steal = res["host_steal_pct"]
        sm = res["summary"]
        st = "stable" if sm["stable"] else f"DIVERGED at {sm['diverged_at_s']:.2f} s"
        click.echo(f"hil {law}: {res['ticks']} ticks, {len(res['nodes'])} node(s), missed "
                   f"{res['missed_ticks']} ({res['missed_pct']:.2f} %; {res['missed_woke_late']} "
                   f"of them woke > h/4 late{'' if steal is None else f', host steal {steal:.1f} %'}"
                   f"), lateness p99 {res['lateness_us']['p99']:.0f} us, step p50/p99 "
                   f"{res['step_us']['p50']:.0f}/{res['step_us']['p99']:.0f} us")
        click.echo(f"hil {law}: {st}, {', '.join(describe_figures(sm, setup))}")
        mo = res["monitor"]
        click.echo(f"monitor: {'certified region' if mo['region_certified'] else 'NO certified region'}"
                   f", outside {mo['time_outside_s']:.2f} s, longest excursion "
                   f"{mo['longest_excursion_s']:.2f} s")
        if res["auth"] is not None or fault:
            click.echo(f"faults: {res['faults']}")
        if compare:
            s = out["simulate"]
            st = "stable" if s["stable"] else f"DIVERGED at {s['diverged_at_s']:.2f} s"
            click.echo(f"simulate {law}: {st}, {', '.join(describe_figures(s, setup))}")


COMMANDS = [simulate_cmd, hil_cmd]
