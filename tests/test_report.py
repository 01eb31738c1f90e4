"""The margin report: PDF pages and figures (pypdf; pdftoppm when installed), the self-contained
HTML (headless Chromium screenshot when installed), sections that say "not available", the CLI.

Inputs are small and real: the paper's gains (d_M = 14, certified, see tests/test_check.py), a
(d, H) sweep on d, H = 0..30 (wncs_design.analysis.sweep), a 2 s simulation of controllers A, B, C on a
constant 4-sample round trip (wncs_design.sim.simulate).
"""

from __future__ import annotations

import base64
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from wncs_design.analysis import check as C
from wncs_design.formats.gainfile import read_gains, write_gains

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
    assert 3 <= len(texts) <= 10  # typeset: a short document, not a page per table
    # page 1: the title block, the verdict and the requirement table
    p1 = texts[0]
    for item in ("spec SHA-256", "gain file", "tool version", "date", "ALL MARGINS HOLD",
                 "Verdict and requirements", "requirement", "d_M (idealised (14))"):
        assert item in p1, item
    # the d_M row's requirement is the spec's min_d_M (14 here), in samples and ms
    assert ">= 14 samples (70 ms) (spec)" in " ".join(p1.split())
    assert r.metadata.title.startswith("wncs margin report")
    assert set(r.metadata["/Keywords"].split()) == EXPECTED_FIGURES
    whole = " ".join("\n".join(texts).split())
    for title in ("rho(Phi(d)) of eq. (15)", "rho(Phi'(d, H)) of eq. (41)", "LMI certificate",
                  "Gains and provenance", "Plant and discretization",
                  "RTT traces and predictions", "Control laws and their simulated responses",
                  "no compensation", "state prediction", "no certificate of the running loop"):
        assert title in whole, title
    assert "1.9624" in whole  # F0 printed in the gains section
    for k, t in enumerate(texts):
        assert f"page {k + 1}" in t  # a page number on every page
    # every figure: a numbered caption, and a reference from the text before or after it
    n = len(EXPECTED_FIGURES) + ("fig-gain-scale" in report.figures)
    for j in range(1, n + 1):
        assert whole.count(f"Figure {j}:") >= 1, j          # caption (and maybe the text)
        assert whole.count(f"Figure {j}") >= 2, j           # caption + a reference


def test_model_references_every_figure(inputs):
    from wncs_design.report.build import build_report
    from wncs_design.report.model import Report

    gs = read_gains(inputs["gains"])
    from wncs_design.analysis.sweep import read_sweep
    from wncs_design.formats.run import read_run

    run = read_run(inputs["run"])
    run["label"] = "run 1"
    rep: Report = build_report(gs, inputs["check"], sweep=read_sweep(inputs["sweep"]), runs=[run])
    try:
        names = {f.name for f in rep.figures}
        assert rep.referenced() == names  # every figure referenced, no dangling reference
        assert [rep.fig_no(f.name) for f in rep.figures] == list(range(1, len(names) + 1))
        with pytest.raises(KeyError):
            rep.resolve("{fig:no-such-figure}")
    finally:
        rep.close()


def test_same_numbers_are_explained_from_the_run(inputs):
    # constant 4-sample round trips, persistence predictors: Hhat1 = Hhat2, so B and C use the
    # same horizon at every tick; the reason is computed from the run's H columns
    from wncs_design.formats.run import read_run
    from wncs_design.report.build import same_laws

    run = read_run(inputs["run"])
    pairs = same_laws(run["controllers"], L=read_gains(inputs["gains"]).L)
    assert [(a, b) for a, b, _ in pairs] == [("B", "C")]
    H = run["controllers"]["B"]["H"]
    assert f"({int(H.min())} .. {int(H.max())} samples)" in pairs[0][2]
    # a changed trajectory is not reported as equal
    run["controllers"]["C"]["x"] = run["controllers"]["C"]["x"] + 1e-9
    assert same_laws(run["controllers"], L=1) == []


