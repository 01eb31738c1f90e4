"""Assemble the margin report's sections from a gain file, a sweep, simulation runs and the
recomputed margins of :mod:`wncs_design.analysis.check`.

Numbers come from the modules that own them: rho(Phi), rho(Phi') from ``wncs_design.lti.spectra`` /
``wncs_design.analysis.sweep``, the certificate from ``wncs_design.lmi`` (through ``check``), responses
from ``wncs_design.sim.simulate``'s RUN.h5. A section whose input is missing says so ("not
available: ... not run") instead of failing.
"""

from __future__ import annotations

import datetime as _dt
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis.check import CheckResult
from ..formats.gainfile import GainSet
from . import figures as F
from .model import Report, Section, Table, fmt, fmt_matrix

DEG = math.pi / 180.0
#: (d, H) grid the report computes itself when no sweep file is given [samples]
DEFAULT_MAP_D = (0, 60)


def _flat(d: dict, prefix: str = "") -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for k, v in (d or {}).items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out += _flat(v, key + ".")
        else:
            out.append((key, v))
    return out


def _short(v: Any, n: int = 90) -> str:
    s = fmt(v) if not isinstance(v, str) else v
    s = " ".join(s.split())
    return s if len(s) <= n else s[: n - 3] + "..."


# ----------------------------------------------------------------------------- sections
def section_summary(check: CheckResult, runs: list[dict], spec: Any) -> Section:
    sec = Section("summary", "Margin summary")
    req = dict(getattr(spec, "requirements", None) or {})
    if spec is None:
        sec.paragraphs.append("No spec found (give --spec, or keep the spec named in the gain "
                              "file's provenance): thresholds are the defaults (max_rho = 1, "
                              "d_M as claimed by the gain file).")
    else:
        sec.paragraphs.append(f"Requirements from {spec.path}: "
                              + (", ".join(f"{k} = {v}" for k, v in req.items() if k != "note")
                                 or "none (defaults: max_rho = 1, d_M as claimed)") + ".")
    rows, status = [], []
    for it in check.items:
        rows.append([it.name, fmt(it.value), fmt(it.limit), fmt(it.baseline),
                     "PASS" if it.ok and it.kind != "info" else ("info" if it.kind == "info"
                                                                 else "FAIL"), it.message])
        status.append("info" if it.kind == "info" else ("pass" if it.ok else "fail"))
    for r in runs:
        for name, c in r["controllers"].items():
            a = c.get("attrs", {})
            st = bool(a.get("stable", False))
            msg = ("stable" if st else f"diverged at {fmt(a.get('diverged_at_s'))} s") + \
                f", rms tracking {fmt(a.get('rms_tracking_deg'), 4)} deg, max |alpha| " \
                f"{fmt(a.get('max_abs_alpha_deg'), 4)} deg"
            if "region_certified" in a:  # the runtime monitor (runtime/monitor.py)
                msg += (f"; outside the certified running-loop region {fmt(a.get('time_outside_s'))}"
                        f" s, longest excursion {fmt(a.get('longest_excursion_s'))} s"
                        if a["region_certified"] else
                        "; no certified running-loop region for this law (monitor: every tick "
                        "uncertified)")
            rows.append([f"simulation {r['label']}: controller {name}", "stable" if st else
                         "diverged", "", "", "info", msg])
            status.append("info")
    sec.tables.append(Table("Margins (recomputed from the gains) and their requirements",
                            ["margin", "value", "limit", "baseline", "status", "detail"], rows,
                            status))
    verdict = "ALL MARGINS HOLD" if check.ok else ("FAILED: " + ", ".join(
        i.name for i in check.failed))
    sec.paragraphs.insert(0, verdict)
    return sec


