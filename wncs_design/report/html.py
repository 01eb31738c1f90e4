"""One self-contained HTML file: inline CSS, figures embedded as base64 PNG data URIs, no
scripts and no external resources (it opens from a mail attachment or a CI artifact)."""

from __future__ import annotations

import base64
import os
from html import escape
from pathlib import Path

from .._util.atomic import write_text
from .model import Report, Section, Table

CSS = """
body { font-family: -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; margin: 2em auto;
       max-width: 1100px; color: #222; line-height: 1.4; padding: 0 1em; }
h1 { font-size: 1.6em; margin-bottom: 0.1em; } h2 { border-bottom: 1px solid #ccc; margin-top: 2em; }
.sub { color: #555; } nav ol { columns: 2; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.88em; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: left; vertical-align: top; }
th { background: #f0f0f0; } caption { text-align: left; font-weight: bold; padding: 4px 0; }
tr.pass td { background: #eaf7ea; } tr.fail td { background: #fde8e8; font-weight: bold; }
tr.info td { background: #f5f5fa; } tr.unstable td { background: #fff1dc; }
pre { background: #f7f7f7; padding: 6px 10px; overflow-x: auto; font-size: 0.85em; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-style: italic; color: #444; }
.na { color: #a00; font-weight: bold; }
.verdict-ok { color: #0a0; font-weight: bold; font-size: 1.2em; }
.verdict-fail { color: #c00; font-weight: bold; font-size: 1.2em; }
"""


def _table(t: Table, rep: Report | None = None) -> str:
    res = rep.resolve if rep is not None else (lambda x: x)
    out = ["<table>", f"<caption>{escape(res(t.caption))}</caption>", "<tr>"]
    out += [f"<th>{escape(h)}</th>" for h in t.header]
    out.append("</tr>")
    for i, r in enumerate(t.rows):
        cls = t.status[i] if i < len(t.status) and t.status[i] else ""
        out.append(f'<tr class="{cls}">' if cls else "<tr>")
        out += [f"<td>{escape(res(str(c)))}</td>" for c in r]
        out.append("</tr>")
    out.append("</table>")
    return "\n".join(out)


def _section(s: Section, num: int, rep: Report) -> str:
    out = [f'<section id="{escape(s.key)}">', f"<h2>{num}. {escape(s.title)}</h2>"]
    if not s.available:
        out.append(f'<p class="na">{escape(s.note)}</p>')
    for p in s.paragraphs:
        out.append(f"<p>{escape(rep.resolve(p))}</p>")
    for t in s.tables:
        out.append(_table(t, rep))
    for cap, text in s.blocks:
        out.append(f"<p><b>{escape(cap)}</b></p><pre>{escape(text)}</pre>")
    for f in s.figures:
        data = base64.b64encode(f.png()).decode("ascii")
        out.append(f'<figure id="{escape(f.name)}"><img alt="{escape(f.title)}" '
                   f'src="data:image/png;base64,{data}">'
                   f"<figcaption>Figure {rep.fig_no(f.name)}: {escape(f.title)}."
                   f"{(' ' + escape(f.caption)) if f.caption else ''}</figcaption></figure>")
    out.append("</section>")
    return "\n".join(out)


def render_html(rep: Report) -> str:
    """The report as one HTML document (string)."""
    nav = "".join(f'<li><a href="#{escape(s.key)}">{escape(s.title)}</a>'
                  + ("" if s.available else " <span class=\"na\">(not available)</span>")
                  + "</li>" for s in rep.sections)
    body = "\n".join(_section(s, i + 1, rep) for i, s in enumerate(rep.sections))
    block = "".join(f"<tr><th>{escape(k)}</th><td>{escape(v)}</td></tr>" for k, v in rep.title_block)
    cls = "verdict-ok" if rep.ok else "verdict-fail"
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f"<meta name=\"generator\" content=\"wncs {escape(str(rep.meta.get('tool_version')))}\">\n"
        f"<title>{escape(rep.title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n"
        f"<h1>{escape(rep.title)}</h1>\n<p class=\"sub\">{escape(rep.subtitle)}<br>"
        f"created {escape(rep.created_utc)} UTC</p>\n"
        f"<table class=\"block\">{block}</table>\n<p class=\"{cls}\" id=\"verdict\">"
        f"{escape(rep.verdict)}</p>\n<nav><ol>{nav}</ol></nav>\n{body}\n"
        "</body>\n</html>\n"
    )


def write_html(path: str | os.PathLike, rep: Report) -> Path:
    """Write the self-contained HTML atomically."""
    write_text(path, render_html(rep))
    return Path(path)
