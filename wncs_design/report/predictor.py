"""The report's "RTT predictor" section: which predictor each node's laws B/C use, why (the
selection table of ``wncs_design.rtt.select``), and what it does in the loop (the closed-loop
Monte Carlo of law C per predictor, ``sim.montecarlo.monte_carlo_predictors``), from the
predictor stage's ``predictor.json`` (:mod:`wncs_design.pipeline.predictor`)."""

from __future__ import annotations

from typing import Any

from .model import Section, Table


def _pct(v: Any) -> str:
    return "n/a" if v is None else f"{100.0 * float(v):.1f} %"


def _num(v: Any, spec: str) -> str:
    """A number for a cell; None / NaN (JSON writes NaN as null): "n/a"."""
    return "n/a" if v is None or v != v else format(float(v), spec)


def _ci(v: Any, prec: int = 2) -> str:
    lo, hi = (v or [None, None])[:2]
    if lo is None or hi is None or lo != lo or hi != hi:
        return "n/a"
    return f"[{lo:.{prec}f}, {hi:.{prec}f}]"


def selection_tables(sel: dict[str, Any]) -> list[Table]:
    """One table per node: RMSE, MAE, p99 of the H-step prediction and the horizon's rates."""
    out = []
    for r in sel.get("nodes", []):
        rows, status = [], []
        for v in r["table"]:
            win = v["kind"] == r["winner"]
            rows.append([v["kind"] + (" (selected)" if win else ""), f"{v['rmse_ms']:.3f}",
                         f"{v['mae_ms']:.3f}", f"{v['p99_abs_ms']:.3f}", _pct(v["h_exact"]),
                         _pct(v["h_under"]), _pct(v["h_over"])])
            status.append("pass" if win else None)
        out.append(Table(
            f"Node {r['node']}: prediction of RTT[k+{r['horizon']}] fitted on {r['fit_end']} "
            f"ticks, scored on {r['ticks_scored']} held-out ticks ({r['series']})",
            ["candidate", "RMSE [ms]", "MAE [ms]", "p99 |err| [ms]", "horizon exact",
             "horizon under", "horizon over"], rows, status))
    return out


def closed_loop_table(cl: dict[str, Any]) -> Table:
    """P(stable) (Wilson 95 %) and RMS tracking (Student-t 95 %) per severity and predictor."""
    first = next(iter(cl["predictors"]))
    rows, status = [], []
    for sev, row in cl["table"].items():
        for label, v in row.items():
            d = v.get(f"rms_minus_{first}", {})
            paired = ("" if label == first else
                      f"{_num(d.get('mean'), '+.3f')} {_ci(d.get('ci95'), 3)}")
            rows.append([sev, label, f"{v['stable']}/{v['runs']}", f"{v['p_stable']:.2f}",
                         _ci(v["ci95"]), _num(v["rms_tracking_mean"], ".3f"),
                         _ci(v["rms_tracking_ci95"], 3), paired])
            status.append("unstable" if v["stable"] < v["runs"] else None)
    return Table(f"Law {cl['law']} with each RTT predictor on the same generated traces",
                 ["severity", "predictor", "stable", "P(stable)", "95 % Wilson",
                  _rms_label(cl.get("rms_key", "")), "95 % t", f"RMS - {first} (paired)"],
                 rows, status)


def _rms_label(key: str) -> str:
    """``rms_tracking_deg`` -> ``RMS tracking [deg]``."""
    unit = key.removeprefix("rms_tracking").strip("_")
    return "RMS tracking" + (f" [{unit}]" if unit else "")


def same_in_loop(cl: dict[str, Any]) -> list[str]:
    """Predictors whose paired RMS difference to the first is exactly 0 on every run both kept
    stable, at every severity, with the same stable count (the loop ran identically)."""
    first = next(iter(cl["predictors"]))
    out = []
    for label in list(cl["predictors"])[1:]:
        cells = [row[label] for row in cl["table"].values()]
        firsts = [row[first] for row in cl["table"].values()]
        if all(c["stable"] == f["stable"] and c[f"rms_minus_{first}"]["runs"] == c["stable"]
               and c[f"rms_minus_{first}"]["mean"] == 0.0 for c, f in zip(cells, firsts, strict=True)):
            out.append(label)
    return out


def section_predictor(pred: dict[str, Any] | None) -> Section:
    """The section from ``predictor.json`` (None: not available)."""
    sec = Section("predictor", "RTT predictor")
    if not pred:
        sec.available = False
        sec.note = "not available: the predictor stage of wncs run did not run"
        return sec
    nodes = pred.get("selection", {}).get("nodes", [])
    if pred["mode"] == "selected":
        who = "; ".join(f"{r['node']}: {r['winner']}" for r in nodes)
        sec.paragraphs.append(
            f"Laws B and C use, per node, {who} (predictor file predictor.h5 of this run, read "
            f"by the runtime). Why: {pred['why']}. The candidates were fitted on the first "
            f"{pred['selection']['train_fraction']:.0%} of a {pred['trace']} and scored on the "
            f"rest through their runtime predictors; the simulated responses run on a "
            f"different trace. Horizon rates compare the horizon H^ (30) each candidate gives "
            f"with the one the true RTT gives (floor 5 samples); under-prediction is the "
            f"dangerous side (the law assumes too short a delay). Until this stage existed "
            f"`wncs run` gave laws B/C the shipped GRU where it fits; `simulation.predictors: "
            f"gru` in the spec (or `--predictors gru`) reproduces those figures.")
        for r in nodes:
            sec.paragraphs.append(f"Node {r['node']}: selected {r['why']}.")
        sec.tables += selection_tables(pred["selection"])
    else:
        sec.paragraphs.append(f"Laws B and C use {pred['use']} on every node: {pred['why']}. "
                              f"No selection was run.")
    cl = pred.get("closed_loop") or {}
    if not cl.get("ran"):
        sec.paragraphs.append(f"Closed-loop Monte Carlo: not run ({cl.get('why', 'n/a')}).")
        return sec
    s = cl["settings"]
    first = next(iter(cl["predictors"]))
    sec.paragraphs.append(
        f"What the predictor does in the loop: a Monte Carlo of law {cl['law']} with each "
        f"predictor ({', '.join(cl['predictors'])}) on the same generated traces, "
        f"{s['runs']} per congestion severity ({', '.join(s['severities'])}: one episode on the "
        f"last node's link, sim.montecarlo), {s['duration_s']:g} s each, seeds "
        f"{s['seed']}..{s['seed'] + s['runs'] - 1}; the same traces, noise and seeds for every "
        f"predictor. P(stable) with its 95 % Wilson interval; RMS tracking error over the stable "
        f"runs with its 95 % Student-t interval; the last column is the paired difference to "
        f"{first} on the runs both kept stable. Size (rtt.closed_loop_runs, "
        f"rtt.closed_loop_duration): {s['runs']} run(s) per severity is small, so the "
        f"intervals are wide; an interval containing 0 does not separate two predictors "
        f"(`wncs rtt closed-loop GAINS --runs 20` for a larger sample).")
    same = same_in_loop(cl)
    if same:
        sec.paragraphs.append(
            f"In these runs {first} gave exactly the same RMS tracking as {', '.join(same)} on "
            f"every run, at every severity, and the same stable runs: in this loop the choice "
            f"between them made no difference.")
    sec.tables.append(closed_loop_table(cl))
    return sec
