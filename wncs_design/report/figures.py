"""Figures of the margin report (matplotlib ``Figure`` objects: no pyplot, no display needed).

Every builder returns a :class:`Figure`: a stable ``name`` (used as the PNG's id in the HTML and
in tests), a ``title`` (printed on the figure and on its PDF page, so a PDF text extractor finds
it) and the matplotlib figure. The builders only plot: the numbers come from the analysis and
simulation modules (``wncs_design.lti.spectra``, ``wncs_design.analysis.sweep``,
``wncs_design.sim.simulate``).

The figures are plain :class:`matplotlib.figure.Figure` objects, rendered by their own canvas:
importing or using the report neither selects a backend nor changes ``matplotlib.rcParams``,
so a notebook user's backend and settings stay as they were. The report's own settings
(:data:`RC`) apply only inside :func:`rendering`, while a figure is written.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import matplotlib
import numpy as np
from matplotlib.figure import Figure as MplFigure

# TrueType fonts in the PDF keep its text extractable (tests and users can search titles).
RC = {"pdf.fonttype": 42, "svg.fonttype": "none"}


@contextmanager
def rendering() -> Iterator[None]:
    """The report's rcParams (:data:`RC`) while figures are written; the caller's after."""
    with matplotlib.rc_context(RC):
        yield


FIGSIZE = (8.27, 5.0)  # A4 width, landscape-ish panel [in]


@dataclass
class Figure:
    """A report figure: ``name`` (id), ``title`` (caption, shown on the figure), ``fig``."""

    name: str
    title: str
    fig: Any
    caption: str = ""

    def png(self, dpi: int = 110) -> bytes:
        """The figure as PNG bytes."""
        buf = io.BytesIO()
        with rendering():
            self.fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
        return buf.getvalue()

    def close(self) -> None:
        """Free the figure's artists (not in pyplot's registry: nothing else holds it)."""
        self.fig.clear()


def _new(title: str, nrows: int = 1, ncols: int = 1, figsize=FIGSIZE, **kw):
    fig = MplFigure(figsize=figsize)
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    fig.suptitle(title, fontsize=12)
    return fig, axes


def _axes(ax, xlabel: str, ylabel: str, legend_loc: str = "best") -> None:
    """Labels, light grid and legend: the common finish of every single-axes figure."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(loc=legend_loc, fontsize=8)


def fig_poles(name: str, title: str, poles: dict[str, np.ndarray]) -> Figure:
    """Eigenvalues in the complex plane with the unit circle; ``poles``: label -> eigenvalues."""
    fig, ax = _new(title, figsize=(6.0, 5.5))
    ax = ax[0, 0]
    t = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(t), np.sin(t), "k-", lw=0.8, label="unit circle")
    markers = ["x", "o", "+", "s", "^"]
    for i, (lab, p) in enumerate(poles.items()):
        p = np.asarray(p, dtype=complex).ravel()
        ax.plot(p.real, p.imag, markers[i % len(markers)], ms=7, mfc="none", label=lab)
    ax.set_aspect("equal", adjustable="datalim")
    _axes(ax, "Re", "Im")
    return Figure(name, title, fig)


