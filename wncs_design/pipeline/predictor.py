"""The predictor stage of ``wncs run`` (and ``wncs rtt select --spec``): the RTT predictor that
laws B/C use for the spec's network, why, and what it does in the loop (issue 20, item 3).

1. Which: unless forced (``simulation.predictors`` or ``wncs run --predictors``) or switched off
   (``rtt.select: false``), each node's predictor is picked among ``rtt.candidates`` by
   :func:`wncs_design.rtt.select.select_memory` on a generated trace of the spec's network
   (``rtt.duration`` s, seed ``rtt.seed``, default the network's seed + 1, so the trace the
   simulate stage runs on is not the one the predictor was fitted on): fitted on its first 80 %,
   scored on the rest through the runtime predictors. The shipped GRU competes as it is
   (never retrained here) where it fits: h = 5 ms and two nodes. The winners are written to
   ``predictor.h5`` (``wncs-predictor/2``), which the simulate stage then gives laws B/C.
2. What it does in the loop: the Monte Carlo of law C with the used predictor, the shipped GRU,
   persistence and the oracle on the same generated congestion traces per severity
   (:func:`wncs_design.sim.montecarlo.monte_carlo_predictors`: P(stable) with 95 % Wilson
   intervals, RMS tracking with 95 % Student-t intervals), ``rtt.closed_loop_runs`` traces of
   ``rtt.closed_loop_duration`` s per severity, on the executor.

Everything is seeded: the same spec gives the same choice and the same table.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: kinds a forced predictor may name that are fitted on the selection trace (a file otherwise)
FITTED_KINDS = ("ar", "markov", "rfc6298")
#: congestion severities of the closed-loop Monte Carlo (sim.montecarlo)
MC_SEVERITIES = ("mild", "moderate", "severe")
#: law of the closed-loop Monte Carlo (issue 20 item 1)
MC_LAW = "C"


def shipped_gru_fits(h: float, nnodes: int) -> bool:
    """The shipped GRU file exists and was trained for this plant (h = 5 ms, two nodes)."""
    from ..formats.predictor import default_predictor_path
    from ..sim.predictors import SHIPPED_PREDICTOR_H

    return (default_predictor_path().exists() and abs(h - SHIPPED_PREDICTOR_H) <= 1e-9
            and nnodes == 2)


def selection_seed(spec: Any) -> int:
    """Seed of the selection trace: rtt.seed, else the network's seed + 1."""
    st = spec.rtt or {}
    if st.get("seed") is not None:
        return int(st["seed"])
    return int(getattr(spec.network, "seed", 0) or 0) + 1


