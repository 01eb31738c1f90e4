"""The report figures' one style: the Okabe-Ito colour-blind-safe palette, line styles and
markers that keep overlapping curves apart, legends outside the data, constrained layout (every
label inside the canvas), and the rcParams applied while a figure is written.

Used by :mod:`wncs_design.report.figures` only; no pyplot, no backend switch.
"""

from __future__ import annotations

from itertools import cycle

from matplotlib.figure import Figure as MplFigure

#: Okabe & Ito (2008) colour-blind-safe palette (black first for reference curves)
OKABE_ITO = {"black": "#000000", "orange": "#E69F00", "sky": "#56B4E9", "green": "#009E73",
             "yellow": "#F0E442", "blue": "#0072B2", "vermillion": "#D55E00",
             "purple": "#CC79A7", "grey": "#999999"}
#: series colours in order (yellow, poor on white, is left out)
SERIES = [OKABE_ITO[k] for k in ("blue", "vermillion", "green", "purple", "orange", "sky",
                                 "black", "grey")]
LINESTYLES = ["-", "--", "-.", ":"]
MARKERS = ["o", "s", "^", "D", "v", "x"]
#: the stability limit, the certified range, the reference
LIMIT = OKABE_ITO["vermillion"]
CERTIFIED = OKABE_ITO["green"]
REFERENCE = OKABE_ITO["black"]

# TrueType fonts keep the text of a matplotlib PDF/SVG extractable; sizes readable at A4 width.
RC = {"pdf.fonttype": 42, "svg.fonttype": "none", "font.size": 9, "axes.titlesize": 10,
      "axes.labelsize": 9, "legend.fontsize": 8, "xtick.labelsize": 8, "ytick.labelsize": 8}

FIGSIZE = (7.5, 4.2)  # [in]: the PDF frame's width, so text stays at its printed size


def new(title: str, nrows: int = 1, ncols: int = 1, figsize=FIGSIZE, **kw):
    """A Figure with constrained layout (labels, legends outside the axes stay on the canvas)
    and its axes array (nrows, ncols)."""
    fig = MplFigure(figsize=figsize, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    fig.suptitle(title, fontsize=10)
    return fig, axes


def styles(n: int):
    """``n`` (color, linestyle, marker) triples, all distinct."""
    c, ls, mk = cycle(SERIES), cycle(LINESTYLES), cycle(MARKERS)
    return [(next(c), next(ls), next(mk)) for _ in range(n)]


def legend_outside(ax, ncol: int = 1, where: str = "right") -> None:
    """The legend outside the data: to the right of the axes, or below them."""
    if not ax.get_legend_handles_labels()[0]:
        return
    if where == "below":
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=ncol, frameon=False)
    else:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), ncol=ncol, frameon=False,
                  borderaxespad=0.0)


def finish(ax, xlabel: str, ylabel: str, legend: str | None = "right", ncol: int = 1) -> None:
    """Axis labels (with units), a light grid and the legend outside the data."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if legend:
        legend_outside(ax, ncol, legend)
