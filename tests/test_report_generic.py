"""The report of a plant unlike the pendulum (issue 15): the gallery's DC motor (one input
"voltage" [V], one measured and tracked output "angle" [rad]) is labelled with its spec's names
and units only; the pendulum's names, "deg" and equation tags (33)-(35) appear nowhere.

Inputs are small: the spec's nominal gains (d_M = d_m, nothing certified: the report says so
instead of crashing), a 2 s simulation of laws A, C on constant round trips, a (d, H) map on
d = 0..6.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PENDULUM_WORDS = re.compile(r"\b(alpha|theta|deg)\b|\((33|34|35)\)", re.IGNORECASE)


class _Text(HTMLParser):
    def __init__(self):
        super().__init__()
        self.parts: list[str] = []
        self._skip = 0

    def handle_starttag(self, tag, attrs):  # noqa: ARG002
        self._skip += tag in ("style", "script")

    def handle_endtag(self, tag):
        self._skip -= tag in ("style", "script")

    def handle_data(self, data):
        if not self._skip:
            self.parts.append(data)


@pytest.fixture(scope="module")
def dc_report(tmp_path_factory):
    from wncs_design.design.gainset import nominal_gainset
    from wncs_design.formats.gainfile import write_gains
    from wncs_design.formats.run import write_run
    from wncs_design.report import make_report
    from wncs_design.sim.setup import setup_from_spec
    from wncs_design.sim.simulate import LinkDelays, run_simulation
    from wncs_design.spec.loader import load_spec

    tmp = tmp_path_factory.mktemp("dc")
    spec = load_spec(ROOT / "specs" / "examples" / "dc_motor.yaml")
    gs = nominal_gainset(spec)
    gp = write_gains(tmp / "gains.h5", gs)
    su = setup_from_spec(spec)
    res = run_simulation(gs, LinkDelays.constant(200, 1, 1, nnodes=len(su.node_rows)), ("A", "C"),
                         predictors="persistence", setup=su)
    rp = tmp / "run.h5"
    write_run(rp, res)
    files = make_report(gp, None, [rp], out=tmp / "rep", spec=spec, map_delays=(0, 6),
                        solvers=("CLARABEL",))
    return spec, files, tmp


def _html_text(path: Path) -> str:
    p = _Text()
    p.feed(path.read_text())
    return " ".join(p.parts)


def test_dc_motor_report_uses_its_own_names(dc_report):
    spec, files, tmp = dc_report
    texts = {"html": _html_text(Path(files.html))}
    if shutil.which("pdftotext"):
        out = subprocess.run(["pdftotext", str(files.pdf), "-"], capture_output=True, text=True)
        assert out.returncode == 0
        texts["pdf"] = out.stdout
    for kind, text in texts.items():
        bad = sorted({m.group(0) for m in PENDULUM_WORDS.finditer(text)})
        assert not bad, (kind, bad)
        for name in ("angle", "voltage", "speed", "current"):  # the spec's names
            assert name in text, (kind, name)
        assert "rms tracking [rad]" in " ".join(text.split()) and "max |voltage| [V]" in text, kind
        assert "no delay range certified" in text, kind  # nominal gains: d_M = d_m


def test_pendulum_tags_only_for_the_pendulum(paper_gains_file):
    from wncs_design.formats.gainfile import read_gains
    from wncs_design.report.signals import figure_columns, is_pendulum, report_setup, tag
    from wncs_design.spec.loader import load_spec

    gs = read_gains(paper_gains_file)
    spec = load_spec(ROOT / "specs" / "pendulum_manipulator.yaml")
    assert is_pendulum(gs) and is_pendulum(gs, spec) and tag(gs, spec, ", (35)") == ", (35)"
    assert [h for h, _ in figure_columns(report_setup(gs, spec))] == [
        "rms tracking [deg]", "max |alpha| [deg]", "max |u| [deg]"]
    dc = load_spec(ROOT / "specs" / "examples" / "dc_motor.yaml")
    assert not is_pendulum(gs.replace(plant_kind="state_space"))
    assert tag(gs, dc, ", (35)") == ""
    # an older pendulum gain file (no names stored) keeps the paper's labels
    old = read_gains(ROOT / "tests" / "data" / "baseline_default.h5")
    assert is_pendulum(old) and report_setup(old).outputs[1].name == "alpha"