def fig_gain_scale(
    name: str,
    title: str,
    tc_s: np.ndarray,
    cmax: np.ndarray,
    d_M: np.ndarray,
    *,
    guard_s: float,
    chosen: tuple[float, int] | None = None,
) -> Figure:
    """The synthesis trade-off of the gain-scale search: for each alpha F0, the delay-free time
    constant [s] against the constant-delay bound (an upper bound on any certified d_M) and,
    where analyzed, the certified d_M; the time-constant guard as a vertical line, the reported
    gain as a star."""
    fig, ax = _new(title)
    ax = ax[0, 0]
    tc_s, cmax, d_M = (np.asarray(v, dtype=float) for v in (tc_s, cmax, d_M))
    ok = np.isfinite(tc_s) & (cmax >= 0) & (tc_s <= guard_s)   # the guard's gains: not computed
    ax.plot(tc_s[ok], cmax[ok], "o-", ms=3, lw=1.0, color="tab:gray",
            label="constant-delay bound (upper bound on d_M)")
    an = ok & (d_M >= 0)
    if an.any():
        ax.plot(tc_s[an], d_M[an], "s", ms=7, color="tab:blue", label="certified d_M (analyzed)")
    ax.axvline(guard_s, color="tab:red", ls="--", lw=1.2,
               label=f"time-constant guard {guard_s:.3g} s (slower gains not analyzed)")
    if chosen is not None:
        ax.plot([chosen[0]], [chosen[1]], "k*", ms=12, label="reported gain")
    _axes(ax, "delay-free loop time constant of Ad + Bd F0 [s]", "delay d [samples]")
    return Figure(name, title, fig)


def fig_rho_phi(
    name: str,
    title: str,
    d: np.ndarray,
    rho: np.ndarray,
    *,
    d_m: int,
    d_M: int,
    limit: float = 1.0,
    extra: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
    marks: list[tuple[int, float, str]] | None = None,
) -> Figure:
    """rho(Phi(d)) of (15) against the loop delay d [samples], with rho = ``limit`` (stability
    limit) and the certified interval [d_m, d_M] marked. ``extra``: more curves (label -> (d,
    rho)); ``marks``: points (d, rho, label), e.g. the paper's printed radii."""
    fig, ax = _new(title)
    ax = ax[0, 0]
    d = np.asarray(d, dtype=float)
    rho = np.asarray(rho, dtype=float)
    ax.axvspan(d_m, d_M, color="tab:green", alpha=0.12, label=f"certified d in [{d_m}, {d_M}]")
    ax.axhline(limit, color="tab:red", ls="--", lw=1.2, label=f"stability limit rho = {limit:g}")
    ax.plot(d, rho, "-o", ms=2.5, lw=1.2, color="tab:blue", label="rho(Phi(d)), eq. (15)")
    for lab, (dx, rx) in (extra or {}).items():
        ax.plot(dx, rx, "-", lw=1.0, label=lab)
    unstable = np.flatnonzero(rho >= limit)
    if unstable.size:
        d0 = d[unstable[0]]
        ax.axvline(d0, color="tab:red", lw=0.8, alpha=0.6)
        ax.annotate(f"first unstable d = {d0:g}", (d0, limit), xytext=(5, 12),
                    textcoords="offset points", fontsize=8, color="tab:red")
    for dx, rx, lab in marks or []:
        ax.plot([dx], [rx], "k*", ms=9)
        ax.annotate(lab, (dx, rx), xytext=(5, -12), textcoords="offset points", fontsize=8)
    finite = rho[np.isfinite(rho)]
    if finite.size:
        lo, hi = float(finite.min()), float(finite.max())
        pad = max(0.002, 0.05 * (max(hi, limit) - min(lo, limit)))
        ax.set_ylim(min(lo, limit) - pad, max(hi, limit) + pad)
    _axes(ax, "loop delay d [samples] (includes the constant input delay L)", "spectral radius rho(Phi)")
    return Figure(name, title, fig)


