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

from . import style as S

RC = S.RC  # the report's rcParams (style.RC), applied only inside rendering()


@contextmanager
def rendering() -> Iterator[None]:
    """The report's rcParams (:data:`RC`) while figures are written; the caller's after."""
    with matplotlib.rc_context(RC):
        yield


FIGSIZE = S.FIGSIZE


@dataclass
class Figure:
    """A report figure: ``name`` (id), ``title`` (caption, shown on the figure), ``fig``."""

    name: str
    title: str
    fig: Any
    caption: str = ""

    def png(self, dpi: int = 120) -> bytes:
        """The figure as PNG bytes (rendered once per dpi, then reused by HTML and PDF)."""
        cache = self.__dict__.setdefault("_png", {})
        if dpi not in cache:
            buf = io.BytesIO()
            with rendering():
                self.fig.savefig(buf, format="png", dpi=dpi)
            cache[dpi] = buf.getvalue()
        return cache[dpi]

    def close(self) -> None:
        """Free the figure's artists (not in pyplot's registry: nothing else holds it)."""
        self.fig.clear()
        self.__dict__.pop("_png", None)


def thin(t: np.ndarray, y: np.ndarray, n: int = 1600) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) reduced to about ``n`` points that keep every bin's minimum and maximum (the
    drawn envelope of a long series is unchanged at the report's resolution, ~900 px wide)."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if len(y) <= n:
        return t, y
    k = len(y) // (n // 2)
    m = (len(y) // k) * k
    blocks = np.nan_to_num(y[:m], nan=np.inf).reshape(-1, k)
    base = np.arange(0, m, k)
    lo = base + np.argmin(blocks, axis=1)
    hi = base + np.argmax(np.where(np.isfinite(blocks), blocks, -np.inf), axis=1)
    idx = np.unique(np.concatenate([lo, hi, np.arange(m, len(y)), [0, len(y) - 1]]))
    return t[idx], y[idx]


def _new(title: str, nrows: int = 1, ncols: int = 1, figsize=FIGSIZE, **kw):
    with rendering():
        return S.new(title, nrows, ncols, figsize, **kw)


def fig_poles(name: str, title: str, poles: dict[str, np.ndarray]) -> Figure:
    """Eigenvalues in the complex plane with the unit circle; ``poles``: label -> eigenvalues.
    The legend sits right of the plane, never on the eigenvalues."""
    fig, ax = _new(title, figsize=(6.5, 4.6))
    ax = ax[0, 0]
    t = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(t), np.sin(t), "-", color=S.REFERENCE, lw=0.8, label="unit circle |z| = 1")
    for (lab, p), (c, _ls, mk) in zip(poles.items(), S.styles(len(poles)), strict=True):
        p = np.asarray(p, dtype=complex).ravel()
        ax.plot(p.real, p.imag, mk, ms=6, mfc="none", color=c, ls="none", label=lab)
    ax.set_aspect("equal", adjustable="datalim")
    S.finish(ax, "Re z [-]", "Im z [-]")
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
    ax.plot(tc_s[ok], cmax[ok], "o-", ms=3, lw=1.0, color=S.OKABE_ITO["grey"],
            label="constant-delay bound (upper bound on d_M)")
    an = ok & (d_M >= 0)
    if an.any():
        ax.plot(tc_s[an], d_M[an], "s", ms=7, color=S.OKABE_ITO["blue"],
                label="certified d_M (analyzed)")
    ax.axvline(guard_s, color=S.LIMIT, ls="--", lw=1.2,
               label=f"time-constant guard {guard_s:.3g} s (slower gains not analyzed)")
    if chosen is not None:
        ax.plot([chosen[0]], [chosen[1]], "k*", ms=12, label="reported gain")
    S.finish(ax, "delay-free loop time constant of Ad + Bd F0 [s]", "delay d [samples]", "below", 2)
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
    ax.axvspan(d_m, d_M, color=S.CERTIFIED, alpha=0.15,
               label=f"certified d(k) in [{d_m}, {d_M}] (idealised (14))")
    ax.axhline(limit, color=S.LIMIT, ls="--", lw=1.2, label=f"stability limit rho = {limit:g}")
    ax.plot(d, rho, "-o", ms=2.5, lw=1.2, color=S.OKABE_ITO["blue"], label="rho(Phi(d)), eq. (15)")
    for lab, (dx, rx) in (extra or {}).items():
        ax.plot(dx, rx, "-", lw=1.0, label=lab)
    unstable = np.flatnonzero(rho >= limit)
    if unstable.size:
        d0 = d[unstable[0]]
        ax.axvline(d0, color=S.LIMIT, lw=0.8, alpha=0.6)
        right = d0 > d.min() + 0.6 * (d.max() - d.min())  # the label's side: inside the axes
        ax.annotate(f"first unstable d = {d0:g}", (d0, limit), xytext=(-5 if right else 5, 12),
                    textcoords="offset points", fontsize=8, color=S.LIMIT,
                    ha="right" if right else "left")
    for dx, rx, lab in marks or []:
        ax.plot([dx], [rx], "k*", ms=9)
        ax.annotate(lab, (dx, rx), xytext=(5, -12), textcoords="offset points", fontsize=8)
    finite = rho[np.isfinite(rho)]
    if finite.size:
        lo, hi = float(finite.min()), float(finite.max())
        pad = max(0.002, 0.05 * (max(hi, limit) - min(lo, limit)))
        ax.set_ylim(min(lo, limit) - pad, max(hi, limit) + pad)
    S.finish(ax, "constant loop delay d [samples] (includes the input delay L)",
             "spectral radius rho(Phi) [-]", "below", 2)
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
    cb.set_label("rho(Phi'(d, H)) [-]")
    if np.isfinite(rho).sum() >= 4 and len(d) > 1 and len(H) > 1:
        try:
            cs = ax.contour(d, H, np.where(np.isfinite(rho), rho, np.nan).T, levels=[limit],
                            colors="k", linewidths=1.5)
            ax.clabel(cs, fmt={limit: "rho = 1"}, fontsize=8)
        except (ValueError, TypeError):  # no crossing in the grid
            pass
    if d_M is not None:
        ax.axvline(d_M, color=S.CERTIFIED, ls="--", lw=1.2, label=f"certified d_M = {d_M}")
    for dx, hx, lab in marks or []:
        ax.plot([dx], [hx], "k*", ms=9)
        ax.annotate(lab, (dx, hx), xytext=(5, 5), textcoords="offset points", fontsize=8)
    ax.set_xlabel("loop delay d [samples]")
    ax.set_ylabel("prediction horizon H [samples]")
    S.legend_outside(ax, 1, "below")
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
    """RTT traces and predictions against time t [s]; ``series``: label -> values [samples].
    Measured traces thin and light, predictions and horizons drawn on top in distinct line
    styles; a second axis gives ms (x h). A lower panel zooms on the busiest window."""
    fig, axes = _new(title, nrows=2, ncols=1, figsize=(7.5, 5.4),
                     gridspec_kw={"height_ratios": [3, 2]})
    t = np.asarray(t, dtype=float)
    sty = S.styles(len(series))
    meas = [k for k in series if "measured" in k]
    ys = {}
    for lab, y in series.items():
        y = np.asarray(y, dtype=float).ravel()
        ys[lab] = y[:min(len(t), len(y))]
    # the zoom: 10 % of the run around the largest measured RTT
    ref = ys[meas[0]] if meas else next(iter(ys.values()), np.zeros(0))
    lo, hi = 0, len(t) - 1
    zoom = ref.size > 10 and np.isfinite(ref).any()
    if zoom:
        k = int(np.nanargmax(ref))
        w = max(5, len(ref) // 20)
        lo, hi = max(0, k - w), min(len(ref) - 1, k + w)
    for row, ax in enumerate(axes[:, 0]):
        for i, (lab, y) in enumerate(ys.items()):
            n = len(y)
            tt, yy = thin(t[:n], y) if row == 0 else (t[lo:hi + 1], y[lo:hi + 1])
            c, ls, _ = sty[i]
            if lab in meas:
                ax.plot(tt, yy, "-", lw=0.6, alpha=0.55, color=c, label=lab, zorder=1)
            else:
                ax.step(tt, yy, where="post", ls=ls if ls != "-" else "--", lw=1.4,
                        color=c, label=lab, zorder=3)
        if d_M is not None:
            ax.axhline(d_M, color=S.CERTIFIED, ls=(0, (1, 1)), lw=1.2,
                       label=f"certified d_M = {d_M} (idealised (14))")
        ax.grid(True, alpha=0.3)
    if zoom:
        axes[1, 0].set_xlim(t[lo], t[hi])
        sel = np.concatenate([v[lo:hi + 1] for v in ys.values() if v.size > hi])
        sel = sel[np.isfinite(sel)]
        if sel.size:
            axes[1, 0].set_ylim(min(sel.min(), d_M or sel.min()) - 1, max(sel.max(), d_M or 0) + 1)
        axes[1, 0].set_title(f"zoom: t = {t[lo]:.2f} .. {t[hi]:.2f} s (around the largest RTT)",
                             fontsize=8)
    unit = "RTT / horizon [samples]"
    axes[0, 0].set_ylabel(unit)
    axes[1, 0].set_ylabel(unit)
    axes[1, 0].set_xlabel("time [s]")
    if h:
        for ax in axes[:, 0]:
            sec = ax.secondary_yaxis("right", functions=(lambda x: x * h * 1e3,
                                                         lambda x: x / (h * 1e3)))
            sec.set_ylabel("[ms]")
    S.legend_outside(axes[1, 0], 2, "below")
    return Figure(name, title, fig)


def fig_responses(
    name: str,
    title: str,
    t: np.ndarray,
    panels: dict[str, dict[str, np.ndarray]],
    units: dict[str, str] | None = None,
    overlap: list[str] | None = None,
) -> Figure:
    """Simulation responses: one panel per quantity (``panels``: quantity -> label -> values).
    Each label keeps its colour, line style and marker across panels; labels in ``overlap``
    (curves identical to another's) are drawn dashed with sparse markers on top, so both
    stay visible. One legend for all panels, right of them."""
    k = max(1, len(panels))
    fig, axes = _new(title, nrows=k, ncols=1, figsize=(7.5, 1.6 * k + 1.2))
    labels: list[str] = []
    for curves in panels.values():
        labels += [lab for lab in curves if lab not in labels]
    sty = dict(zip(labels, S.styles(len(labels)), strict=True))
    over = set(overlap or [])
    t = np.asarray(t, dtype=float)
    for ax, (q, curves) in zip(axes[:, 0], panels.items(), strict=False):
        zoom = q.endswith("(zoom)")
        win = np.ones(len(t), dtype=bool)
        if zoom and "reference" in curves:  # the first reference step, 0.5 s before to 3 s after
            ref = np.asarray(curves["reference"], dtype=float).ravel()
            jump = np.flatnonzero(np.abs(np.diff(ref)) > 0)
            t0 = t[jump[0]] if jump.size else t[0]
            win = (t >= t0 - 0.5) & (t <= t0 + 3.0)
        for lab, y in curves.items():
            y = np.asarray(y, dtype=float).ravel()
            n = min(len(t), len(y))
            c, ls, mk = sty[lab]
            if lab == "reference":
                c, ls = S.REFERENCE, ":"
            hit = any(lab.startswith(o) for o in over)
            sel = win[:n]
            tt, yy = (t[:n][sel], y[:n][sel]) if zoom else thin(t[:n], y[:n])
            ax.plot(tt, yy, ls="--" if hit else ls, lw=1.2 if hit else 0.8, color=c,
                    marker=mk, markevery=max(1, len(tt) // 12), ms=4, mfc="none", label=lab,
                    zorder=3 if hit else 2)
        if zoom and win.any():
            ax.set_xlim(float(t[win][0]), float(t[win][-1]))
        ax.set_ylabel(q + (f" [{units[q]}]" if units and q in units else ""))
        ax.grid(True, alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_xlabel("time [s]")
    handles, labs = [], []
    for ax in axes[:, 0]:
        for hd, lb in zip(*ax.get_legend_handles_labels(), strict=True):
            if lb not in labs:
                handles.append(hd)
                labs.append(lb)
    if handles:
        fig.legend(handles, labs, loc="outside right upper", frameon=False)
    return Figure(name, title, fig)
