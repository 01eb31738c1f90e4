"""The certified region of the loop the runtime runs, in the network's terms (per-link RTT bands).

For a gain file and a law, ``lti.loop.loop_model`` gives the running loop with one delay channel
per measured node, the command and the filter's modeled input; ``lti.loop.channel_bands`` maps
per-link round trips q_i in [rtt_min_i, rtt_max_i] samples (eq. (2), the simulator's split
rules: link 1 d_ca = floor(q1/2), d_sc1 = q1 - d_ca; link 2 uplink d_sc2 = q2) to each channel's
delay band, and ``multidelay.analyze`` certifies every delay sequence inside the bands (the
channels treated as independent, which contains every sequence the network can produce, no
loss). The region reported: the largest square box rtt1, rtt2 in [rtt_min, R] (bisection, upper
end from the necessary constant-delay condition at the box's corners), then for a few R2 the
largest R1 with rtt2 <= R2 (the trade-off curve: one search per R2 upward from the square
box's R (R + 1, R + 2, R + 4, ... then bisection), run on the executor;
each point numpy-verified when computed, or covered by the square box's certificate or a larger
R2's; only the box's matrices are stored).
Each box's matrices come from the one-block robust SDP (``multidelay.robust_blocks``; with
``exact_edge`` the vertex SDP is also tried on the next square box) and are verified on the
2^J vertex blocks, as stored.

Laws: A is modeled as it runs. T (timestamped, fixed lags, ``runtime.lawt``) makes the running
loop one LTI system for every delay sequence within its lags; its certificate is a Lyapunov
matrix (``lmi.law_t``) and its box follows from the lags (``runtime.lawt.box_for_lags``).
B and C choose their horizon from the predictors every tick;
the model covers a FIXED horizon only, so their running loop is reported "not certified" (with
the reason); D's timestamp-fusing estimator has no model here: "not certified". ``wncs
certify`` adds, for each law not certified, the falsifier's worst case in a stated band
(``sim.falsify.worst_case``).

What the numbers mean at run time: ``rtt_min_samples`` / ``rtt_max_samples`` bound the round
trip q_i of every packet pair on link i (eq. (2), the trace's and the simulator's quantity).
The Controller's own echo age rtt_i[k] = k - ts_newest_i (eq. (3)) is q_i + 1 on a steady link
in the simulator's tick order (a command or poll is taken by the node at the end of its arrival
tick and echoed with the next sample), so a monitor compares rtt_i[k] - 1 with the box. The
certificate itself is about the channel ages stored in ``channel_bands`` (in the order of
``lti.loop`` channels y0, y1, u_plant, u_filter): the sensor-to-controller age of node i's held
sample (k - Arrival.sample, visible at the controller), the command's age at the actuator and
the filter's modeled input delay L + floor(rtt_1 / 2).

The gain file's ``running_loop/<law>`` entry (``certificate_entry``) holds what ``verify_entry``
needs to re-check it in numpy with no solver: the criterion, rtt bands, channel bands, the
balancing scales, the block scalings and the LKF matrices (scaled coordinates).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._util.executor import map_tasks
from ..lti import loop
from ..runtime import lawt as rt_lawt
from . import law_t
from . import multidelay as md

LAWS = ("A", "B", "C", "D", "T")
NOT_MODELED = {
    "B": "horizon chosen by the predictor every tick; the running-loop model covers a fixed "
         "horizon only",
    "C": "horizon chosen by the predictors every tick; the running-loop model covers a fixed "
         "horizon only",
    "D": "the timestamp-fusing estimator of law D has no running-loop model",
}


@dataclass
class Region:
    """Certified region of one law's running loop (samples; h [s] for ms)."""

    law: str
    certified: bool
    rtt_min: list[int]
    box: list[int] | None = None            # [R1, R2]: rtt_i in [rtt_min_i, R_i]
    certificate: md.MultiCertificate | None = None
    tradeoff: list[tuple[int, int]] = field(default_factory=list)  # (R2, largest R1)
    necessary_limit: int | None = None     # first square R whose corners are unstable, - 1
    tried: dict[str, bool] = field(default_factory=dict)
    criterion: str = md.DEFAULT_CRITERION
    reason: str = ""
    split2: str = "uplink"
    channel_names: list[str] = field(default_factory=list)
    t_certificate: law_t.LawTCertificate | None = None   # law T only
    input_margin: law_t.InputMargin | None = None        # law T only: robustness at the plant input


def system_for(gains, law: str, rtt_lo, rtt_hi, split2: str = "uplink"):
    """(LoopModel with bands, MultiDelaySystem) for per-link round trips in [rtt_lo, rtt_hi]."""
    m = loop.loop_model(gains, law)
    m = m.with_bands(loop.channel_bands(m, rtt_lo, rtt_hi, split2))
    return m, md.from_loop(m)