def choose_predictor(spec: Any, gs: Any, out: str | os.PathLike, *, setup: Any = None,
                     forced: str | None = None, sim_seed: int = 0, workers: int | None = None,
                     scheduler: str | None = None, progress: bool | None = None,
                     log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The predictor stage: choose (or take the forced) RTT predictor and run the closed loop.

    Parameters
    ----------
    spec : SystemSpec
        The spec: its network (the selection trace) and section ``rtt`` (``spec.rtt``).
    gs : GainSet or None
        The final gains (h, the loop of the Monte Carlo); None: h from the spec, no Monte
        Carlo (``wncs rtt select --spec`` without ``--gains``).
    out : str or PathLike
        Predictor file written when a predictor is selected or fitted (else removed).
    setup : SimSetup, optional
        The simulation setup (default: ``sim.setup.setup_from_spec(spec)``).
    forced : str, optional
        A predictor kind or file that overrides the selection (``simulation.predictors``).
    sim_seed : int
        Seed of the Monte Carlo traces (seed + run index, as ``wncs rtt closed-loop``).
    workers, scheduler, progress
        Executor of the Monte Carlo (``_util.executor.map_tasks``).
    log : callable, optional
        One line of progress text per step.

    Returns
    -------
    dict
        JSON-able: ``mode`` (selected, forced, default), ``use`` (the predictors argument of
        the simulate stage), ``why``, ``selection`` (per node the table and the winner, when
        selected), ``closed_loop`` (the Monte Carlo table and its size, or why not run).
    """
    from ..network.generate import generate
    from ..rtt.select import fit_predictor_file, select_memory, write_selection
    from ..rtt.series import series_from_trace
    from ..sim.predictors import default_predictor_kind
    from ..sim.setup import setup_from_spec

    say = log or (lambda _m: None)
    out = Path(out)
    su = setup or setup_from_spec(spec)
    nn = len(su.node_rows)
    st = spec.rtt or {}
    h = float(gs.h) if gs is not None else float(spec.plant.h)
    gru_ok = shipped_gru_fits(h, nn)
    res: dict[str, Any] = {"nodes": nn, "shipped_gru_fits": gru_ok}
    seed = selection_seed(spec)
    dur = float(st.get("duration", 60.0))
    src = f"generated trace of the spec's network ({dur:g} s, seed {seed})"
    if out.exists():
        out.unlink()                       # never leave a stale choice behind
    if forced is None and st.get("select", True):
        cands = [c for c in st.get("candidates", ()) if c != "gru" or gru_ok]
        if not cands:
            cands = ["persistence"]
        dropped = [c for c in st.get("candidates", ()) if c not in cands]
        say(f"predictor: selecting among {', '.join(cands)} on a {src}")
        trace = generate(spec, dur, h=h, seed=seed)
        from ..formats.predictor import default_predictor_path

        sel = select_memory(trace, src, cands, gru_file=str(default_predictor_path())
                            if gru_ok else None, log=say)
        write_selection(sel, str(out), argv=["wncs run (predictor stage)"])
        for r in sel["nodes"]:
            r.pop("_model")
        winners = [r["winner"] for r in sel["nodes"]]
        why = "selected per node by rtt.select (rule: " + sel["rule"] + ")"
        if dropped:
            why += ("; not compared: " + ", ".join(dropped)
                    + " (the shipped GRU was trained at h = 5 ms on 2 nodes)")
        res.update(mode="selected", use=str(out), label="selected (" + "/".join(winners) + ")",
                   winners=winners, why=why, selection=sel, trace=src)
    elif forced in FITTED_KINDS:
        trace = generate(spec, dur, h=h, seed=seed)
        per_node = [[series_from_trace(trace, j + 1)] for j in range(len(trace.names))]
        fit_predictor_file(forced, per_node, str(out), {"fit_trace": src})
        res.update(mode="forced", use=str(out), label=forced, winners=[forced] * nn,
                   why=f"forced by simulation.predictors / --predictors: {forced}, fitted on "
                       f"the whole {src}", trace=src)
    else:
        kind = forced or default_predictor_kind(h, nn)
        why = (f"forced by simulation.predictors / --predictors: {kind}" if forced else
               f"rtt.select is false: {kind} (the shipped GRU where it fits, else persistence)")
        res.update(mode="forced" if forced else "default", use=kind,
                   label=os.path.basename(kind), winners=[os.path.basename(kind)] * nn, why=why)
    res["closed_loop"] = closed_loop(gs, res, st, su, gru_ok, sim_seed, workers=workers,
                                     scheduler=scheduler, progress=progress, log=say)
    return res


def closed_loop(gs: Any, res: dict[str, Any], st: dict[str, Any], su: Any, gru_ok: bool,
                seed: int, *, workers: int | None = None, scheduler: str | None = None,
                progress: bool | None = None, log: Callable[[str], None] | None = None
                ) -> dict[str, Any]:
    """Law C with the used predictor and the references (shipped GRU where it fits,
    persistence, oracle) on the same congestion traces (``sim.montecarlo``); the used one is
    first, so the paired RMS differences are against it."""
    from .._util.jsonio import jsonable
    from ..sim.montecarlo import monte_carlo_predictors

    runs = int(st.get("closed_loop_runs", 0))
    dur = float(st.get("closed_loop_duration", 6.0))
    if runs <= 0:
        return {"ran": False, "why": "rtt.closed_loop_runs is 0"}
    if gs is None:
        return {"ran": False, "why": "no gain file given (--gains)"}
    if len(su.node_rows) > 2:
        return {"ran": False, "why": f"the Monte Carlo's generated traces have two links; this "
                                     f"loop has {len(su.node_rows)} nodes"}
    preds = {res["label"]: res["use"]}
    for ref in (("gru",) if gru_ok else ()) + ("persistence", "oracle"):
        if ref not in preds.values():
            preds[ref] = ref
    (log or (lambda _m: None))(
        f"predictor: closed loop, law {MC_LAW}, {', '.join(preds)}: {runs} run(s) x "
        f"{len(MC_SEVERITIES)} severities, {dur:g} s each")
    mc = monte_carlo_predictors(gs, preds, MC_LAW, MC_SEVERITIES, runs, seed=seed,
                                duration_s=dur, workers=workers, scheduler=scheduler,
                                progress=progress, setup=su)
    mc.pop("monte_carlo")
    return {"ran": True, **jsonable(mc)}
