"""The report as a typeset A4 PDF with reportlab's platypus.

Page 1: the title, the title block (spec, gain file, tool version, date, spec SHA-256), the
verdict and the requirement table (the summary section). Then every section of the same
:class:`~wncs_design.report.model.Report` the HTML renders: proportional fonts (Helvetica),
tables whose cells wrap, matrices as small preformatted blocks, figures inline (PNG rendered in
memory from the matplotlib Figures) with numbered captions, a page number on every page.

reportlab is a pure-Python PDF library (wheels, no system libraries); its standard Type 1
fonts keep the PDF's text extractable (tests search it with pypdf).
"""

from __future__ import annotations

import io
import os
from html import escape
from pathlib import Path

from .._util.atomic import atomic_path
from .model import Report, Section, Table

STATUS_BG = {"pass": "#eaf7ea", "fail": "#fde8e8", "info": "#f5f5fa", "unstable": "#fff1dc"}
FIG_DPI = 120  # the HTML's resolution too: each figure is rendered once


def _styles():
    from reportlab.lib.styles import ParagraphStyle, getSampleStyleSheet

    ss = getSampleStyleSheet()
    body = ParagraphStyle("body", parent=ss["BodyText"], fontName="Helvetica", fontSize=9,
                          leading=11.5, spaceAfter=4)
    return {
        "title": ParagraphStyle("t", parent=ss["Title"], fontSize=16, leading=19, spaceAfter=6),
        "h2": ParagraphStyle("h2", parent=ss["Heading2"], fontSize=12, leading=14, spaceBefore=8,
                             spaceAfter=4, keepWithNext=True),
        "body": body,
        "cell": ParagraphStyle("cell", parent=body, fontSize=7.5, leading=9, spaceAfter=0),
        "head": ParagraphStyle("head", parent=body, fontName="Helvetica-Bold", fontSize=7.5,
                               leading=9, spaceAfter=0),
        "cap": ParagraphStyle("cap", parent=body, fontName="Helvetica-Oblique", fontSize=8,
                              leading=10, spaceBefore=2, spaceAfter=8),
        "tcap": ParagraphStyle("tcap", parent=body, fontName="Helvetica-Bold", fontSize=8.5,
                               leading=10.5, spaceBefore=4, spaceAfter=2, keepWithNext=True),
        "pre": ParagraphStyle("pre", fontName="Courier", fontSize=6.5, leading=7.6),
        "ok": ParagraphStyle("ok", parent=body, fontName="Helvetica-Bold", fontSize=14,
                             leading=17, textColor="#007a00", spaceBefore=4, spaceAfter=6),
        "bad": ParagraphStyle("bad", parent=body, fontName="Helvetica-Bold", fontSize=14,
                              leading=17, textColor="#c00000", spaceBefore=4, spaceAfter=6),
        "na": ParagraphStyle("na", parent=body, textColor="#a00000", fontName="Helvetica-Bold"),
    }


def _col_widths(t: Table, total: float) -> list[float]:
    """Column widths proportional to each column's longest cell (square-root damped), so that
    short columns stay narrow and long ones wrap."""
    k = len(t.header)
    need = []
    for j in range(k):
        n = max([len(str(t.header[j]))] + [len(str(r[j])) for r in t.rows if j < len(r)])
        need.append(max(8.0, min(float(n), 60.0)) ** 0.75)
    s = sum(need)
    return [total * x / s for x in need]


def _table(t: Table, st: dict, width: float, rep: Report):
    from reportlab.lib import colors
    from reportlab.platypus import Paragraph, TableStyle
    from reportlab.platypus import Table as RLTable

    def cell(v: object, style) -> Paragraph:
        return Paragraph(escape(rep.resolve(str(v))), style)

    data = [[cell(h, st["head"]) for h in t.header]]
    data += [[cell(r[j] if j < len(r) else "", st["cell"]) for j in range(len(t.header))]
             for r in t.rows]
    tbl = RLTable(data, colWidths=_col_widths(t, width), repeatRows=1, hAlign="LEFT")
    cmds = [("GRID", (0, 0), (-1, -1), 0.4, colors.HexColor("#bbbbbb")),
            ("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#eeeeee")),
            ("VALIGN", (0, 0), (-1, -1), "TOP"),
            ("LEFTPADDING", (0, 0), (-1, -1), 3), ("RIGHTPADDING", (0, 0), (-1, -1), 3),
            ("TOPPADDING", (0, 0), (-1, -1), 1.5), ("BOTTOMPADDING", (0, 0), (-1, -1), 1.5)]
    for i, s in enumerate(t.status):
        if s in STATUS_BG:
            cmds.append(("BACKGROUND", (0, i + 1), (-1, i + 1), colors.HexColor(STATUS_BG[s])))
    tbl.setStyle(TableStyle(cmds))
    return [Paragraph(escape(rep.resolve(t.caption)), st["tcap"]), tbl]