def section_plant(gs: GainSet, spec: Any) -> Section:
    sec = Section("plant", "Plant and discretization")
    rows = [["h", f"{gs.h:g} s"], ["L (constant input delay)", f"{gs.L} samples"],
            ["n states, m inputs", f"{gs.n}, {gs.m}"],
            ["p measured outputs, q tracked", f"{gs.C.shape[0]}, {gs.C_track.shape[0]}"]]
    if spec is not None:
        ps = spec.plant
        rows.insert(0, ["spec", f"{spec.path} (sha256 {spec.sha256[:12]}...)"])
        rows.insert(1, ["plant type", ps.kind])
        rows.append(["states", ", ".join(ps.states)])
        rows.append(["outputs (sensor order)", ", ".join(ps.outputs)])
        rows.append(["tracked", ", ".join(ps.tracked)])
        for k, v in ps.params.items():
            rows.append([f"param {k}", fmt(v)])
    sec.tables.append(Table("Plant", ["quantity", "value"], rows))
    if spec is not None and spec.plant.A is not None:
        sec.blocks.append(("Continuous A of (1)/(33)", fmt_matrix(spec.plant.A)))
        sec.blocks.append(("Continuous B of (1)/(34)", fmt_matrix(spec.plant.B)))
        dA = float(np.max(np.abs(spec.plant.Ad - gs.Ad)))
        sec.paragraphs.append(f"Zero-order-hold discretization (5) at h = {gs.h:g} s; the gain "
                              f"file's Ad differs from the spec's ZOH by {dA:.2e} (max abs).")
    sec.blocks.append(("Ad of (4)-(5), (35)", fmt_matrix(gs.Ad)))
    sec.blocks.append(("Bd of (4)-(5), (35)", fmt_matrix(gs.Bd)))
    sec.blocks.append(("C (measured outputs)", fmt_matrix(gs.C, 3)))
    sec.blocks.append(("C_track (tracked output)", fmt_matrix(gs.C_track, 3)))
    ol = np.linalg.eigvals(gs.Ad)
    cl = np.linalg.eigvals(gs.Ad + gs.Bd @ gs.F0)
    sec.tables.append(Table("Eigenvalues (|lambda| >= 1: unstable)", ["matrix", "eigenvalues",
                                                                          "max |lambda|"],
                            [["Ad (open loop)", _short(np.round(ol, 5), 200),
                              fmt(np.abs(ol).max())],
                             ["Ad + Bd F0 (no delay)", _short(np.round(cl, 5), 200),
                              fmt(np.abs(cl).max())]]))
    return sec


def section_gains(gs: GainSet, gains_file: str | None) -> Section:
    sec = Section("gains", "Gains and provenance")
    if gains_file:
        sec.paragraphs.append(f"Gain file: {gains_file} (schema wncs-gains/1).")
    sec.paragraphs.append(
        "Control law (17): u[k] = F0 xhat[k] + H0 r + v[k] with v = G zeta, zeta the adjoint "
        "(integral) state of the closed loop (12)-(13); F1 = C_track (Ad + Bd F0 - I)^-1 (11), "
        "H0 = -[C_track (Ad + Bd F0 - I)^-1 Bd]^-1 (10); Kalman predictor (16): "
        "xhat[k+1] = Ad xhat[k] + Bd u[k] + K (Y[k] - C xhat[k]).")
    for k, what in (("F0", "state feedback (m, n)"), ("F1", "(11) (q, n)"),
                    ("G", "integral feedback (m, q)"), ("H0", "feedforward (10) (m, q)"),
                    ("K", "steady-state Kalman gain (16) (n, p)")):
        sec.blocks.append((f"{k}: {what}", fmt_matrix(getattr(gs, k))))
    prov = [[k, _short(v)] for k, v in _flat(gs.provenance)]
    sec.tables.append(Table("Provenance", ["key", "value"], prov or [["(none)", ""]]))
    if gs.tuning:
        tun = [[k, _short(v)] for k, v in _flat(gs.tuning) if k not in ("scan_G", "scan_rho")]
        sec.tables.append(Table("Tuning of G", ["key", "value"], tun))
    return sec


