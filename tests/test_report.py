"""The margin report: PDF pages and figures (pypdf; pdftoppm when installed), the self-contained
HTML (headless Chromium screenshot when installed), sections that say "not available", the CLI.

Inputs are small and real: the paper's gains (d_M = 14, certified, see tests/test_check.py), a
(d, H) sweep on d, H = 0..30 (wncs_design.analysis.sweep), a 2 s simulation of controllers A, B, C on a
constant 4-sample round trip (wncs_design.sim.simulate).
"""

from __future__ import annotations

import base64
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from wncs_design.analysis import check as C
from wncs_design.formats.gainfile import read_gains, write_gains

CHROMIUM = Path("/usr/bin/chromium")
EXPECTED_FIGURES = {"fig-rho-phi", "fig-dh-map", "fig-poles", "fig-rtt-0", "fig-response-0"}


@pytest.fixture(scope="module")
def inputs(paper_gains_file, tmp_path_factory):
    from wncs_design.analysis.sweep import run_sweep, write_sweep
    from wncs_design.formats.run import write_run
    from wncs_design.sim.simulate import LinkDelays, run_simulation

    tmp = tmp_path_factory.mktemp("report")
    gp = tmp / "gains.h5"
    gs = read_gains(paper_gains_file).replace(d_M=14)
    write_gains(gp, gs)
    sw = run_sweep(gs.Ad, gs.Bd, gs.F0, gs.F1, gs.G, range(0, 31), range(0, 31), workers=1,
                   progress=False, desc=None)
    sp = tmp / "sweep.h5"
    write_sweep(sp, sw)
    res = run_simulation(gs, LinkDelays.constant(400, 2, 2), ("A", "B", "C"),
                         predictors="persistence")
    rp = tmp / "run.h5"
    write_run(rp, res)
    chk = C.run_check(gp, requirements={"min_d_M": 14, "max_rho": 1.0}, solvers=("CLARABEL",))
    return {"gains": gp, "sweep": sp, "run": rp, "check": chk, "tmp": tmp}


@pytest.fixture(scope="module")
def report(inputs):
    from wncs_design.report import make_report

    return make_report(inputs["gains"], inputs["sweep"], [inputs["run"]],
                       out=inputs["tmp"] / "out" / "rep", check=inputs["check"])


def test_report_files_and_sections(report):
    assert report.html.name == "rep.html" and report.pdf.name == "rep.pdf"
    assert report.html.is_file() and report.pdf.is_file()
    assert set(report.figures) == EXPECTED_FIGURES
    # every section has its input, except the synthesis record: imported paper gains have none
    sections = dict(report.sections)
    assert sections.pop("synthesis") is False
    assert all(sections.values()), sections
    assert report.ok  # d_M = 14 certified, rho(Phi(14)) < 1


def test_pdf_pages_and_figures(report):
    from pypdf import PdfReader

    r = PdfReader(report.pdf)
    texts = [p.extract_text() or "" for p in r.pages]
    assert len(texts) >= 9 + len(EXPECTED_FIGURES)  # >= one text page per section + figures
    for name in EXPECTED_FIGURES:  # each figure's page carries its name in the footer
        pages = [i for i, t in enumerate(texts) if f"[{name}]" in t]
        assert len(pages) == 1, name
    assert r.metadata.title.startswith("wncs margin report")
    assert set(r.metadata["/Keywords"].split()) == EXPECTED_FIGURES
    whole = "\n".join(texts)
    for title in ("rho(Phi(d)) of eq. (15)", "rho(Phi'(d, H)) of eq. (41)", "Margin summary",
                  "LMI certificate", "Gains and provenance", "Plant and discretization",
                  "RTT traces and predictions", "Simulation responses (A, B, C)"):
        assert title in whole, title
    assert "ALL MARGINS HOLD" in whole
    assert "1.9624" in whole  # F0 printed in the gains section


@pytest.mark.skipif(shutil.which("pdftoppm") is None,
                    reason="pdftoppm (poppler-utils) not installed: PDF rasterization skipped")
def test_pdf_renders_with_pdftoppm(report, tmp_path):
    from matplotlib.image import imread
    from pypdf import PdfReader

    n = len(PdfReader(report.pdf).pages)
    subprocess.run(["pdftoppm", "-r", "30", "-png", str(report.pdf), str(tmp_path / "p")],
                   check=True, capture_output=True, timeout=120)
    pngs = sorted(tmp_path.glob("p-*.png"))
    assert len(pngs) == n
    for p in pngs:  # every page has ink: not a blank render
        img = imread(p)
        assert img.std() > 0.01, p.name


def test_html_is_self_contained(report):
    html = report.html.read_text()
    assert "<script" not in html.lower()
    assert not re.search(r'(src|href)="(https?:)?//', html)  # no external resources
    for name in EXPECTED_FIGURES:
        m = re.search(rf'<figure id="{name}"><img alt="[^"]*" src="data:image/png;base64,'
                      r'([A-Za-z0-9+/=]+)"', html)
        assert m, name
        assert base64.b64decode(m.group(1))[:8] == b"\x89PNG\r\n\x1a\n"
    assert "ALL MARGINS HOLD" in html and 'class="fail"' not in html


