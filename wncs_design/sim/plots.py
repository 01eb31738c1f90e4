"""Figures of a closed-loop simulation (Fig. 9b/10b style) from a SimResult or a read RUN.h5."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .simulate import DEG, SimResult


def plot_run(res: SimResult | dict, path: str | Path) -> Path:
    """Fig. 9b/10b-style figure: RTTs seen by the controller, alpha and theta (with the
    reference) per controller, and u; written atomically (format from the suffix)."""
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
    fig = Figure(figsize=(10, 9))  # no pyplot: the caller's backend and figures stay untouched
    ax = fig.subplots(4, 1, sharex=True)
    # RTTs as measured by the controller that ran longest (the others stop at divergence)
    first = max(runs.values(), key=lambda r: int(np.sum(r["rtt"][:, 0] >= 0)))
    mask = lambda a: np.where(np.asarray(a) >= 0, a, np.nan)  # noqa: E731
    ax[0].plot(t, mask(first["rtt"][:, 0]), lw=0.8, label="RTT1 (measured)")
    ax[0].plot(t, mask(first["rtt"][:, 1]), lw=0.8, label="RTT2 (measured)")
    for n, r in runs.items():
        if np.any(r["H"] > 0):
            ax[0].plot(t, mask(r["H"]), lw=0.6, ls="--", label=f"horizon {n}")
    ax[0].set_ylabel("samples")
    ax[0].legend(fontsize=7, ncol=3)
    for n, r in runs.items():
        lab = f"{n}" + ("" if r["stable"] else " (diverged)")
        ax[1].plot(t, r["x"][:, 0] / DEG, lw=0.8, label=lab)
        ax[2].plot(t, r["x"][:, 2] / DEG, lw=0.8, label=lab)
        ax[3].plot(t, r["u"] / DEG, lw=0.6, label=lab)
    ax[2].plot(t, ref / DEG, "k--", lw=0.8, label="reference")
    ax[1].set_ylabel("alpha [deg]")
    ax[2].set_ylabel("theta [deg]")
    ax[3].set_ylabel("u [deg]")
    ax[3].set_xlabel("time [s]")
    for a in ax[1:]:
        a.legend(fontsize=7, ncol=5)
        a.grid(alpha=0.3)
    fig.suptitle(f"closed-loop WNCS simulation (h = {h * 1000:.0f} ms)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format=Path(path).suffix.lstrip(".") or "png")
    return Path(path)