def section_certificate(gs: GainSet, check: CheckResult) -> Section:
    m = check.margins
    sec = Section("certificate", "LMI certificate")
    cert = m.certificate
    ver = cert.get("verification", {}) or {}
    sec.paragraphs.append(
        f"Recomputed for x[k+1] = Ad x[k] + Bd F0 x[k - d(k)] (14), every time-varying delay "
        f"d(k) in [{m.d_m}, {m.d_M}] samples, criterion {m.criterion}: "
        + ("CERTIFIED (the solver's matrices pass the numpy re-verification)." if m.certified
           else "NOT certified (the numpy re-verification of the solver's answer fails)."))
    rows = [["criterion", m.criterion], ["d_m .. d_M", f"{m.d_m} .. {m.d_M}"],
            ["certified (numpy-verified)", fmt(m.certified)],
            ["verified margin (min eigenvalue of the normalized blocks)", fmt(m.cert_margin)],
            ["required margin", fmt(ver.get("margin_abs_required"))],
            ["min slack (margin - rounding bound)", fmt(ver.get("min_slack"))],
            ["solver / status", f"{cert.get('solver', '')} / {cert.get('solver_status', '')}"],
            ["solver margin t", fmt(cert.get("solver_margin_t"))],
            ["constant-delay necessary condition: max rho over [d_m, d_M]",
             fmt(ver.get("constant_delay_max_radius"))],
            ["verification", str(ver.get("message", ""))]]
    if m.d_M_certified is not None:
        rows.append(["largest certified d_M (search)", fmt(m.d_M_certified)])
    for a in cert.get("attempts", []) or []:
        rows.append([f"attempt {a.get('solver')}", f"status {a.get('status')}, t = "
                     f"{fmt(a.get('t'))}, verified {fmt(a.get('verified'))}"])
    sec.tables.append(Table("Certificate (recomputed)", ["item", "value"], rows))
    blocks = ver.get("blocks", {}) or {}
    if blocks:
        sec.tables.append(Table("Per-block verification", ["block", "size", "lambda_min",
                                                           "required"],
                                [[k, fmt(v.get("size")), fmt(v.get("lambda_min")),
                                  fmt(v.get("delta"))] for k, v in blocks.items()],
                                ["pass" if v.get("lambda_min", -1) >= v.get("delta", 0) else
                                 "fail" for v in blocks.values()]))
    stored = [[k, _short(v)] for k, v in _flat(gs.certificate)
              if not k.startswith("verification.blocks")]
    if stored:
        sec.tables.append(Table("Certificate as stored in the gain file (the writer's claim)",
                                ["key", "value"], stored))
    return sec


def section_synthesis(gs: GainSet) -> Section:
    """The synthesis record of ``synth-lmi`` (lmi.synthesis): the gain-scale search's trade-off
    between delay robustness and the delay-free loop's speed, and the LQR baselines."""
    sec = Section("synthesis", "Synthesis: delay robustness against speed")
    cert = gs.certificate or {}
    ss = cert.get("scale_search")
    if not isinstance(ss, dict) or "alpha" not in ss:
        sec.available = False
        sec.note = ("not available: the gain file has no synthesis record (gains not from "
                    "wncs synth-lmi, or from an older version)")
        return sec
    tc_F0 = cert.get("nominal_time_constant_s")
    sec.paragraphs.append(
        "The gain-scale search analyzes alpha F for the best gain F found so far: a smaller "
        "gain tolerates longer delays until the delay-free loop Ad + Bd F0 becomes too slow. "
        "Gains slower than the guard are never analyzed; the constant-delay bound is a "
        "necessary condition (no certificate beyond it), so only gains whose bound beats the "
        "best so far are analyzed.")
    rows = [["reported F0: certified d_M", fmt(gs.d_M)],
            ["reported F0: delay-free time constant [s]", fmt(tc_F0)],
            ["LQR start gain: delay-free time constant [s]",
             fmt(cert.get("lqr_time_constant_s"))],
            ["time-constant guard [s]", fmt(cert.get("max_time_constant_s"))]]
    best = cert.get("lqr_scan_best")
    if isinstance(best, dict):
        rows.append(["best gain of the LQR-weight scan: certified d_M", fmt(best.get("d_M"))])
    if cert.get("synthesis_wall_s") is not None:
        rows.append(["synthesis wall time [s]", fmt(cert.get("synthesis_wall_s"))])
    sec.tables.append(Table("Synthesis summary", ["item", "value"], rows))
    chosen = (float(tc_F0), int(gs.d_M)) if tc_F0 is not None and gs.d_M is not None else None
    sec.figures.append(F.fig_gain_scale(
        "fig-gain-scale", "Gain-scale search: certified d_M against the delay-free time constant",
        ss["time_constant_s"], ss["constant_delay_max_stable"], ss["d_M"],
        guard_s=float(cert.get("max_time_constant_s", np.inf)), chosen=chosen))
    return sec


