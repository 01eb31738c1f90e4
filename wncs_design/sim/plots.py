"""Figures of a closed-loop simulation (Fig. 9b/10b style) from a SimResult or a read RUN.h5."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .setup import SimSetup, generic_setup, paper_setup
from .simulate import SimResult


def _setup_of(res: SimResult | dict) -> tuple[SimSetup, np.ndarray, np.ndarray]:
    """(setup, C, C_track) of a result; a read RUN.h5 carries no names: the paper's for 4 states
    (its layout), else x1.. with every state plotted."""
    if isinstance(res, SimResult) and res.setup is not None and "C" in res.setup.extra:
        su = res.setup
        return su, np.asarray(su.extra["C"]), np.asarray(su.extra["C_track"])
    x = next(iter(res.runs.values())).x if isinstance(res, SimResult) else \
        next(iter(res["controllers"].values()))["x"]
    n = x.shape[1]
    if n == 4:
        return paper_setup(), np.eye(4)[[2, 0]], np.eye(4)[[2]]
    from types import SimpleNamespace

    g = SimpleNamespace(Ad=np.eye(n), Bd=np.zeros((n, 1)), C=np.eye(n), C_track=np.eye(n)[:1])
    su = generic_setup(g)
    return su.replace(outputs=su.states, tracked=su.states[:1]), np.eye(n), np.eye(n)[:1]


def plot_run(res: SimResult | dict, path: str | Path) -> Path:
    """Fig. 9b/10b-style figure: RTTs seen by the controller (samples and ms), each measured
    output (with its reference where tracked) and each input per controller, labelled with
    the signals' names and units; written atomically (format from the suffix)."""
    from matplotlib.figure import Figure

    from .._util.atomic import atomic_path

    if isinstance(res, SimResult):
        t, ref, h = res.t, res.reference, res.h
        runs = {n: {"x": r.x, "u": r.u, "rtt": r.rtt, "H": r.H, "stable": r.stable}
                for n, r in res.runs.items()}
    else:
        t, ref, h = res["t"], res["reference"], res["attrs"]["h"]
        runs = {n: {"x": d["x"], "u": d["u"], "rtt": d["rtt"], "H": d["H"],
                    "stable": d["attrs"]["stable"]} for n, d in res["controllers"].items()}
    su, C, Ct = _setup_of(res)
    ref = np.asarray(ref, float).reshape(len(t), -1)
    # panels: RTTs, one per measured output (the paper: alpha above theta), one per input
    order = list(range(len(su.outputs)))[::-1] if su.name == "pendulum_manipulator" else \
        list(range(len(su.outputs)))
    m = len(su.inputs)
    fig = Figure(figsize=(10, 2.2 * (1 + len(order) + m) + 0.4))  # no pyplot
    ax = fig.subplots(1 + len(order) + m, 1, sharex=True)
    # RTTs as measured by the controller that ran longest (the others stop at divergence)
    first = max(runs.values(), key=lambda r: int(np.sum(r["rtt"][:, 0] >= 0)))
    mask = lambda a: np.where(np.asarray(a) >= 0, a, np.nan)  # noqa: E731
    for i in range(min(first["rtt"].shape[1], len(su.node_rows))):
        ax[0].plot(t, mask(first["rtt"][:, i]), lw=0.8, label=f"RTT{i + 1} (measured)")
    for n, r in runs.items():
        if np.any(r["H"] > 0):
            ax[0].plot(t, mask(r["H"]), lw=0.6, ls="--", label=f"horizon {n}")
    ax[0].set_ylabel("samples")
    sec = ax[0].secondary_yaxis("right", functions=(lambda s: s * h * 1e3, lambda ms: ms / (h * 1e3)))
    sec.set_ylabel("ms")
    ax[0].legend(fontsize=7, ncol=3)
    for n, r in runs.items():
        lab = f"{n}" + ("" if r["stable"] else " (diverged)")
        for a, i in zip(ax[1:1 + len(order)], order, strict=True):
            a.plot(t, (r["x"] @ C[i]) / su.outputs[i].per_unit, lw=0.8, label=lab)
        U = np.asarray(r["u"]).reshape(len(t), -1)
        for j in range(m):
            ax[1 + len(order) + j].plot(t, U[:, j] / su.inputs[j].per_unit, lw=0.6, label=lab)
    for a, i in zip(ax[1:1 + len(order)], order, strict=True):
        for j in range(Ct.shape[0]):
            if np.allclose(Ct[j], C[i]) and j < ref.shape[1]:
                a.plot(t, ref[:, j] / su.tracked[j].per_unit, "k--", lw=0.8, label="reference")
        a.set_ylabel(su.outputs[i].label())
    for j in range(m):
        ax[1 + len(order) + j].set_ylabel(su.inputs[j].label())
    ax[-1].set_xlabel("time [s]")
    for a in ax[1:]:
        a.legend(fontsize=7, ncol=5)
        a.grid(alpha=0.3)
    fig.suptitle(f"closed-loop WNCS simulation (h = {h * 1000:.0f} ms)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format=Path(path).suffix.lstrip(".") or "png")
    return Path(path)