def fig_dH_map(
    name: str,
    title: str,
    d: np.ndarray,
    H: np.ndarray,
    rho: np.ndarray,
    *,
    limit: float = 1.0,
    d_M: int | None = None,
    marks: list[tuple[int, int, str]] | None = None,
) -> Figure:
    """Map of rho(Phi'(d, H)) of (41): ``rho`` (len(d), len(H)), NaN where H > d. The contour
    rho = ``limit`` is the stability boundary."""
    fig, ax = _new(title)
    ax = ax[0, 0]
    d = np.asarray(d, dtype=float)
    H = np.asarray(H, dtype=float)
    R = np.ma.masked_invalid(np.asarray(rho, dtype=float))
    vmax = float(np.nanmax(rho)) if np.isfinite(rho).any() else limit
    vmin = float(np.nanmin(rho)) if np.isfinite(rho).any() else limit
    from matplotlib.colors import TwoSlopeNorm

    norm = TwoSlopeNorm(vcenter=limit, vmin=min(vmin, limit - 1e-6), vmax=max(vmax, limit + 1e-6))
    mesh = ax.pcolormesh(d, H, R.T, shading="nearest", cmap="RdBu_r", norm=norm,
                         linewidth=0, rasterized=True)
    cb = fig.colorbar(mesh, ax=ax)
    cb.set_label("rho(Phi'(d, H))")
    if np.isfinite(rho).sum() >= 4 and len(d) > 1 and len(H) > 1:
        try:
            cs = ax.contour(d, H, np.where(np.isfinite(rho), rho, np.nan).T, levels=[limit],
                            colors="k", linewidths=1.5)
            ax.clabel(cs, fmt={limit: "rho = 1"}, fontsize=8)
        except (ValueError, TypeError):  # no crossing in the grid
            pass
    if d_M is not None:
        ax.axvline(d_M, color="tab:green", ls="--", lw=1.0, label=f"certified d_M = {d_M}")
    for dx, hx, lab in marks or []:
        ax.plot([dx], [hx], "k*", ms=9)
        ax.annotate(lab, (dx, hx), xytext=(5, 5), textcoords="offset points", fontsize=8)
    ax.set_xlabel("loop delay d [samples]")
    ax.set_ylabel("prediction horizon H [samples]")
    if d_M is not None:
        ax.legend(loc="upper left", fontsize=8)
    return Figure(name, title, fig)


def fig_rtt(
    name: str,
    title: str,
    t: np.ndarray,
    series: dict[str, np.ndarray],
    *,
    h: float | None = None,
    d_M: int | None = None,
) -> Figure:
    """RTT traces and predictions against time t [s]; ``series``: label -> values [samples]."""
    fig, ax = _new(title)
    ax = ax[0, 0]
    for lab, y in series.items():
        y = np.asarray(y, dtype=float).ravel()
        n = min(len(t), len(y))
        ax.plot(np.asarray(t)[:n], y[:n], lw=0.8, label=lab)
    if d_M is not None:
        ax.axhline(d_M, color="tab:green", ls="--", lw=1.0, label=f"certified d_M = {d_M}")
    _axes(ax, "time [s]", "RTT / horizon [samples]" + (f" (h = {h * 1e3:g} ms)" if h else ""), "upper right")
    return Figure(name, title, fig)


def fig_responses(
    name: str,
    title: str,
    t: np.ndarray,
    panels: dict[str, dict[str, np.ndarray]],
    units: dict[str, str] | None = None,
) -> Figure:
    """Simulation responses: one panel per quantity (``panels``: quantity -> label -> values)."""
    k = max(1, len(panels))
    fig, axes = _new(title, nrows=k, ncols=1, figsize=(8.27, 2.2 * k + 1.0), sharex=True)
    for ax, (q, curves) in zip(axes[:, 0], panels.items(), strict=False):
        for lab, y in curves.items():
            y = np.asarray(y, dtype=float).ravel()
            n = min(len(t), len(y))
            ax.plot(np.asarray(t)[:n], y[:n], lw=0.9, label=lab)
        ax.set_ylabel(q + (f" [{units[q]}]" if units and q in units else ""))
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=4)
    axes[-1, 0].set_xlabel("time [s]")
    return Figure(name, title, fig)


def fig_text(name: str, title: str, lines: list[str]) -> Figure:
    """A page of monospace text (tables of the PDF)."""
    fig = MplFigure(figsize=(8.27, 11.69))
    fig.suptitle(title, fontsize=13, y=0.98)
    y = 0.94
    for line in lines:
        fig.text(0.06, y, line, family="monospace", fontsize=7.5, va="top")
        y -= 0.0165
        if y < 0.03:
            break
    return Figure(name, title, fig)