def _need(tool: str) -> str | None:
    """The tool's path; under CI (CI=true) a missing tool fails the test instead of skipping."""
    path = shutil.which(tool)
    if path is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"{tool} not installed but CI=true: .ci/run must install it")
        pytest.skip(f"{tool} not installed")
    return path


ARTIFACTS = Path(__file__).resolve().parents[1] / "reports" / "screenshots"


def test_pdf_pages_render_and_no_text_runs_off(report):
    """Every page rendered (pdftoppm) and kept as an artefact; each word's box (pdftotext
    -bbox, independent of the PDF's writer) inside the page; the verdict on page 1."""
    from matplotlib.image import imread
    from pypdf import PdfReader

    ppm, ptt = _need("pdftoppm"), _need("pdftotext")
    n = len(PdfReader(report.pdf).pages)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    for old in ARTIFACTS.glob("report-page-*.png"):
        old.unlink()
    subprocess.run([ppm, "-r", "50", "-png", str(report.pdf), str(ARTIFACTS / "report-page")],
                   check=True, capture_output=True, timeout=120)
    pngs = sorted(ARTIFACTS.glob("report-page-*.png"))
    assert len(pngs) == n
    for p in pngs:  # every page has ink: not a blank render
        assert imread(p).std() > 0.01, p.name
    xml = subprocess.run([ptt, "-bbox", str(report.pdf), "-"], check=True, capture_output=True,
                         text=True, timeout=120).stdout
    pages = re.findall(r'<page width="([\d.]+)" height="([\d.]+)">(.*?)</page>', xml, re.S)
    assert len(pages) == n
    word = re.compile(r'<word xMin="([-\d.]+)" yMin="([-\d.]+)" xMax="([-\d.]+)" '
                      r'yMax="([-\d.]+)">([^<]*)</word>')
    for k, (w, h, body) in enumerate(pages):
        W, H = float(w), float(h)
        words = word.findall(body)
        assert words, f"page {k + 1} has no text"
        for x0, y0, x1, y1, txt in words:
            assert 0 <= float(x0) and float(x1) <= W and 0 <= float(y0) and float(y1) <= H, \
                f"page {k + 1}: {txt!r} at ({x0}, {y0})-({x1}, {y1}) leaves the {W} x {H} page"
        if k == 0:
            assert "HOLD" in [t for *_, t in words]  # the verdict on page 1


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


def test_html_opens_in_headless_chromium(report, tmp_path):
    from matplotlib.image import imread

    chromium = _need("chromium")
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    shot = ARTIFACTS / "report-html.png"
    cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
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
    html = report.html.read_text()
    # the verdict before the first section; every figure captioned and referenced in the text
    assert html.index('id="verdict"') < html.index("<section")
    for f in re.findall(r'<figure id="([^"]+)"', html):
        no = re.search(rf'<figure id="{f}">.*?<figcaption>Figure (\d+):', html, re.S).group(1)
        assert html.count(f"Figure {no}") >= 2, f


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
assert open({str(tmp_path / "r.pdf")!r}, "rb").read()[:5] == b"%PDF-"
after = dict(matplotlib.rcParams)
changed = sorted(k for k in before if before[k] != after[k])
print(matplotlib.get_backend(), changed, plt.get_fignums() == [mine.number])
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["svg", "[]", "True"], out.stdout


def test_title_block_says_certified_only_of_a_verified_range(inputs):
    """The title block's delay range of (14) is the one the check judged; when a requirement
    lifts it above what the file's certificate covers, it reads NOT certified (it read
    "certified" whatever the verdict)."""
    from wncs_design.report.build import build_report

    gs = read_gains(inputs["gains"])
    bad = C.run_check(inputs["gains"], requirements={"min_d_M": 40}, solvers=("CLARABEL",))
    assert inputs["check"].margins.certified and not bad.margins.certified
    for chk, want in ((inputs["check"], "certified 5 .. 14 samples"),
                      (bad, "NOT certified: 5 .. 40 samples")):
        rep = build_report(gs, chk)
        try:
            row = dict(rep.title_block)["delay range of the idealised (14)"]
        finally:
            rep.close()
        assert row.startswith(want), row