def section_rho_phi(check: CheckResult, sweep: Any) -> Section:
    m = check.margins
    sec = Section("rho_phi", "rho(Phi) against the loop delay d")
    if sweep is not None:
        d, rho = np.asarray(sweep.d), np.asarray(sweep.rho_phi)
        src = f"sweep file {sweep.path} (wncs analyze)"
    else:
        d, rho = m.d, m.rho
        src = "computed by the report with wncs_design.lti.spectra (no sweep file given)"
    marks = []
    for dd in (30, 50):
        i = np.flatnonzero(d == dd)
        if i.size:
            marks.append((dd, float(rho[i[0]]), f"d = {dd}: {rho[i[0]]:.4f}"))
    title = "rho(Phi(d)) of eq. (15) against the loop delay d"
    sec.figures.append(F.fig_rho_phi("fig-rho-phi", title, d, rho, d_m=m.d_m, d_M=m.d_M,
                                     marks=marks))
    unstable = d[rho >= 1.0]
    sec.paragraphs.append(
        f"Source: {src}. Phi(d) is Schur for every constant d in [{m.d_m}, {m.max_stable_delay}]"
        f"; rho(Phi({m.d_M})) = {m.rho_dM:.6f}; first unstable d on the axis: "
        f"{int(unstable[unstable >= m.d_m].min()) if (unstable >= m.d_m).any() else 'none'}.")
    rows = [[str(int(k)), f"{r:.6f}", "yes" if r < 1 else "NO"] for k, r in zip(d, rho,
                                                                                 strict=True)
            if k in (m.d_m, m.d_M, 20, 25, 30, 40, 50, 60) or k == m.max_stable_delay
            or k == m.max_stable_delay + 1]
    sec.tables.append(Table("Selected delays", ["d", "rho(Phi(d))", "Schur"], rows,
                            ["pass" if r[2] == "yes" else "unstable" for r in rows]))
    return sec


