"""The report's content, independent of its rendering (HTML, PDF): a title block, the verdict,
sections of paragraphs, tables (with an optional pass/fail status per row), preformatted blocks
and figures. Both renderers (html.py, pdf.py) read this one model, so they say the same things.

Figure references: a paragraph may write ``{fig:NAME}``; :meth:`Report.resolve` turns it into
"Figure N" (figures are numbered in reading order).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from .figures import Figure


@dataclass
class Table:
    """A table: ``header`` and ``rows`` of strings; ``status[i]`` in {"pass", "fail", "info",
    "unstable", None} colors row i ("fail": a margin fails; "unstable": an informative row
    beyond the margins, e.g. a delay where Phi is not Schur)."""

    caption: str
    header: list[str]
    rows: list[list[str]]
    status: list[str | None] = field(default_factory=list)

    def text_lines(self) -> list[str]:
        """Fixed-width rendering (PDF pages, plain text)."""
        cols = [self.header, *self.rows]
        k = len(self.header)
        # every column but the last is padded (capped at 40); the last one runs on (wrapped
        # by the renderer)
        w = [min(40, max(len(str(r[j])) if j < len(r) else 0 for r in cols)) for j in
             range(k)]

        def line(r: list[str]) -> str:
            head = "  ".join(str(c)[: w[j]].ljust(w[j]) for j, c in enumerate(r[: k - 1]))
            last = str(r[k - 1]) if len(r) >= k else ""
            return (head + "  " + last) if k > 1 else last

        out = [self.caption, line(self.header), "  ".join("-" * x for x in w)]
        out += [line(r) for r in self.rows]
        return out


@dataclass
class Section:
    """A report section. ``available`` False: the stage that feeds it did not run (``note``)."""

    key: str
    title: str
    paragraphs: list[str] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    blocks: list[tuple[str, str]] = field(default_factory=list)  # (caption, preformatted text)
    figures: list[Figure] = field(default_factory=list)
    available: bool = True
    note: str = ""


@dataclass
class Report:
    title: str
    subtitle: str
    created_utc: str
    sections: list[Section]
    meta: dict = field(default_factory=dict)
    #: (label, value) rows of the title block: spec, gain file, tool version, date, spec SHA-256
    title_block: list[tuple[str, str]] = field(default_factory=list)
    #: one line: "ALL MARGINS HOLD" or "FAILED: ..."
    verdict: str = ""
    ok: bool = False

    @property
    def figures(self) -> list[Figure]:
        return [f for s in self.sections for f in s.figures]

    def fig_no(self, name: str) -> int:
        """The number (1-based, reading order) of the figure called ``name``."""
        for i, f in enumerate(self.figures):
            if f.name == name:
                return i + 1
        raise KeyError(f"no figure {name!r} in the report")

    def resolve(self, text: str) -> str:
        """``text`` with each ``{fig:NAME}`` replaced by "Figure N"."""
        return re.sub(r"\{fig:([A-Za-z0-9_.-]+)\}", lambda m: f"Figure {self.fig_no(m.group(1))}",
                      text)

    def referenced(self) -> set[str]:
        """Names of the figures that some paragraph references (``{fig:NAME}``)."""
        return {m for s in self.sections for p in s.paragraphs
                for m in re.findall(r"\{fig:([A-Za-z0-9_.-]+)\}", p)}

    def close(self) -> None:
        for f in self.figures:
            f.close()


def fmt_matrix(M: np.ndarray, prec: int = 5) -> str:
    """A matrix as aligned text rows (general format, ``prec`` significant digits)."""
    M = np.atleast_2d(np.asarray(M, dtype=float))
    cells = [[f"{v:.{prec}g}" for v in row] for row in M]
    w = max(len(c) for row in cells for c in row)
    return "\n".join("[ " + "  ".join(c.rjust(w) for c in row) + " ]" for row in cells)


def fmt(v: object, prec: int = 6) -> str:
    """A scalar for a table cell."""
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if np.isnan(v):
            return "n/a"
        return f"{v:.{prec}g}"
    if v is None:
        return "n/a"
    if isinstance(v, np.ndarray):
        return np.array2string(v, precision=prec, separator=", ", max_line_width=200)
    return str(v)
