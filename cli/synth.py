"""``wncs synth`` (the design stage: certified F0, tuned G, Kalman K), its first part ``wncs synth-lmi``
(delay-robust F0 with a verified certificate), and ``wncs certify``."""

from __future__ import annotations

from pathlib import Path

import click

from wncs_design.analysis.check import IDEALISED_MODES
from wncs_design.lmi.criteria import CRITERIA
from wncs_design.lmi.multidelay import CRITERIA as LOOP_CRITERIA

from .options import (
    criterion_option,
    echo_json,
    json_option,
    output_option,
    quiet_option,
    scheduler_option,
    solver_option,
    workers_option,
)


def _constant_delay_note(r: dict) -> str:
    """'constant delays stable up to N' of a certify row; the search scans only the delays it
    needs, so where no unstable delay was reached the bound is a lower one ('scanned to M')."""
    more = (f", scanned to {r['constant_delay_scanned_to']}"
            if r["constant_delay_max_stable"] >= r["constant_delay_scanned_to"] else "")
    return f"constant delays stable up to {r['constant_delay_max_stable']}{more}"


def _progress(quiet: bool):
    if quiet:
        return None
    return lambda msg: click.echo(msg, err=True)


def _synth_options(f):
    """The options of the synth stage (``wncs synth-lmi`` and ``wncs synth``)."""
    opts = [
        click.option("--dm", "d_m", type=int, default=None,
                     help="Smallest loop delay d_m [samples] (default: the spec's design.d_m)."),
        criterion_option("Certifying criterion (default: the spec's design.criterion)."),
        click.option("--no-scan", is_flag=True,
                     help="Skip the LQR-weight scan (start from the spec's LQR)."),
        click.option("--max-iters", type=int, default=None,
                     help="Improvement budget N (a count, so the result is the same on every "
                          "machine): 10 x N Nelder-Mead margin SDPs in total, or N gradient "
                          "steps; 0 = no improvement (default: "
                          "design.synthesis.DEFAULT_MAX_ITERS)."),
        click.option("--improve", "method", type=click.Choice(["nelder-mead", "gradient"]),
                     default="nelder-mead", show_default=True,
                     help="Improvement method on the equilibrated SDP margin t*(F0)."),
        click.option("--time-budget", type=float, default=None,
                     help="Optional upper bound [s] on the improvement: stops early (the gains "
                          "then depend on the machine's speed). Default: none."),
        click.option("--no-scale", is_flag=True, help="Skip the gain-scale search (scaled gains c F0)."),
        click.option("--max-time-constant", type=float, default=None,
                     help="Slowest mode [s] allowed for the delay-free loop Ad + Bd F0 "
                          "(default: the spec's design.max_time_constant_s, else 5 x the LQR "
                          "gain's)."),
        solver_option("SDP solver(s) of every analysis, in order (default: the spec's "
                      "design.solver name and fallback, then the rest of {default})."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def _synthesize(spec: str, d_m, criterion, no_scan, max_iters, method, time_budget, no_scale,
                max_time_constant, solvers, quiet, command: str):
    """(spec, GainSet) of the synth stage with the command's options."""
    from wncs_design.design import synthesis
    from wncs_design.pipeline import stages
    from wncs_design.spec.loader import load_spec

    sp = load_spec(spec)
    criterion = criterion or sp.design.criterion
    if criterion not in CRITERIA:
        raise sp.error("design.criterion", f"one of {list(CRITERIA)}, got {criterion!r}")
    if max_time_constant is not None and not max_time_constant > 0:
        raise click.BadParameter(f"expected seconds > 0, got {max_time_constant}",
                                 param_hint="--max-time-constant")
    gs = stages.synthesize(
        sp, solvers=solvers, progress=_progress(quiet),
        command=command, d_m=d_m, criterion=criterion, scan=not no_scan,
        max_iters=synthesis.DEFAULT_MAX_ITERS if max_iters is None else max_iters,
        method=method, time_budget_s=time_budget,
        scale=not no_scale, max_time_constant_s=max_time_constant)
    return sp, gs


def _synth_facts(gs) -> dict:
    cert = gs.certificate
    scan_best = cert.get("lqr_scan_best") or {}
    out = {
        "F0": gs.F0,
        "d_m": gs.d_m,
        "d_M": gs.d_M,
        "criterion": cert["criterion"],
        # the synthesis writes only a verified certificate; after deployment.tune: joint it is
        # the re-certification of the new F0, which may certify nothing
        "certified": bool(cert.get("certified", False)),
        "margin": cert.get("margin"),
        "solver": cert.get("solver"),
        "solver_status": cert.get("solver_status"),
        "constant_delay_max_stable": cert["constant_delay_max_stable"],
        "d_M_cap": cert.get("d_M_cap"),
        "d_M_capped": cert.get("d_M_capped"),
        "lqr_scan_best_d_M": scan_best.get("d_M"),
        "nominal_time_constant_s": cert.get("nominal_time_constant_s"),
        "lqr_time_constant_s": cert.get("lqr_time_constant_s"),
        "wall_s": cert.get("synthesis_wall_s"),
    }
    joint = ((gs.provenance or {}).get("kalman") or {}).get("law_t_joint")
    if joint:
        out["law_t_joint"] = joint
        out["d_M_before_retune"] = (cert.get("before_retune") or {}).get("d_M")
    return out


def _echo_synth(gs) -> None:
    import numpy as np

    from wncs_design.pipeline.stages import capped_note

    cert = gs.certificate
    nan = float("nan")
    scan_best = cert.get("lqr_scan_best") or {}
    with np.printoptions(precision=5, suppress=True, linewidth=100):
        click.echo(f"F0 = {gs.F0}")
    if cert.get("certified"):
        click.echo(f"certified d in [{gs.d_m}, {gs.d_M}] for the idealised model (14) (full "
                   f"state, one delay; `wncs certify` covers the loop that runs) by "
                   f"{cert['criterion']} (margin {cert['margin']:.3g}, {cert['solver']} "
                   f"{cert['solver_status']}); {capped_note(cert, gs.d_M)}")
    else:       # only after a re-tuned F0 (deployment.tune: joint): the synthesis' certifies
        click.echo(f"nothing certified for the idealised model (14) beyond d = {gs.d_m} "
                   f"({cert.get('criterion', '')}: not even [{gs.d_m}, {gs.d_m + 1}])")
    click.echo(f"delay-free loop time constant {cert.get('nominal_time_constant_s', nan):.3g} s "
               f"(LQR gain {cert.get('lqr_time_constant_s', nan):.3g} s, allowed "
               f"{cert.get('max_time_constant_s', nan):.3g} s); LQR scan best d_M "
               f"{scan_best.get('d_M', 'n/a')}; {cert.get('synthesis_wall_s', nan):.0f} s")


def _echo_joint(gs, joint: dict) -> None:
    """The lines of ``deployment.tune: joint`` (F0, G and K re-tuned for law T's margin)."""
    if not joint.get("changed"):
        click.echo(f"law T joint search ({joint['evals']} evaluations): no candidate certified "
                   f"more than +-{100 * joint['start_margin']:.2f} %; F0, G and K unchanged")
        return
    import numpy as np

    before = gs.certificate.get("before_retune") or {}
    with np.printoptions(precision=5, suppress=True, linewidth=100):
        click.echo(f"law T joint search ({joint['evals']} evaluations): F0 = {gs.F0}, G = "
                   f"{gs.G.ravel()}, beta = {joint['beta']:.4g}: law T certified robust to "
                   f"actuator gain errors within +-{100 * joint['margin']:.2f} % (K alone: "
                   f"+-{100 * joint['start_margin']:.2f} %); the idealised model (14) re-certified "
                   f"for the new F0: d in [{gs.d_m}, {gs.d_M}] (was [{gs.d_m}, "
                   f"{before.get('d_M', '?')}])")


@click.command("synth-lmi")
@click.argument("spec", type=click.Path(dir_okay=False))
@_synth_options
@output_option("Gain file to write (HDF5); only written when the certificate verifies.", required=False)
@json_option()
@quiet_option("No progress on stderr.")
def synth_lmi(spec: str, d_m: int | None, criterion: str | None, no_scan: bool, max_iters: int,
              method: str, time_budget: float | None, no_scale: bool,
              max_time_constant: float | None, solvers: tuple[str, ...] | None, output: str | None,
              as_json: bool, quiet: bool) -> None:
    """Synthesize F0 maximizing the certified d_M of eq. (14) and write a gain file (the
    first part of `wncs synth`)."""
    from wncs_design.formats.gainfile import write_gains

    _, gs = _synthesize(spec, d_m, criterion, no_scan, max_iters, method, time_budget, no_scale,
                        max_time_constant, solvers, quiet, "synth-lmi")
    out = _synth_facts(gs)
    if output:
        write_gains(output, gs)
        out["output"] = output
    if as_json:
        echo_json(out)
    else:
        _echo_synth(gs)
        if output:
            click.echo(f"wrote {output}")


@click.command("synth")
@click.argument("spec", type=click.Path(dir_okay=False))
@_synth_options
@click.option("--bracket", nargs=2, type=float, default=None, metavar="LO HI",
              help="G search interval (default: the spec's design.G_bracket).")
@output_option("Gain file to write (HDF5): certified F0, tuned G, Kalman K.")
@json_option()
@quiet_option("No progress on stderr.")
def synth(spec: str, d_m: int | None, criterion: str | None, no_scan: bool, max_iters: int,
          method: str, time_budget: float | None, no_scale: bool,
          max_time_constant: float | None, solvers: tuple[str, ...] | None,
          bracket: tuple[float, float] | None, output: str, as_json: bool, quiet: bool) -> None:
    """The design stage in one command: F0 maximizing the certified d_M of (14) (`wncs
    synth-lmi`), G minimizing rho(Phi(d_M)) of (15) (`wncs tune-g`) and the steady-state Kalman
    gain K of (16), into one gain file (what `wncs run` writes as gains.h5). When the spec
    deploys law T, K is chosen for law T's certified input margin; with the spec's
    deployment.t_rtt_max: auto, the widest RTT band that keeps deployment.min_margin; with
    deployment.tune: joint, F0 and G are re-tuned with K and (14) is re-certified for the new
    F0 (docs/specs.md)."""
    from wncs_design.formats.gainfile import write_gains
    from wncs_design.pipeline import stages

    sp, gs = _synthesize(spec, d_m, criterion, no_scan, max_iters, method, time_budget,
                         no_scale, max_time_constant, solvers, quiet, "synth")
    gs, res = stages.tune(gs, sp, bracket=bracket, source=str(spec), command="synth",
                          stage="tune")
    gs, _ = stages.kalman(gs, sp, command="synth", stage="kalman", solvers=solvers,
                          progress=_progress(quiet))
    write_gains(output, gs)
    out = _synth_facts(gs) | {"G": res.G, "rho": res.rho, "stable": res.stable,
                              "at_bound": res.at_bound, "K": gs.K, "output": output}
    if not res.stable:
        click.echo(f"warning: no G in {list(res.bracket)} makes Phi({res.d}) Schur "
                   f"(best rho = {res.rho:.6f})", err=True)
    if as_json:
        echo_json(out)
        return
    _echo_synth(gs)
    click.echo(f"G = {res.G.ravel()}: rho(Phi({res.d})) = {res.rho:.6f}")
    if "law_t_joint" in out:
        _echo_joint(gs, out["law_t_joint"])
    click.echo(f"wrote {output}")


@click.command("certify")
@click.argument("source", type=click.Path(dir_okay=False))
@criterion_option("Criteria of the idealised model (14) (default: all).", multiple=True,
                  dest="criteria_")
@click.option("--law", "laws", multiple=True, type=click.Choice(["A", "B", "C", "D", "T"]),
              help="Gain file: laws whose running loop to certify (default: all).")
@click.option("--t-rtt-max", type=int, default=None,
              help="Gain file: law T's box R [samples] on both links (lags La = floor(R/2), "
                   "Ls = R by the simulator's split; default: the file's law-T lags, else 20).")
@click.option("--loop-criterion", type=click.Choice(LOOP_CRITERIA), default="wirtinger",
              show_default=True, help="Gain file: criterion of the running-loop certificate.")
@click.option("--rtt-min", type=int, default=1, show_default=True,
              help="Gain file: smallest round trip of each link [samples] in the region.")
@click.option("--tradeoff-points", type=int, default=2, show_default=True,
              help="Gain file: points of the R1-against-R2 trade-off curve below the box.")
@click.option("--exact-edge", is_flag=True,
              help="Gain file: after the box search (one robust LMI block per box), try the "
                   "vertex LMIs (2^J blocks, much slower) on the next square box(es) too.")
@click.option("--falsify/--no-falsify", "falsify_uncertified", default=True, show_default=True,
              help="Gain file: for each law not certified, the falsifier's worst case on a small "
                   "fixed budget (sim.falsify.worst_case) in the band of `wncs falsify`'s default.")
@click.option("--idealised", "idealised", type=click.Choice(IDEALISED_MODES), default=None,
              help="Gain file: the idealised model (14)'s figure: 'stored' re-verifies the file's "
                   "own certificate for [d_m, d_M] in numpy (milliseconds; the default), "
                   "'search' searches the maximal certified d_M per criterion (SDPs, about 10 s "
                   "on the default gains; the default when --criterion is given), 'none' skips it.")
@click.option("--no-idealised", "no_idealised", is_flag=True,
              help="Gain file: the same as --idealised none.")
@scheduler_option("Gain file: Dask scheduler address (tcp://host:8786) of the trade-off points "
                  "and the falsifier; default: local process pool.")
@workers_option("Gain file: local pool size (default: CPUs; 1: in this process).")
@output_option("Gain file: write it (may be SOURCE) with the running_loop group filled.",
               required=False)
@json_option()
def certify(source: str, criteria_: tuple[str, ...], laws: tuple[str, ...], t_rtt_max: int | None,
            loop_criterion: str, rtt_min: int, tradeoff_points: int, exact_edge: bool,
            falsify_uncertified: bool, idealised: str | None, no_idealised: bool,
            scheduler: str | None, workers: int | None, output: str | None,
            as_json: bool) -> None:
    """Certified delay region. DELAYSPEC (YAML: A, A_d or Bd+F0, d_m [, d_M_max]): maximal
    certified d_M of (14) per criterion. Gain file: per law, the certified per-link RTT box
    of the loop the runtime runs (numpy re-verified), next to model (14)'s d_M ("idealised
    (14)", A = Ad, A_d = Bd F0, d_m from the file)."""
    from wncs_design.lmi import certify as cert_mod

    p = Path(source)
    if not p.exists():
        raise FileNotFoundError(2, "no such file", source)
    if cert_mod.is_hdf5(p):     # (not h5py.is_hdf5: h5py costs ~0.4 s CPU to import)
        if t_rtt_max is not None and t_rtt_max < 0:
            raise click.BadParameter(f"expected R >= 0 samples, got {t_rtt_max}",
                                     param_hint="--t-rtt-max")
        from wncs_design.analysis.check import idealised_rows
        from wncs_design.formats.gainfile import read_gains

        gs = read_gains(source)
        mode = "none" if no_idealised else idealised or ("search" if criteria_ else "stored")
        rows = idealised_rows(gs, mode, criteria_, file=source)
        _certify_gains(source, gs, rows, laws or ("A", "B", "C", "D", "T"), loop_criterion,
                       rtt_min, tradeoff_points, output, as_json, t_rtt_max, falsify_uncertified,
                       exact_edge, mode, {"workers": workers, "scheduler": scheduler})
        return
    problem = cert_mod.load_delay_problem(p)
    rows = cert_mod.certify_all(problem, criteria_ or CRITERIA)
    if as_json:
        echo_json({"source": source, "d_m": problem.d_m, "d_M_max": problem.d_M_max,
                   "constant_delay_max_stable": rows[0]["constant_delay_max_stable"]
                   if rows else None, "criteria": rows})
        return
    click.echo(f"{source}: d_m = {problem.d_m}")
    for r in rows:
        dm = r["d_M"] if r["d_M"] is not None else "none"
        click.echo(f"  {r['criterion']:10s} d_M = {dm}  margin = "
                   f"{r.get('margin', float('nan')):.3g}  ({_constant_delay_note(r)})")


def _falsifier_worst_case(gs, law: str, entry: dict, pool: dict | None = None) -> dict:
    """JSON fields of an uncertified law: the falsifier's worst case on its small fixed budget
    (``sim.falsify.worst_case``), also noted in the gain file's entry."""
    import numpy as np

    from wncs_design.sim.falsify import worst_case

    wc = worst_case(gs, law, **(pool or {}))
    entry["falsify_rtt1_samples"] = np.asarray(wc["rtt1"], dtype=np.int64)
    entry["falsify_rtt2_samples"] = np.asarray(wc["rtt2"], dtype=np.int64)
    entry["falsify_worst_rate"] = float(wc["worst_growth"])
    entry["falsify_worst_sequence"] = f"{wc['worst_sequence']['family']}: {wc['worst_sequence']['desc']}"
    return {"worst_growth": wc["worst_growth"], "worst_growth_per_s": wc["worst_growth_per_s"],
            "worst_sequence": wc["worst_sequence"], "falsifier": wc}


def _input_margin_line(r: dict) -> str:
    """The law-T line on robustness at the plant input (``lmi.law_t.input_margin``)."""
    if r.get("input_margin") is None:
        return ("robustness at the plant input: not certified "
                f"({r.get('input_margin_reason') or 'not computed'})")
    m = r["input_margin"]
    return (f"robust at the plant input (the gain file's model otherwise): stable for any "
            f"actuator gain error within +-{100 * m:.2f} %, constant or time-varying, or "
            f"unmodelled stable input dynamics of H-inf norm < {m:.4f} (small gain; "
            f"||T_u||inf <= {r['input_hinf_bound']:.4g} certified by a numpy-verified "
            f"bounded-real matrix, computed peak {r['input_hinf_peak']:.4g})")


def _certify_gains(source, gs, rows, laws, loop_criterion, rtt_min, tradeoff_points,
                   output, as_json, t_rtt_max=None, falsify_uncertified=True,
                   exact_edge=False, mode="search", pool=None) -> None:
    from wncs_design.formats.gainfile import write_gains
    from wncs_design.lmi import running_loop as rl
    from wncs_design.runtime.lawt import lags_for_box

    h_ms = 1000.0 * gs.h
    entries, out = {}, []
    t_lags = None if t_rtt_max is None else lags_for_box(t_rtt_max, t_rtt_max)
    for law in laws:
        reg = rl.certified_region(gs, law, rtt_min=rtt_min, criterion=loop_criterion,
                                  tradeoff_points=tradeoff_points, lags=t_lags,
                                  exact_edge=exact_edge, **(pool or {}))
        entries[law] = rl.certificate_entry(reg, gs.h)
        box = reg.box or [None, None]
        out.append({
            "law": law, "certified": bool(reg.certified), "criterion": reg.criterion,
            "rtt_min_samples": reg.rtt_min,
            "rtt1_max_samples": box[0], "rtt2_max_samples": box[1],
            "rtt1_max_ms": None if box[0] is None else box[0] * h_ms,
            "rtt2_max_ms": None if box[1] is None else box[1] * h_ms,
            "tradeoff": [{"rtt2_max_samples": a, "rtt1_max_samples": b} for a, b in reg.tradeoff],
            "margin": reg.certificate.margin if reg.certificate is not None else None,
            "corner_stability_limit_samples": reg.necessary_limit,
            "reason": reg.reason,
        })
        tc = reg.t_certificate
        if tc is not None:       # law T: lags, rho(A_T), the K-step Lyapunov certificate
            out[-1].update({"lag_actuator_samples": tc.lags[0], "lag_sensor_samples": tc.lags[1],
                            "spectral_radius": tc.rho, "separation_error": tc.separation_error,
                            "lyapunov_steps": tc.steps, "margin": tc.margin if tc.ok else None,
                            "margin_required": tc.required})
            im = reg.input_margin
            if im is not None:   # robustness at the plant input (lmi.law_t.input_margin)
                out[-1].update({"input_margin": im.margin if im.ok else None,
                                "input_gain_range": [1 - im.margin, 1 + im.margin] if im.ok else None,
                                "input_hinf_bound": im.gamma if im.ok else None,
                                "input_hinf_peak": im.gamma_peak,
                                "input_margin_reason": "" if im.ok else im.message})
        if not reg.certified and falsify_uncertified:
            out[-1].update(_falsifier_worst_case(gs, law, entries[law], pool))
    if output:
        rl_group = dict(gs.running_loop)
        rl_group.update(entries)
        write_gains(output, gs.replace(running_loop=rl_group))
    if as_json:
        echo_json({"source": source, "h_s": gs.h, "laws": out,
                   "idealised_14": {"d_m": int(gs.d_m), "criteria": rows,
                                    "searched": mode == "search", "source": mode},
                   "criteria": rows, "output": output})
        return
    click.echo(f"{source}: running loop (runtime Controller, Kalman (16), per-link round trip "
               f"q_i in [{rtt_min}, R_i] samples of {h_ms:g} ms, no loss)")
    for r in out:
        if r["certified"] and r["law"] == "T":
            click.echo(f"  law T (timestamped, lags La={r['lag_actuator_samples']}, "
                       f"Ls={r['lag_sensor_samples']}): certified rtt1 <= {r['rtt1_max_samples']} "
                       f"({r['rtt1_max_ms']:g} ms), rtt2 <= {r['rtt2_max_samples']} "
                       f"({r['rtt2_max_ms']:g} ms), any delay sequence inside, by rho(A_T) = "
                       f"{r['spectral_radius']:.6f} and a {r['lyapunov_steps']}-step Lyapunov "
                       f"matrix (margin {r['margin']:.3g})")
            click.echo("    " + _input_margin_line(r))
        elif r["certified"]:
            curve = ", ".join(f"R2={a['rtt2_max_samples']}: R1<={a['rtt1_max_samples']}"
                              for a in r["tradeoff"])
            click.echo(f"  law {r['law']}: certified rtt1 <= {r['rtt1_max_samples']} "
                       f"({r['rtt1_max_ms']:g} ms), rtt2 <= {r['rtt2_max_samples']} "
                       f"({r['rtt2_max_ms']:g} ms) by {r['criterion']} (margin "
                       f"{r['margin']:.3g}); trade-off {curve}")
        else:
            click.echo(f"  law {r['law']}: not certified ({r['reason']})")
            if "falsifier" in r:
                f = r["falsifier"]
                verdict = ("GROWS: not stable for this sequence" if f["grows"]
                           else "no growth found (evidence, not a certificate)")
                click.echo(f"    falsifier (runtime Controller, rtt1 {f['rtt1'][0]}:{f['rtt1'][1]}, "
                           f"rtt2 {f['rtt2'][0]}:{f['rtt2'][1]} samples, {f['band_source']}; "
                           f"{f['evaluated']} sequences of {f['horizon']} ticks): worst growth "
                           f"{f['worst_growth']:+.3g}/sample ({f['worst_growth_per_s']:+.3g}/s), "
                           f"{verdict} [{f['worst_sequence']['family']}: "
                           f"{f['worst_sequence']['desc']}]")
    for r in rows:
        if r.get("source") == "stored" and r["certified"]:
            click.echo(f"  idealised (14), full state, one delay: {r['criterion']} d in "
                       f"[{r['d_m']}, {r['d_M']}], the gain file's certificate re-verified in "
                       f"numpy (margin {r['margin']:.3g}; --idealised search for the largest d_M)")
        elif r.get("source") == "stored":
            click.echo(f"  idealised (14): not certified ({r['reason']}; --idealised search "
                       "searches one)")
        else:
            dm = r["d_M"] if r["d_M"] is not None else "none"
            click.echo(f"  idealised (14), full state, one delay: {r['criterion']} d in "
                       f"[{gs.d_m}, {dm}] ({_constant_delay_note(r)})")
    if not rows:
        click.echo("  idealised (14): not searched (--idealised none)")
    if output:
        click.echo(f"wrote {output}")


COMMANDS = [synth, synth_lmi, certify]
