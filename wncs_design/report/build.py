"""Assemble the margin report's sections from a gain file, a sweep, simulation runs and the
recomputed margins of :mod:`wncs_design.analysis.check`.

Numbers come from the modules that own them: rho(Phi), rho(Phi') from ``wncs_design.lti.spectra`` /
``wncs_design.analysis.sweep``, the certificate from ``wncs_design.lmi`` (through ``check``), responses
from ``wncs_design.sim.simulate``'s RUN.h5. A section whose input is missing says so ("not
available: ... not run") instead of failing.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis.check import CheckResult
from ..formats.gainfile import GainSet
from . import figures as F
from .model import Report, Section, Table, fmt, fmt_matrix
from .signals import figure_columns, figure_value, figures_text, report_setup, response_panels, tag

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


def dly(k: Any, h: float) -> str:
    """A delay of ``k`` samples as "k samples (k h ms)"; a pair (lo, hi) as a range."""
    if isinstance(k, (list, tuple)) and len(k) == 2:
        return f"{int(k[0])} .. {int(k[1])} samples ({k[0] * h * 1e3:g} .. {k[1] * h * 1e3:g} ms)"
    if k is None:
        return "n/a"
    return f"{int(k)} samples ({int(k) * h * 1e3:g} ms)"


#: plain-words description of each control law (runtime/controller.py)
LAW_TEXT = {
    "A": "no compensation: u = F0 xhat + H0 r + G zeta with the Kalman estimate xhat (16) of "
         "the current state; the loop delay is ignored",
    "B": "state prediction (19) over the horizon H = Hhat1, the predicted RTT of Sensor1 "
         "(floored at the constant delay L)",
    "C": "state prediction (19) over H = max(Hhat1, Hhat2), the worse of the two predicted "
         "RTTs (floored at L), eq. (20)",
    "D": "timestamp-aware estimation: measurements fused at their sampling ticks, the state "
         "propagated to the actuation tick with the stored inputs (H = the data's true age)",
}


def _limit(it: Any, check: CheckResult, h: float) -> str:
    """Each requirement's own limit (the spec's or the option's), not the design's own value."""
    th = check.thresholds
    src = f" ({th.sources[k]})" if (k := {"d_M": "min_d_M", "rho(Phi(d_M))": "max_rho",
                                          "stable_delays": "stable_delays"}.get(it.name)) \
        and k in th.sources else ""
    if it.name == "d_M":
        if th.min_d_M is not None:
            return f">= {dly(th.min_d_M, h)}{src}"
        return f">= {dly(it.limit, h)} (the gain file's own claim; no min_d_M)"
    if it.name == "rho(Phi(d_M))":
        return f"< {fmt(it.limit)}{src}"
    if it.name == "stable_delays":
        return f"Schur on {dly(it.limit, h)}{src}"
    return fmt(it.limit)


def _value(it: Any, h: float) -> str:
    if it.name in ("d_M", "stable_delays", "max stable delay vs baseline") and it.value is not None:
        return dly(it.value, h)
    return fmt(it.value)


# ----------------------------------------------------------------------------- sections
def section_summary(check: CheckResult, runs: list[dict], spec: Any,
                    gs: GainSet | None = None) -> Section:
    """Page 1: the requirement table (Table 1: each margin against the spec's own limit, then
    one row per simulated controller) and, with ``gs``, certified against simulated (Table 2)."""
    sec = Section("summary", "Verdict and requirements")
    h = gs.h if gs is not None else float("nan")
    su = report_setup(gs, spec) if gs is not None else None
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
        name = it.name + (" (idealised (14))" if it.name == "d_M" else "")
        rows.append([name, _value(it, h), _limit(it, check, h), fmt(it.baseline),
                     "PASS" if it.ok and it.kind != "info" else ("info" if it.kind == "info"
                                                                 else "FAIL"), it.message])
        status.append("info" if it.kind == "info" else ("pass" if it.ok else "fail"))
    for r in runs:
        for name, c in r["controllers"].items():
            a = c.get("attrs", {})
            st = bool(a.get("stable", False))
            msg = ("stable" if st else f"diverged at {fmt(a.get('diverged_at_s'))} s") + \
                (", " + figures_text(a, su, fmt) if su is not None else "")
            if "region_certified" in a:  # the runtime monitor (runtime/monitor.py)
                msg += (f"; outside the certified running-loop region {fmt(a.get('time_outside_s'))}"
                        f" s, longest excursion {fmt(a.get('longest_excursion_s'))} s"
                        if a["region_certified"] else
                        "; no certified running-loop region for this law (monitor: every tick "
                        "uncertified)")
            rows.append([f"simulation {r['label']}: controller {name}", "stable" if st else
                         "diverged", "(simulated only)", "", "info", msg])
            status.append("info")
    sec.tables.append(Table("Table 1: margins recomputed from the gains against the spec's "
                            "requirements (source: analysis.check in the report stage, from the "
                            "gain file; d_M is of the idealised loop (14), every delay d(k) in "
                            "[d_m, d_M])",
                            ["margin", "value", "requirement", "baseline", "status", "detail"],
                            rows, status))
    if gs is not None:
        sec.tables.append(_certified_vs_simulated(gs, check, runs, su))
    sec.paragraphs.append(
        "Provenance: requirements from the spec file; the margins recomputed by the report "
        "stage (analysis.check: the LMI certificate of (14) re-verified in numpy, rho(Phi(d)) of "
        "(15) by lti.spectra) from the gain file written by the synth/tune/kalman stages; the "
        "(d, H) map and rho curve from the sweep file of the analyze stage; the simulation "
        "figures from the RUN.h5 file of the simulate stage (sim.simulate on the spec's network "
        "trace). Delays in samples, with h from the gain file; ms = samples x h.")
    return sec


def _certified_vs_simulated(gs: GainSet, check: CheckResult, runs: list[dict], su: Any) -> Table:
    """Per law: what is certified (the running loop's RTT box, when the gain file has one) and
    what is only simulated (the runs)."""
    h = gs.h
    m = check.margins
    laws: list[str] = []
    for r in runs:
        laws += [k for k in r["controllers"] if k not in laws]
    for k in sorted((gs.running_loop or {}).keys()):
        if k not in laws:
            laws.append(k)
    rows, status = [], []
    rows.append(["loop (14), x[k+1] = Ad x + Bd F0 x[k - d(k)]",
                 (f"certified for d(k) in {dly((m.d_m, m.d_M), h)} (idealised (14))" if
                  m.certified else "NOT certified (idealised (14))"), "not simulated (a model)"])
    status.append("pass" if m.certified else "fail")
    from ..lmi.running_loop import verify_entry

    for law in laws:
        rl = (gs.running_loop or {}).get(law) or {}
        chk = verify_entry(gs, law, rl) if rl and rl.get("certified") else None
        if chk is not None and chk.ok:
            lo, hi = rl.get("rtt_min_samples"), rl.get("rtt_max_samples")
            cert = (f"running loop certified for per-node RTT boxes min {fmt(np.asarray(lo))}, "
                    f"max {fmt(np.asarray(hi))} samples (x {h * 1e3:g} ms)")
            if chk.input_margin is not None:
                cert += (f"; robust to any actuator gain error within "
                         f"+-{100 * chk.input_margin:.2f} %, constant or time-varying (small "
                         "gain on the certified ||T_u||inf; the gain file's model otherwise)")
        elif chk is not None:
            cert = f"running-loop certificate stored but it does NOT re-verify ({chk.message})"
        elif rl:
            cert = f"running-loop certificate present but not verified ({rl.get('reason', '')})"
        else:
            cert = "no certificate of the running loop"
        sims = []
        for r in runs:
            c = r["controllers"].get(law)
            if c is None:
                continue
            a = c.get("attrs", {})
            st = bool(a.get("stable", False))
            rtt = np.asarray(c.get("rtt", np.zeros((0, 0))), dtype=float)
            mx = (f", RTT seen up to {dly(int(np.nanmax(rtt)), h)}"
                  if rtt.size and np.isfinite(rtt).any() else "")
            msg = ("stable" if st else f"diverged at {fmt(a.get('diverged_at_s'))} s") + \
                ", " + figures_text(a, su, fmt).split(", ")[0] + mx
            if "region_certified" in a and a["region_certified"]:
                msg += (f"; outside the certified region {fmt(a.get('time_outside_s'))} s, "
                        f"longest excursion {fmt(a.get('longest_excursion_s'))} s")
            sims.append(f"{r['label']}: {msg}")
        rows.append([f"law {law}: {LAW_TEXT.get(law, law).split(':')[0]}", cert,
                     "; ".join(sims) or "not simulated"])
        status.append("info")
    return Table("Table 2: certified and only simulated, side by side",
                 ["loop", "certified (numpy re-verified)", "simulated only (RUN.h5)"], rows, status)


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
        sec.blocks.append(("Continuous A" + tag(gs, spec, " of (1)/(33)"), fmt_matrix(spec.plant.A)))
        sec.blocks.append(("Continuous B" + tag(gs, spec, " of (1)/(34)"), fmt_matrix(spec.plant.B)))
        dA = float(np.max(np.abs(spec.plant.Ad - gs.Ad)))
        sec.paragraphs.append(f"Zero-order-hold discretization (5) at h = {gs.h:g} s; the gain "
                              f"file's Ad differs from the spec's ZOH by {dA:.2e} (max abs).")
    sec.blocks.append(("Ad of (4)-(5)" + tag(gs, spec, ", (35)"), fmt_matrix(gs.Ad)))
    sec.blocks.append(("Bd of (4)-(5)" + tag(gs, spec, ", (35)"), fmt_matrix(gs.Bd)))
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
           else "no delay range certified (d_M = d_m: no interval, no SDP solved)."
           if m.d_M <= m.d_m else
           "NOT certified (the numpy re-verification of the solver's answer fails)."))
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
    # the writer's claim, without the synthesis records (section "Synthesis") and the
    # re-verification data (block scales, attempts): those stay in the gain file
    skip = ("verification.blocks", "block_scales", "scale_search", "lqr_scan", "bisection",
            "solver_attempts", "balancing_scales", "lqr_start_F0")
    stored = [[k, _short(v)] for k, v in _flat(gs.certificate) if not k.startswith(skip)]
    if stored:
        sec.tables.append(Table("Certificate as stored in the gain file (the writer's claim)",
                                ["key", "value"], stored))
    return sec


def section_synthesis(gs: GainSet) -> Section:
    """The synthesis record of ``synth-lmi`` (lmi.synthesis): the gain-scale search's trade-off
    between delay robustness and the delay-free loop's speed, and the LQR baselines."""
    sec = Section("synthesis", "Synthesis: delay robustness against speed")
    cert = gs.certificate or {}
    if cert.get("recertified_after"):       # deployment.tune: joint moved F0 after synth-lmi
        return _section_retuned(sec, gs, cert)
    ss = cert.get("scale_search")
    if not isinstance(ss, dict) or "alpha" not in ss:
        sec.available = False
        sec.note = ("not available: the gain file has no synthesis record (gains not from "
                    "wncs synth-lmi, or from an older version)")
        return sec
    tc_F0 = cert.get("nominal_time_constant_s")
    sec.paragraphs.append(
        "The gain-scale search analyzes the scaled gains c F (scale c) of the best gain F found "
        "so far: a smaller gain tolerates longer delays until the delay-free loop Ad + Bd F0 "
        "becomes too slow. "
        "Gains slower than the guard are never analyzed; the constant-delay bound is a "
        "necessary condition (no certificate beyond it), so only gains whose bound beats the "
        "best so far are analyzed ({fig:fig-gain-scale}).")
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


def _section_retuned(sec: Section, gs: GainSet, cert: dict) -> Section:
    """The synthesis section of gains whose F0 and G were re-tuned for law T's running loop
    (``deployment.tune: joint``): what (14) certified before and after, and what it bought."""
    before = cert.get("before_retune") or {}
    joint = ((gs.provenance or {}).get("kalman") or {}).get("law_t_joint") or {}

    def pct(v: Any) -> str:
        return "n/a" if v is None else f"+-{100 * float(v):.2f} %"

    sec.paragraphs.append(
        f"After the synthesis of F0 for the idealised model (14), F0 and G were re-tuned with K "
        f"for law T's running loop ({cert['recertified_after']}, deployment.tune: joint): the "
        f"largest certified input margin of the loop that runs, under the synthesis' "
        f"time-constant guard. Model (14) was then re-certified for the new F0; its idealised "
        f"d_M is what the new F0 earns, not the synthesis'.")
    rows = [["synthesis F0: certified d_M (idealised (14))", fmt(before.get("d_M"))],
            ["re-tuned F0: certified d_M (idealised (14))",
             fmt(gs.d_M) if cert.get("certified") else "not certified"],
            ["law T certified input margin, K alone", pct(joint.get("start_margin"))],
            ["law T certified input margin, F0, G and K", pct(joint.get("margin"))],
            ["margin evaluations of the search", fmt(joint.get("evals"))],
            # t_rtt_max: auto: the band and the joint search alternated (the rows above are
            # the last round's, at its band)
            *[[f"round {k + 1}: band R [samples], margin K alone -> F0, G and K",
               f"{r.get('R')}: {pct(r.get('start_margin'))} -> {pct(r.get('margin'))}"]
              for k, r in enumerate(joint.get("rounds") or [])],
            ["re-tuned F0: delay-free time constant [s]",
             fmt(cert.get("nominal_time_constant_s"))],
            ["time-constant guard [s]", fmt(cert.get("max_time_constant_s"))]]
    sec.tables.append(Table("Re-tuned for the running loop", ["item", "value"], rows))
    return sec


def section_rho_phi(check: CheckResult, sweep: Any, h: float = float("nan")) -> Section:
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
    first = unstable[unstable >= m.d_m]
    sec.paragraphs.append(
        f"{{fig:fig-rho-phi}} shows the spectral radius of Phi(d) (15) for each constant loop "
        f"delay d. Source: {src}. Phi(d) is Schur for every constant d in "
        f"{dly((m.d_m, m.max_stable_delay), h)}"
        + (" (the end of the computed range: larger d not computed)"
           if m.max_stable_delay >= m.d_cap else "")
        + f"; rho(Phi({m.d_M})) = {m.rho_dM:.6f}; first "
        f"unstable d on the axis: {dly(int(first.min()), h) if first.size else 'none'}.")
    rows = [[dly(int(k), h), f"{r:.6f}", "yes" if r < 1 else "NO"] for k, r in zip(d, rho,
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
    sec.paragraphs.append(f"{{fig:fig-dh-map}} maps rho(Phi'(d, H)) (41) of the loop with state "
                          f"prediction over a constant horizon H. Source: {src}. With state "
                          f"prediction every d up to {dly(maxd, gs.h)} has a stabilising horizon "
                          f"H on the grid (without prediction: {dly(m.max_stable_delay, gs.h)}).")
    rows = [[dly(dd, gs.h), str(hh), f"{r:.6f}", "yes" if r < 1 else "NO"] for dd, hh, r in best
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
        stats = ""
        if first is not None and "rtt" in first:
            rtt = np.asarray(first["rtt"], dtype=float)
            parts = []
            for j in range(rtt.shape[1] if rtt.ndim == 2 else 0):
                q = rtt[np.isfinite(rtt[:, j]), j]
                if q.size:
                    parts.append(f"RTT{j + 1} median {dly(int(np.median(q)), gs.h)}, 99th "
                                 f"percentile {dly(int(np.percentile(q, 99)), gs.h)}, max "
                                 f"{dly(int(q.max()), gs.h)}")
            stats = (" Measured (from RUN.h5): " + "; ".join(parts) + ".") if parts else ""
        sec.paragraphs.append(f"{{fig:fig-rtt-{k}}} shows the round trips of {r['label']} (trace "
                              f"{a.get('trace', '') or '(generated)'}, predictors "
                              f"{a.get('predictors', '')}, {len(t)} ticks "
                              f"({fmt(a.get('duration_s'))} s)) with the predictions and the "
                              f"horizons the laws used; the lower panel zooms on the largest "
                              f"RTT.{stats}")
    return sec


def section_responses(runs: list[dict], gs: GainSet, spec: Any = None) -> Section:
    sec = Section("responses", "Control laws and their simulated responses")
    laws = sorted({k for r in runs for k in r["controllers"]}) or list(LAW_TEXT)
    sec.tables.append(Table("The control laws (runtime/controller.py)", ["law", "what it does"],
                            [[k, LAW_TEXT.get(k, k)] for k in laws]))
    if not runs:
        sec.available = False
        sec.note = "not available: simulate not run (give RUN.h5 files)"
        return sec
    su = report_setup(gs, spec)
    cols = figure_columns(su)
    for k, r in enumerate(runs):
        t = np.asarray(r["t"])
        panels, units = response_panels(r, gs, su)
        names = ", ".join(r["controllers"])
        title = f"Simulation responses ({names}): {r['label']}"
        same = same_laws(r["controllers"], gs.L)
        sec.figures.append(F.fig_responses(f"fig-response-{k}", title, t, panels, units=units,
                                           overlap=[p[1] for p in same]))
        what = [f"the measured output {s.label()}" for s in su.outputs
                if s.name not in {x.name for x in su.tracked}]
        what += [f"the tracked output {s.label()} against its reference" for s in su.tracked]
        sec.paragraphs.append(
            f"{{fig:fig-response-{k}}} shows " + ", ".join(what) + " (last panel: zoom on the "
            f"first reference step) and the input"
            f"{'s' if len(su.inputs) > 1 else ''} {', '.join(s.label() for s in su.inputs)} of "
            f"each controller on {r['label']} (source: RUN.h5 of the simulate stage). "
            + " ".join(f"Laws {a} and {b} give the same numbers: {why}." for a, b, why in same))
        rows = []
        for name, c in r["controllers"].items():
            a = c.get("attrs", {})
            rows.append([name, LAW_TEXT.get(name, str(a.get("law", name))).split(":")[0],
                         fmt(a.get("stable")), fmt(a.get("diverged_at_s"))]
                        + [fmt(figure_value(a, keys), 4) for _, keys in cols])
        sec.tables.append(Table(f"Figures of {r['label']} (simulated only)",
                                ["controller", "law", "stable", "diverged at [s]"]
                                + [head for head, _ in cols],
                                rows, ["pass" if rr[2] == "yes" else "unstable" for rr in rows]))
    return sec


def same_laws(ctrls: dict, L: int) -> list[tuple[str, str, str]]:
    """Pairs of controllers of one run whose state trajectories are identical, each with the
    reason computed from the run (their horizons H per tick)."""
    names = list(ctrls)
    out = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            xa, xb = (np.asarray(ctrls[n]["x"], dtype=float) for n in (a, b))
            if xa.shape != xb.shape or not np.array_equal(xa, xb):
                continue
            ha, hb = (np.asarray(ctrls[n].get("H", []), dtype=float).ravel() for n in (a, b))
            if ha.size and ha.shape == hb.shape and np.array_equal(ha, hb):
                lo, hi = int(ha.min()), int(ha.max())
                why = f"their horizon H was the same at every tick ({lo} .. {hi} samples)"
                if hi <= L:
                    why += (f": the horizon never exceeded L = {L} samples on this trace (the "
                            f"predicted RTTs stayed at or below the floor L)")
            else:
                why = "their inputs were identical at every tick"
            out.append((a, b, why))
    return out


def section_poles(gs: GainSet, check: CheckResult) -> Section:
    from ..lti.spectra import phi

    m = check.margins
    sec = Section("poles", "Closed-loop eigenvalues at the certified worst-case delay")
    ev = np.linalg.eigvals(phi(gs.Ad, gs.Bd, gs.F0, gs.F1, gs.G, m.d_M))
    title = f"Eigenvalues of Phi(d_M = {m.d_M}) (15) and of Ad"
    sec.figures.append(F.fig_poles("fig-poles", title, {
        f"Phi({m.d_M})": ev, "Ad (open loop)": np.linalg.eigvals(gs.Ad)}))
    sec.paragraphs.append(
        f"{{fig:fig-poles}} shows the eigenvalues of Phi(d) (15) at the constant delay d = "
        f"{dly(m.d_M, gs.h)} (computed here with lti.spectra.phi from the gain file), largest "
        f"modulus {np.abs(ev).max():.6f}, with those of the open-loop Ad.")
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
    predictor: dict | None = None,
) -> Report:
    """The report for ``gs``: sections in reading order (summary first); ``predictor``: the
    predictor stage's predictor.json (its section is added when given)."""
    from .predictor import section_predictor

    runs = list(runs or [])
    name = getattr(spec, "raw", {}).get("name") if spec is not None else None
    title = title or f"wncs margin report: {name or Path(gains_file or 'gains').stem}"
    sub = (f"gains {gains_file or '(in memory)'}; d in [{check.margins.d_m}, "
           f"{check.margins.d_M}] samples, h = {gs.h:g} s")
    sections = [
        section_summary(check, runs, spec, gs),
        section_plant(gs, spec),
        section_gains(gs, gains_file),
        section_certificate(gs, check),
        section_synthesis(gs),
        section_rho_phi(check, sweep, gs.h),
        section_dh_map(gs, check, sweep, map_delays),
        section_poles(gs, check),
        section_rtt(runs, gs),
        section_responses(runs, gs, spec),
    ] + ([section_predictor(predictor)] if predictor is not None else [])
    now = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    from .. import __version__

    verdict = "ALL MARGINS HOLD" if check.ok else ("FAILED: " + ", ".join(
        i.name for i in check.failed))
    block = [("spec", f"{spec.path}" if spec is not None else "(none found)"),
             ("spec SHA-256", spec.sha256 if spec is not None else "n/a"),
             ("gain file", gains_file or "(in memory)"),
             # the range the check judged (the file's d_M, or a requirement's or baseline's
             # above it): "certified" only when its certificate re-verified
             ("delay range of the idealised (14)",
              ("certified " if check.margins.certified else "NOT certified: ")
              + dly((check.margins.d_m, check.margins.d_M), gs.h)),
             ("sampling period h", f"{gs.h * 1e3:g} ms (from the gain file)"),
             ("tool version", f"wncs {__version__}"), ("date", f"{now} UTC")]
    return Report(title, sub, now, sections, meta={"tool_version": __version__,
                                                    "ok": check.ok},
                  title_block=block, verdict=verdict, ok=bool(check.ok))