def certify_box(gains, law: str, rtt_lo, rtt_hi, criterion: str = md.DEFAULT_CRITERION,
                split2: str = "uplink", mode: str = "robust+exact") -> md.MultiCertificate:
    """Certificate (numpy-verified or not) for round trips in the box [rtt_lo, rtt_hi]
    (``mode``: which SDP finds the matrices, ``multidelay.MODES``)."""
    _, sys = system_for(gains, law, rtt_lo, rtt_hi, split2)
    return md.analyze(sys, criterion, mode=mode)


def _bisect(test, lo: int, hi: int) -> int:
    """Largest R in (lo, hi) with test(R), assuming test monotone (true up to some R); lo if
    none (lo: known to pass or the sentinel "none", hi: known to fail)."""
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if test(mid):
            lo = mid
        else:
            hi = mid
    return lo


def _gallop(test, lo: int, hi: int) -> int:
    """Largest R in (lo, hi) with test(R) (monotone), lo if none: lo + 1, lo + 2, lo + 4, ...
    up to the first failure, then bisection. Fewer failing tests than a bisection of the whole
    bracket when the answer is near lo (a failing SDP costs about twice a certified one)."""
    step = 1
    while lo + step < hi:
        if not test(lo + step):
            hi = lo + step
            break
        lo, step = lo + step, 2 * step
    return _bisect(test, lo, hi)


def law_t_region(gains, lags: tuple[int, int] | None = None, split2: str = "uplink",
                 input_margin: law_t.InputMargin | None = None) -> Region:
    """Law T: the box its lags cover (``runtime.lawt.box_for_lags``), certified by
    ``lmi.law_t.certify`` (rho(A_T) < 1 and a numpy-verified Lyapunov matrix), with the loop's
    certified robustness at the plant input (``lmi.law_t.input_margin``) when it is certified;
    ``input_margin``: one already certified for these gains at these lags (the kalman stage's
    choice), used instead of certifying it again."""
    c = law_t.certify(gains, lags)
    box = list(rt_lawt.box_for_lags(c.lags[0], c.lags[1], split2))
    im = None
    if c.ok:
        im = (input_margin if input_margin is not None and input_margin.lags == c.lags
              else law_t.input_margin(gains, c.lags))
    return Region("T", bool(c.ok), [0, 0], box=box if c.ok else None, tradeoff=[(box[1], box[0])],
                  criterion="lyapunov", reason="" if c.ok else c.message, split2=split2,
                  t_certificate=c, input_margin=im)