@pytest.mark.skipif(not CHROMIUM.exists(), reason="/usr/bin/chromium not installed: "
                    "headless browser check skipped")
def test_html_opens_in_headless_chromium(report, tmp_path):
    from matplotlib.image import imread

    shot = tmp_path / "shot.png"
    cmd = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}", "--enable-logging=stderr",
           "--window-size=1200,2400", f"--screenshot={shot}",
           report.html.resolve().as_uri()]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert shot.is_file()
    img = imread(shot)
    assert img.shape[0] >= 2000 and img.std() > 0.01
    # page errors (a missing resource, a script error) are logged as such
    for bad in ("Failed to load resource", "Uncaught", "ERR_FILE_NOT_FOUND"):
        assert bad not in r.stderr, bad


def test_missing_stages_say_not_available(inputs):
    from wncs_design.report import make_report

    res = make_report(inputs["gains"], out=inputs["tmp"] / "bare", check=inputs["check"],
                      map_delays=(0, 20))
    assert res.sections["rtt"] is False and res.sections["responses"] is False
    assert res.sections["dh_map"] is True  # computed by the report itself
    html = res.html.read_text()
    assert html.count("not available: simulate not run") == 2
    assert "computed by the report with wncs_design.analysis.sweep.run_sweep on d = 0..20" in html
    assert {"fig-rho-phi", "fig-dh-map", "fig-poles"} == set(res.figures)


def test_failing_margins_are_marked(inputs, tmp_path):
    from wncs_design.report import make_report

    # a stricter requirement than the gains meet: rho(Phi(14)) = 0.998637 >= max_rho = 0.99
    m = inputs["check"].margins
    th = C.Thresholds(max_rho=0.99)
    items = C.evaluate(m, th)
    chk = C.CheckResult(all(i.ok for i in items), items, m, None, th)
    res = make_report(inputs["gains"], inputs["sweep"], out=tmp_path / "bad", check=chk)
    assert not res.ok
    html = res.html.read_text()
    assert "FAILED: rho(Phi(d_M))" in html and '<tr class="fail">' in html


@pytest.mark.slow  # subprocesses: a fresh interpreter imports cvxpy and compiles the SDP
def test_cli_report(wncs, inputs, tmp_path):
    r = wncs("report", inputs["gains"], inputs["sweep"], inputs["run"], "-o", tmp_path / "r",
             "--solver", "CLARABEL", "--json")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "r.html").is_file() and (tmp_path / "r.pdf").is_file()
    r = wncs("report", inputs["gains"], inputs["gains"], "-o", tmp_path / "x")
    assert r.returncode == 2
    assert "expected 'wncs-sweep/1'" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x.html").exists()


def test_synthesis_section_from_a_synth_lmi_gain_file():
    # the committed CI baseline is a `wncs run` gain file: it carries the gain-scale search
    from wncs_design.report import build as B

    gs = read_gains(Path(__file__).parent / "data" / "baseline_default.h5")
    sec = B.section_synthesis(gs)
    assert sec.available and [f.name for f in sec.figures] == ["fig-gain-scale"]
    items = dict(sec.tables[0].rows)
    assert items["reported F0: certified d_M"] == "36"
    ax = sec.figures[0].fig.axes[0]
    assert len(ax.lines) >= 3                       # bound, analyzed, guard, star
    bound = ax.lines[0].get_xdata()                 # only gains within the guard are drawn
    assert len(bound) > 0 and max(bound) <= gs.certificate["max_time_constant_s"]
    bare = B.section_synthesis(gs.replace(certificate={"certified": True}))
    assert not bare.available and "no synthesis record" in bare.note


def test_report_leaves_the_users_matplotlib_alone(tmp_path):
    # a notebook user's backend, rcParams and pyplot figures are untouched by importing the
    # report package and writing figures and a PDF (no matplotlib.use, no rcParams changes)
    code = f"""
import matplotlib
matplotlib.use("svg")
matplotlib.rcParams["lines.linewidth"] = 3.5
import matplotlib.pyplot as plt
mine = plt.figure()
before = dict(matplotlib.rcParams)
import wncs_design.report, wncs_design.report.figures as F, wncs_design.report.pdf as P
import wncs_design.report.html
from wncs_design.report.model import Report, Section
f = F.fig_poles("fig-poles", "poles", {{"loop": [0.5 + 0.1j, 0.9]}})
assert f.png()[:4] == b"\\x89PNG"
P.write_pdf({str(tmp_path / "r.pdf")!r}, Report("t", "s", "now", [Section("k", "K", figures=[f])]))
# the report's TrueType setting reached the PDF (type 42 fonts are FontFile2 streams)
assert b"FontFile2" in open({str(tmp_path / "r.pdf")!r}, "rb").read()
after = dict(matplotlib.rcParams)
changed = sorted(k for k in before if before[k] != after[k])
print(matplotlib.get_backend(), changed, plt.get_fignums() == [mine.number])
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["svg", "[]", "True"], out.stdout