def section_dh_map(gs: GainSet, check: CheckResult, sweep: Any,
                   map_delays: tuple[int, int] = DEFAULT_MAP_D) -> Section:
    m = check.margins
    sec = Section("dh_map", "(d, H) map of rho(Phi') with its stability boundary")
    if sweep is None:
        from ..analysis.sweep import run_sweep

        lo, hi = map_delays
        sweep = run_sweep(gs.Ad, gs.Bd, gs.F0, gs.F1, gs.G, range(lo, hi + 1),
                          range(0, hi + 1), workers=1, progress=False, desc=None)
        src = (f"computed by the report with wncs_design.analysis.sweep.run_sweep on d = {lo}..{hi}, "
               f"H = 0..{hi} (no sweep file given)")
    else:
        src = f"sweep file {sweep.path} (wncs analyze)"
    d, H, R = np.asarray(sweep.d), np.asarray(sweep.H), np.asarray(sweep.rho_pred)
    marks = []
    for dd, hh in ((30, 16), (50, 23)):
        i, j = np.flatnonzero(d == dd), np.flatnonzero(H == hh)
        if i.size and j.size:
            marks.append((dd, hh, f"({dd}, {hh}): {R[i[0], j[0]]:.4f}"))
    title = "rho(Phi'(d, H)) of eq. (41): stability boundary rho = 1"
    sec.figures.append(F.fig_dH_map("fig-dh-map", title, d, H, R, d_M=m.d_M, marks=marks))
    stable = np.isfinite(R) & (R < 1.0)
    n_st = stable.sum(axis=1)
    best = [(int(d[i]), int(H[np.nanargmin(np.where(np.isfinite(R[i]), R[i], np.inf))]),
             float(np.nanmin(R[i]))) for i in range(len(d)) if np.isfinite(R[i]).any()]
    maxd = -1
    for i in np.argsort(d):
        if n_st[i] == 0:
            break
        maxd = int(d[i])
    sec.paragraphs.append(f"Source: {src}. With state prediction every d up to {maxd} has a "
                          f"stabilising horizon H on the grid (without prediction: "
                          f"{m.max_stable_delay}).")
    rows = [[str(dd), str(hh), f"{r:.6f}", "yes" if r < 1 else "NO"] for dd, hh, r in best
            if dd in (20, 30, 40, 50, 60) or dd == maxd or dd == maxd + 1]
    sec.tables.append(Table("Best horizon per delay (smallest rho(Phi'))",
                            ["d", "H", "rho(Phi'(d, H))", "Schur"], rows,
                            ["pass" if r[3] == "yes" else "unstable" for r in rows]))
    return sec


def section_rtt(runs: list[dict], gs: GainSet) -> Section:
    sec = Section("rtt", "RTT traces and predictions")
    if not runs:
        sec.available = False
        sec.note = "not available: simulate not run (give RUN.h5 files)"
        return sec
    for k, r in enumerate(runs):
        t = np.asarray(r["t"])
        series: dict[str, np.ndarray] = {}
        ctrls = r["controllers"]
        first = next(iter(ctrls.values()), None)
        if first is not None and "rtt" in first:
            rtt = np.asarray(first["rtt"], dtype=float)
            for j in range(rtt.shape[1] if rtt.ndim == 2 else 0):
                series[f"RTT{j + 1} measured (eq. (3) age)"] = rtt[:, j]
        pred_from = None
        for name, c in ctrls.items():
            hh = np.asarray(c.get("Hhat", np.zeros((0, 0))), dtype=float)
            if pred_from is None and hh.ndim == 2 and np.any(hh > 0):
                pred_from = name  # the predictors see the same RTTs in every controller
                for j in range(hh.shape[1]):
                    series[f"predicted RTT{j + 1} (Hhat{j + 1}, (30))"] = hh[:, j]
        for name, c in ctrls.items():
            hz = np.asarray(c.get("H", []), dtype=float)
            if hz.size and np.any(hz > 0) and name != "A":
                series[f"{name}: horizon used"] = hz
        title = f"RTT traces and predictions: {r['label']}"
        sec.figures.append(F.fig_rtt(f"fig-rtt-{k}", title, t, series, h=gs.h, d_M=gs.d_M))
        a = r.get("attrs", {})
        sec.paragraphs.append(f"{r['label']}: trace {a.get('trace', '') or '(generated)'}, "
                              f"predictors {a.get('predictors', '')}, {len(t)} ticks "
                              f"({fmt(a.get('duration_s'))} s).")
    return sec