def certified_region(gains, law: str = "A", *, rtt_min: int = 1, r_cap: int = 60,
                     criterion: str = md.DEFAULT_CRITERION, tradeoff_points: int = 2,
                     split2: str = "uplink", lags: tuple[int, int] | None = None,
                     mode: str = "robust", exact_edge: bool = False,
                     workers: int | None = None, scheduler: str | None = None) -> Region:
    """Maximal certified square box, then the trade-off curve (module docstring); law T:
    ``law_t_region`` for ``lags``.

    mode : the SDP of each box tried (``multidelay.MODES``; "robust": one block per box, the
    fast default). exact_edge : then also the vertex SDP (2^J blocks, slow) at the next square
    box(es) while it certifies them (the robust form can only certify less).
    workers, scheduler : the trade-off points are independent searches, run on the executor
    (``_util.executor.map_tasks``: a local process pool of ``workers``, default the CPUs, or the
    Dask ``scheduler``); the boxes tried, hence the result, do not depend on either."""
    law = law.upper()
    if law == "T":
        return law_t_region(gains, lags, split2)
    lo = [int(rtt_min), int(rtt_min)]
    if law not in loop.MODELED_LAWS or law in NOT_MODELED:
        return Region(law, False, lo, criterion=criterion, reason=NOT_MODELED.get(law, "?"),
                      split2=split2)
    certs: dict[tuple[int, int], md.MultiCertificate] = {}
    reg = Region(law, False, lo, criterion=criterion, split2=split2)

    def corners_ok(R1: int, R2: int) -> bool:
        return md.vertex_radius(system_for(gains, law, lo, [R1, R2], split2)[1]) < 1.0

    def test(R1: int, R2: int) -> bool:
        if (R1, R2) in certs:
            return certs[(R1, R2)].certified
        c = certify_box(gains, law, lo, [R1, R2], criterion, split2, mode)
        certs[(R1, R2)] = c
        reg.tried[f"{R1},{R2}"] = bool(c.certified)
        return c.certified

    # necessary condition (cheap): the first square box whose constant-delay corners diverge
    nec = r_cap + 1
    for R in range(rtt_min, r_cap + 1):
        if not corners_ok(R, R):
            nec = R
            break
    reg.necessary_limit = nec - 1
    R = _bisect(lambda r: test(r, r), rtt_min - 1, nec)
    while exact_edge and mode != "exact" and R + 1 < nec:
        c = certify_box(gains, law, lo, [R + 1, R + 1], criterion, split2, "exact")
        reg.tried[f"{R + 1},{R + 1} (exact)"] = bool(c.certified)
        if not c.certified:
            break
        R += 1
        certs[(R, R)] = c
    if R < rtt_min:
        reg.reason = "no box certified"
        return reg
    reg.certified, reg.box, reg.certificate = True, [R, R], certs[(R, R)]
    reg.channel_names = [d.name for d in system_for(gains, law, lo, [R, R], split2)[1].delays]
    # trade-off: for R2 below the square R, the largest R1 (>= R: the square box holds [R, R2]),
    # below the first R1 whose corners diverge; one upward search per R2, on the executor
    pts = sorted({max(rtt_min, R - k * max(1, (R - rtt_min) // max(tradeoff_points, 1)))
                  for k in range(1, tradeoff_points + 1)} - {R})
    jobs = []
    for R2 in pts:
        top = nec
        while top <= r_cap and corners_ok(top, R2):
            top += 1
        jobs.append((gains, law, lo, R, R2, top, criterion, split2, mode))
    points = map_tasks(_tradeoff_point, jobs, workers=workers, scheduler=scheduler)
    best = R   # a box [R1, R2'] certified holds every R2 <= R2': R1 of a smaller R2 is at least it
    for R2, R1, tried in sorted(points, reverse=True):
        reg.tried.update(tried)
        best = max(best, R1)
        reg.tradeoff.append((R2, int(best)))
    reg.tradeoff.append((R, R))
    reg.tradeoff.sort()
    return reg


def _tradeoff_point(job) -> tuple[int, int, dict[str, bool]]:
    """(R2, the largest certified R1 in [R, top), the boxes tried) of one trade-off point
    (an executor task: module level, its arguments picklable)."""
    gains, law, lo, R, R2, top, criterion, split2, mode = job
    tried: dict[str, bool] = {}

    def test(R1: int) -> bool:
        ok = bool(certify_box(gains, law, lo, [R1, R2], criterion, split2, mode).certified)
        tried[f"{R1},{R2}"] = ok
        return ok

    return R2, _gallop(test, R, top), tried


# ----------------------------------------------------------------------------- gain file


def certificate_entry(reg: Region, h: float) -> dict:
    """The gain file's ``running_loop/<law>`` dict for a Region (numpy-verified matrices)."""
    out: dict = {"law": reg.law, "certified": bool(reg.certified), "criterion": reg.criterion,
                 "split2": reg.split2, "model": "lti.loop (runtime Controller, Kalman (16))",
                 "rtt_min_samples": np.asarray(reg.rtt_min, dtype=np.int64)}
    if reg.t_certificate is not None:
        return _law_t_entry(out, reg, h)
    if not reg.certified or reg.certificate is None:
        out["rtt_max_samples"] = np.asarray([-1, -1], dtype=np.int64)
        out["reason"] = reg.reason or "not certified"
        return out
    c = reg.certificate
    out["rtt_max_samples"] = np.asarray(reg.box, dtype=np.int64)
    out["rtt_max_ms"] = [float(b * h * 1000.0) for b in reg.box]
    out["margin"] = float(c.margin)
    out["min_slack"] = float(c.min_slack)
    out["vertex_max_radius"] = float(c.vertex_max_radius)
    out["solver_status"] = c.status
    out["tradeoff_rtt2_samples"] = np.asarray([p[0] for p in reg.tradeoff], dtype=np.int64)
    out["tradeoff_rtt1_samples"] = np.asarray([p[1] for p in reg.tradeoff], dtype=np.int64)
    out["necessary_limit_samples"] = int(reg.necessary_limit or -1)
    out["channel_bands"] = {f"{i}": np.asarray(b, dtype=np.int64) for i, b in enumerate(c.bands)}
    out["channel_names"] = list(reg.channel_names)
    out["sz"] = np.asarray(c.sz, float)
    out["sv"] = {str(i): np.asarray(s, float) for i, s in enumerate(c.sv)}
    out["matrices"] = {k: np.asarray(v, float) for k, v in c.values.items()}
    out["block_scales"] = {k: np.asarray(v, float) for k, v in c.block_scales.items()}
    return out


def _law_t_entry(out: dict, reg: Region, h: float) -> dict:
    c = reg.t_certificate
    out["model"] = "lti.loop.law_t_model (runtime Controller, law T, Kalman (16))"
    out["lag_actuator_samples"], out["lag_sensor_samples"] = int(c.lags[0]), int(c.lags[1])
    out["spectral_radius"] = float(c.rho)
    out["separation_error"] = float(c.separation_error)
    box = reg.box or [-1, -1]
    out["rtt_max_samples"] = np.asarray(box, dtype=np.int64)
    if not reg.certified or c.P is None:
        out["reason"] = reg.reason or "not certified"
        return out
    out["rtt_max_ms"] = [float(b * h * 1000.0) for b in box]
    out["margin"] = float(c.margin)
    out["margin_required"] = float(c.required)
    out["lyapunov_steps"] = int(c.steps)
    out["tradeoff_rtt2_samples"] = np.asarray([box[1]], dtype=np.int64)
    out["tradeoff_rtt1_samples"] = np.asarray([box[0]], dtype=np.int64)
    out["sz"] = np.asarray(c.sz, float)
    out["matrices"] = {"P": np.asarray(c.P, float)}
    im = reg.input_margin
    if im is not None and im.ok:       # robustness at the plant input (lmi.law_t.input_margin)
        out["input_margin"] = float(im.margin)
        out["input_hinf_bound"] = float(im.gamma)
        out["input_hinf_peak"] = float(im.gamma_peak)
        out["input_peak_rad_per_sample"] = float(im.theta_peak)
        out["input_lift_steps"] = int(im.steps)
        out["input_sz"] = np.asarray(im.sz, float)
        out["matrices"]["P_input"] = np.asarray(im.P, float)
    return out


@dataclass
class EntryCheck:
    """ok: the stored entry re-verified; input_margin: law T's re-verified robustness at the
    plant input r (None when the entry stores none)."""

    law: str
    ok: bool
    margin: float = float("nan")
    message: str = ""
    input_margin: float | None = None


def verify_entry(gains, law: str, entry: dict) -> EntryCheck:
    """Re-check a stored ``running_loop/<law>`` entry in numpy (no solver): rebuild the running
    loop from the gain file, the channel bands from the stored RTT box, and every LMI block from
    the stored matrices. A stored "certified" that does not re-check is reported as failing."""
    law = law.upper()
    if not entry.get("certified"):
        return EntryCheck(law, False, message="stored as not certified: "
                          + str(entry.get("reason", "")))
    if law == "T":
        return _verify_t(gains, entry)
    try:
        lo = [int(v) for v in np.asarray(entry["rtt_min_samples"]).ravel()]
        hi = [int(v) for v in np.asarray(entry["rtt_max_samples"]).ravel()]
        crit = str(entry["criterion"])
        _, sys = system_for(gains, law, lo, hi, str(entry.get("split2", "uplink")))
        stored = [tuple(int(x) for x in np.asarray(entry["channel_bands"][str(i)]).ravel())
                  for i in range(len(sys.delays))]
        if stored != [(d.lo, d.hi) for d in sys.delays]:
            return EntryCheck(law, False, message=f"channel bands {stored} do not follow from "
                              "the stored RTT box and this gain file")
        sv = [np.asarray(entry["sv"][str(i)], float).ravel() for i in range(len(sys.delays))]
        c = md.verify_multidelay(crit, sys, entry["matrices"], entry.get("block_scales", {}),
                                 np.asarray(entry["sz"], float), sv)
    except (KeyError, TypeError, ValueError) as e:
        return EntryCheck(law, False, message=f"incomplete entry ({e})")
    return EntryCheck(law, bool(c.certified), float(c.margin), c.message)


def _verify_t(gains, entry: dict) -> EntryCheck:
    try:
        lags = (int(entry["lag_actuator_samples"]), int(entry["lag_sensor_samples"]))
        box = [int(v) for v in np.asarray(entry["rtt_max_samples"]).ravel()]
        want = list(rt_lawt.box_for_lags(*lags, str(entry.get("split2", "uplink"))))
        if box != want:
            return EntryCheck("T", False, message=f"RTT box {box} does not follow from the lags "
                              f"{lags} (expected {want})")
        ok, margin, msg = law_t.verify(gains, lags, entry["matrices"]["P"], entry["sz"],
                                       int(entry["lyapunov_steps"]))
        if not ok or "input_margin" not in entry:
            return EntryCheck("T", ok, margin, msg)
        gamma = float(entry["input_hinf_bound"])
        if float(entry["input_margin"]) != 1.0 / gamma:
            return EntryCheck("T", False, margin, f"stored input margin {entry['input_margin']} "
                              f"is not 1 / the stored bound {gamma}")
        ok_u, _, msg_u = law_t.verify_input_margin(gains, lags, gamma,
                                                   entry["matrices"]["P_input"],
                                                   entry["input_sz"], int(entry["input_lift_steps"]))
    except (KeyError, TypeError, ValueError) as e:
        return EntryCheck("T", False, message=f"incomplete entry ({e})")
    if not ok_u:
        return EntryCheck("T", False, margin, f"input margin: {msg_u}")
    return EntryCheck("T", True, margin, f"{msg}; input margin: {msg_u}", 1.0 / gamma)
