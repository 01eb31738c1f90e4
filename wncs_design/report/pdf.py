"""The report as a multi-page PDF with matplotlib's PdfPages (no external tools).

Text (sections, tables, matrices) goes on A4 text pages, each figure on its own page with its
title at the top. Fonts are embedded as TrueType (``pdf.fonttype = 42``), so the PDF's text
is extractable: a figure's page contains its title.
"""

from __future__ import annotations

import os
import textwrap
from pathlib import Path

from .._util.atomic import atomic_path
from .figures import fig_text, rendering
from .model import Report, Section

LINES_PER_PAGE = 54
WIDTH = 105  # characters per monospace line at the text pages' font size


def _section_lines(s: Section) -> list[str]:
    out: list[str] = []  # the page's title is the section's heading
    if not s.available:
        out.append(s.note)
    for p in s.paragraphs:
        out += textwrap.wrap(p, WIDTH) or [""]
        out.append("")
    for t in s.tables:
        for i, line in enumerate(t.text_lines()):
            st = t.status[i - 3] if i >= 3 and i - 3 < len(t.status) else None
            mark = {"fail": "!! ", "unstable": " ~ ", "pass": "   ", "info": "   "}.get(st or "", "")
            out += textwrap.wrap(mark + line, WIDTH, subsequent_indent=" " * 8) or [""]
        out.append("")
    for cap, text in s.blocks:
        out.append(cap + ":")
        for line in text.splitlines():
            out += textwrap.wrap("  " + line, WIDTH, subsequent_indent="    ") or [""]
        out.append("")
    return out


def _pages(lines: list[str]) -> list[list[str]]:
    return [lines[i : i + LINES_PER_PAGE] for i in range(0, max(len(lines), 1), LINES_PER_PAGE)]


def write_pdf(path: str | os.PathLike, rep: Report) -> Path:
    """Write the PDF atomically: a title/contents page, then per section its text pages and
    figure pages. Returns the path."""
    from matplotlib.backends.backend_pdf import PdfPages

    head = [rep.subtitle, f"created {rep.created_utc} UTC", "", "Contents:"]
    head += [f"  {i + 1}. {s.title}" + ("" if s.available else "  (not available)")
             for i, s in enumerate(rep.sections)]
    figs = [f for s in rep.sections for f in s.figures]
    head += ["", "Figures:"] + [f"  Figure {i + 1}: {f.title}" for i, f in enumerate(figs)]
    meta = {"Title": rep.title, "Subject": rep.subtitle, "Creator": "wncs report",
            "Keywords": " ".join(f.name for f in figs)}
    fig_no = 0
    # the report's rcParams (TrueType fonts) from the first page to the file's close, where the
    # fonts are embedded; the caller's rcParams after
    with rendering(), atomic_path(path) as tmp, PdfPages(tmp, metadata=meta) as pdf:
        first = fig_text("title", rep.title, head)
        pdf.savefig(first.fig)
        first.close()
        for i, s in enumerate(rep.sections):
            for k, chunk in enumerate(_pages(_section_lines(s))):
                title = f"{i + 1}. {s.title}" + (" (continued)" if k else "")
                tp = fig_text(f"text-{s.key}-{k}", title, chunk)
                pdf.savefig(tp.fig)
                tp.close()
            for f in s.figures:
                fig_no += 1
                foot = f.fig.text(0.01, 0.005, f"Figure {fig_no} [{f.name}]", fontsize=7,
                                  color="#555")
                pdf.savefig(f.fig, bbox_inches="tight")
                foot.remove()  # the same figure may be rendered to the HTML afterwards
    return Path(path)