def _figure(f, no: int, st: dict, width: float, max_h: float):
    from reportlab.platypus import Image, KeepTogether, Paragraph

    png = f.png(dpi=FIG_DPI)
    from PIL import Image as PILImage  # matplotlib depends on Pillow

    with PILImage.open(io.BytesIO(png)) as im:
        wpx, hpx = im.size
    w = width
    h = w * hpx / wpx
    if h > max_h:
        w, h = w * max_h / h, max_h
    cap = f"Figure {no}: {f.title}." + (f" {f.caption}" if f.caption else "")
    return KeepTogether([Image(io.BytesIO(png), width=w, height=h),
                         Paragraph(escape(cap), st["cap"])])


def _section(s: Section, num: int, rep: Report, st: dict, width: float, max_h: float):
    from reportlab.platypus import Paragraph, Preformatted

    out = [Paragraph(f"{num}. {escape(s.title)}", st["h2"])]
    if not s.available:
        out.append(Paragraph(escape(s.note), st["na"]))
    for p in s.paragraphs:
        out.append(Paragraph(escape(rep.resolve(p)), st["body"]))
    for t in s.tables:
        out += _table(t, st, width, rep)
    for cap, text in s.blocks:
        out.append(Paragraph(escape(cap), st["tcap"]))
        out.append(Preformatted(text, st["pre"], maxLineLength=150, newLineChars=""))
    for f in s.figures:
        out.append(_figure(f, rep.fig_no(f.name), st, width, max_h))
    return out


def write_pdf(path: str | os.PathLike, rep: Report) -> Path:
    """Write the PDF atomically (page 1: title block, verdict, requirement table; then the
    sections with their figures). Returns the path."""
    from reportlab.lib.pagesizes import A4
    from reportlab.lib.units import mm
    from reportlab.platypus import Paragraph, SimpleDocTemplate

    st = _styles()
    margin = 16 * mm
    width = A4[0] - 2 * margin
    max_h = A4[1] - 2 * margin - 40 * mm
    story = [Paragraph(escape(rep.title), st["title"])]
    if rep.title_block:
        story += _table(Table("Report", ["item", "value"], [list(r) for r in rep.title_block]),
                        st, width, rep)[1:]
    story.append(Paragraph(escape(rep.verdict), st["ok" if rep.ok else "bad"]))
    for i, s in enumerate(rep.sections):
        story += _section(s, i + 1, rep, st, width, max_h)

    def footer(canvas, doc) -> None:
        canvas.saveState()
        canvas.setFont("Helvetica", 7.5)
        canvas.setFillGray(0.35)
        canvas.drawString(margin, 9 * mm, rep.title[:110])
        canvas.drawRightString(A4[0] - margin, 9 * mm, f"page {doc.page}")
        canvas.restoreState()

    figs = rep.figures
    from reportlab import rl_config

    a85 = rl_config.useA85
    rl_config.useA85 = 0  # binary image streams: ASCII85 (pure Python here) only bloats them
    with atomic_path(path) as tmp:
        doc = SimpleDocTemplate(str(tmp), pagesize=A4, leftMargin=margin, rightMargin=margin,
                                topMargin=margin, bottomMargin=margin + 4 * mm,
                                title=rep.title, subject=rep.subtitle, creator="wncs report",
                                author=f"wncs {rep.meta.get('tool_version', '')}",
                                keywords=" ".join(f.name for f in figs))
        try:
            doc.build(story, onFirstPage=footer, onLaterPages=footer)
        finally:
            rl_config.useA85 = a85
    return Path(path)