def section_responses(runs: list[dict], gs: GainSet) -> Section:
    sec = Section("responses", "Simulation responses of controllers A, B, C")
    if not runs:
        sec.available = False
        sec.note = "not available: simulate not run (give RUN.h5 files)"
        return sec
    a_state = int(np.argmax(np.abs(gs.C[1]))) if gs.C.shape[0] > 1 else 0
    t_state = int(np.argmax(np.abs(gs.C_track.reshape(-1))))
    for k, r in enumerate(runs):
        t = np.asarray(r["t"])
        panels: dict[str, dict[str, np.ndarray]] = {"alpha": {}, "theta": {}, "u": {}}
        for name, c in r["controllers"].items():
            x = np.asarray(c["x"], dtype=float)
            st = c.get("attrs", {}).get("stable", True)
            lab = name + ("" if st else " (diverged)")
            panels["alpha"][lab] = x[:, a_state] / DEG
            panels["theta"][lab] = x[:, t_state] / DEG
            panels["u"][lab] = np.asarray(c["u"], dtype=float) / DEG
        panels["theta"]["reference"] = np.asarray(r["reference"], dtype=float) / DEG
        title = f"Simulation responses (A, B, C): {r['label']}"
        sec.figures.append(F.fig_responses(f"fig-response-{k}", title, t, panels,
                                           units={"alpha": "deg", "theta": "deg", "u": "deg"}))
        rows = []
        for name, c in r["controllers"].items():
            a = c.get("attrs", {})
            rows.append([name, str(a.get("law", name)), fmt(a.get("stable")),
                         fmt(a.get("diverged_at_s")), fmt(a.get("rms_tracking_deg"), 4),
                         fmt(a.get("max_abs_alpha_deg"), 4), fmt(a.get("max_abs_u"), 4)])
        sec.tables.append(Table(f"Figures of {r['label']}", ["controller", "law", "stable",
                                                             "diverged at [s]",
                                                             "rms tracking [deg]",
                                                             "max |alpha| [deg]", "max |u|"],
                                rows, ["pass" if rr[2] == "yes" else "unstable" for rr in rows]))
    return sec


def section_poles(gs: GainSet, check: CheckResult) -> Section:
    from ..lti.spectra import phi

    m = check.margins
    sec = Section("poles", "Closed-loop eigenvalues at the certified worst-case delay")
    ev = np.linalg.eigvals(phi(gs.Ad, gs.Bd, gs.F0, gs.F1, gs.G, m.d_M))
    title = f"Eigenvalues of Phi(d_M = {m.d_M}) (15) and of Ad"
    sec.figures.append(F.fig_poles("fig-poles", title, {
        f"Phi({m.d_M})": ev, "Ad (open loop)": np.linalg.eigvals(gs.Ad)}))
    return sec


# ----------------------------------------------------------------------------- whole report
def build_report(
    gs: GainSet,
    check: CheckResult,
    *,
    gains_file: str | None = None,
    spec: Any = None,
    sweep: Any = None,
    runs: list[dict] | None = None,
    title: str | None = None,
    map_delays: tuple[int, int] = DEFAULT_MAP_D,
) -> Report:
    """The report for ``gs``: sections in reading order (summary first)."""
    runs = list(runs or [])
    name = getattr(spec, "raw", {}).get("name") if spec is not None else None
    title = title or f"wncs margin report: {name or Path(gains_file or 'gains').stem}"
    sub = (f"gains {gains_file or '(in memory)'}; d in [{check.margins.d_m}, "
           f"{check.margins.d_M}] samples, h = {gs.h:g} s")
    sections = [
        section_summary(check, runs, spec),
        section_plant(gs, spec),
        section_gains(gs, gains_file),
        section_certificate(gs, check),
        section_synthesis(gs),
        section_rho_phi(check, sweep),
        section_dh_map(gs, check, sweep, map_delays),
        section_poles(gs, check),
        section_rtt(runs, gs),
        section_responses(runs, gs),
    ]
    now = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    from .. import __version__

    return Report(title, sub, now, sections, meta={"tool_version": __version__,
                                                    "ok": check.ok})
