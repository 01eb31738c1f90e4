"""The margin report: one self-contained HTML file and a multi-page PDF.

``make_report(gains, sweep=None, runs=(), out="reports/NAME")`` writes ``NAME.html`` and
``NAME.pdf`` (atomically): plant and discretization, gains with provenance, the LMI certificate
(recomputed and numpy-verified through :mod:`wncs_design.analysis.check`), rho(Phi(d)) of (15) with the
stability limit, the (d, H) map of rho(Phi') of (41) with its boundary, RTT traces and
predictions and the responses of controllers A, B, C (from RUN.h5 files), and the margin
summary with pass/fail against the spec's ``requirements``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import SpecError
from ..formats.gainfile import GainSet, read_gains

__all__ = ["ReportFiles", "make_report", "find_spec"]


@dataclass
class ReportFiles:
    """What ``make_report`` wrote and judged."""

    html: Path
    pdf: Path
    ok: bool
    figures: list[str]
    sections: dict[str, bool]  # key -> available
    check: Any


def find_spec(gs: GainSet, spec: Any = None, gains_file: str | os.PathLike | None = None):
    """The spec to judge ``gs`` by: ``spec`` (a SystemSpec or a path), else the spec file named
    in the gain file's provenance (as written, then relative to the gain file's folder), else
    None. Returns a SystemSpec or None."""
    from ..spec.loader import SystemSpec, load_spec

    if isinstance(spec, SystemSpec):
        return spec
    if spec is not None:
        return load_spec(spec)
    name = (gs.provenance or {}).get("spec_file")
    if not isinstance(name, str) or not name:
        return None
    cands = [Path(name)]
    if gains_file is not None and not Path(name).is_absolute():
        cands.append(Path(gains_file).parent / name)
    for c in cands:
        if c.is_file():
            try:
                return load_spec(c)
            except SpecError:
                return None
    return None


def _label(path: str | os.PathLike, i: int) -> str:
    return f"run {i + 1} ({Path(path).name})"


def make_report(
    gains: str | os.PathLike | GainSet,
    sweep: str | os.PathLike | Any | None = None,
    runs: list[str | os.PathLike | dict] | tuple = (),
    *,
    out: str | os.PathLike = "reports/report",
    spec: Any = None,
    check: Any = None,
    baseline: str | os.PathLike | None = None,
    solvers: tuple[str, ...] | None = None,
    title: str | None = None,
    map_delays: tuple[int, int] = (0, 60),
    predictor: dict | None = None,
) -> ReportFiles:
    """Write the margin report, ``out``.html and ``out``.pdf, for a gain set.

    Sections: plant, gains, the LMI certificate of (14), rho(Phi(d)) of (15), the (d, H) map of
    rho(Phi'(d, H)) of (41), RTT traces and responses of the runs, the margin summary.

    Parameters
    ----------
    gains : str, PathLike or GainSet
        A gain file or a GainSet.
    sweep : str, PathLike or Sweep, optional
        A sweep file (``wncs analyze``) or a Sweep; None: the report computes rho(Phi) and a
        (d, H) grid itself.
    runs : sequence of str, PathLike or dict
        RUN.h5 files (``wncs simulate``) or ``read_run`` dicts.
    out : str or PathLike
        Base name of the two files (a ``.html``/``.pdf`` suffix is dropped).
    spec : SystemSpec, str or PathLike, optional
        The spec whose requirements judge the margins (default: the gain file's provenance spec).
    check : CheckResult, optional
        A precomputed :func:`wncs_design.analysis.check.run_check` result (else computed here).
    baseline : str or PathLike, optional
        Baseline gain file of the check.
    solvers : tuple of str, optional
        SDP solvers of the check.
    title : str, optional
        The report's title.
    map_delays : (int, int)
        Delays (lo, hi) [samples] of the (d, H) map computed when no sweep is given
        (H = lo .. hi too).
    predictor : dict, optional
        The predictor stage's ``predictor.json`` (``wncs run``): adds the "RTT predictor"
        section (which predictor per node, why, and law C's closed-loop Monte Carlo).

    Returns
    -------
    ReportFiles
        The two paths, ``ok`` (every margin passed), the figures' names, the sections and the
        check.
    """
    from .._util.threads import single_blas_thread

    with single_blas_thread():  # many small eigenproblems: see _util.threads
        return _make_report(gains, sweep, runs, out=out, spec=spec, check=check,
                            baseline=baseline, solvers=solvers, title=title,
                            map_delays=map_delays, predictor=predictor)


def _make_report(gains, sweep, runs, *, out, spec, check, baseline, solvers, title, map_delays,
                 predictor=None) -> ReportFiles:
    from ..analysis.check import run_check
    from ..analysis.sweep import read_sweep
    from ..formats.run import read_run
    from .build import build_report
    from .html import write_html
    from .pdf import write_pdf

    gains_file = None if isinstance(gains, GainSet) else str(gains)
    gs = gains if isinstance(gains, GainSet) else read_gains(gains)
    sp = find_spec(gs, spec, gains_file)
    sw = read_sweep(sweep) if isinstance(sweep, (str, os.PathLike)) else sweep
    rr: list[dict] = []
    for i, r in enumerate(runs or ()):
        d = read_run(r) if isinstance(r, (str, os.PathLike)) else dict(r)
        d.setdefault("label", _label(r, i) if isinstance(r, (str, os.PathLike)) else f"run {i + 1}")
        if not d.get("controllers"):
            continue  # a Monte Carlo-only file has no trajectories
        rr.append(d)
    if check is None:
        check = run_check(gs, baseline=baseline,
                          requirements=None if sp is None else sp.requirements,
                          solvers=solvers, reuse=True,
                          deployed_law=None if sp is None else sp.deployment["law"])
    rep = build_report(gs, check, gains_file=gains_file, spec=sp, sweep=sw, runs=rr,
                       title=title, map_delays=tuple(map_delays), predictor=predictor)
    base = Path(out)
    if base.suffix.lower() in (".html", ".pdf"):
        base = base.with_suffix("")
    html = base.parent / (base.name + ".html")
    pdf = base.parent / (base.name + ".pdf")
    try:
        write_html(html, rep)
        write_pdf(pdf, rep)
    finally:
        rep.close()
    return ReportFiles(html, pdf, bool(check.ok), [f.name for f in rep.figures],
                       {s.key: s.available for s in rep.sections}, check)
