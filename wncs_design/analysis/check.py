"""Gain-regression checks: recompute the margins of a gain file and judge them.

``compute_margins`` recomputes, from the gains alone (never trusting the file's own claims):

- the delay certificate of (14), x[k+1] = Ad x[k] + Bd F0 x[k - d(k)], d(k) in [d_m, d_M], by
  :func:`wncs_design.lmi.analysis.analyze` (SDP, then the numpy re-verification of
  :mod:`wncs_design.lmi.verify`: only a verified certificate counts);
- rho(Phi(d)) of (15) for the constant loop delays d = d_m .. ``d_cap`` with
  :func:`wncs_design.lti.spectra.rho_phi`: rho at d_M, the largest rho over [d_m, d_M], and the
  largest D such that Phi(d) is Schur for every d in [d_m, D] (``max_stable_delay``).

``evaluate`` compares them with thresholds (the spec's ``requirements`` and command-line
overrides) and with a baseline's margins, giving one :class:`CheckItem` per margin;
``write_junit`` writes them as JUnit XML for CI. Delays are in samples and include the plant's
constant input delay L (d_m defaults to L).
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._util.hashing import sha256_file
from .._util.jsonio import jsonable
from ..errors import DataError, InputError
from ..formats.gainfile import GainSet, read_gains
from .items import CheckItem

DEFAULT_CRITERION = "wirtinger"
#: delays scanned for the constant-delay stability range (beyond d_M), samples
DEFAULT_D_CAP = 120
#: default tolerance on rho(Phi(d_M)) rising above the baseline's. rho is computed by LAPACK on
#: an (n + q + m d)-square matrix: rounding is ~1e-12; 1e-6 flags any real change of the gains
#: while staying far above the rounding of a recomputation of the same gains on another machine.
DEFAULT_RHO_TOL = 1e-6


@dataclass
class Margins:
    """Recomputed margins of one gain set (delays in samples, include L).

    certified: the numpy re-verification of the certificate for d(k) in [d_m, d_M] passed;
    cert_margin: smallest eigenvalue over the normalized LMI blocks (verify.Verification.margin);
    d_M_certified: largest verified d_M found by a search (None: no search ran);
    rho_dM: rho(Phi(d_M)) (15); rho_max: max over d in [d_m, d_M]; max_stable_delay: largest D
    with Phi(d) Schur for all d in [d_m, D] (d_m - 1 if Phi(d_m) is not, d_cap if all are);
    d, rho: the scanned curve rho(Phi(d)), d = 0 .. d_cap.
    """

    file: str | None
    sha256: str | None
    criterion: str
    d_m: int
    d_M: int
    certified: bool
    cert_margin: float
    certificate: dict
    rho_dM: float
    rho_max: float
    max_stable_delay: int
    d_cap: int
    d_M_certified: int | None = None
    search: dict = field(default_factory=dict)
    d: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    rho: np.ndarray = field(default_factory=lambda: np.zeros(0))
    h: float = 0.0  # sample period [s], for the delays in ms of the messages (0: unknown)

    def summary(self) -> dict[str, Any]:
        out = asdict(self)
        out["d"] = np.asarray(self.d).tolist()
        out["rho"] = np.asarray(self.rho).tolist()
        return out


# ----------------------------------------------------------------------------- computation
def _sha256(path: str | os.PathLike | None) -> str | None:
    if path is None or not Path(path).is_file():
        return None
    return sha256_file(path)


def gain_criterion(gs: GainSet, default: str = DEFAULT_CRITERION,
                   file: str | os.PathLike | None = None) -> str:
    """The LMI criterion the gain file was certified with (its certificate group), else default.
    A criterion this version does not know is a DataError naming ``file`` (exit 2)."""
    from ..lmi.criteria import CRITERIA

    c = (gs.certificate or {}).get("criterion")
    if not (isinstance(c, str) and c):
        return default
    if c not in CRITERIA:
        raise DataError(f"unknown criterion {c!r}; expected one of {', '.join(CRITERIA)}",
                        file=None if file is None else str(file), field="certificate.criterion")
    return c


def reverify_stored(gs: GainSet, d_M: int, criterion: str):
    """Re-verify, in numpy, the certificate stored in the gain file (its solver matrices, the
    balancing and block scales of :func:`wncs_design.lmi.certify.certificate_dict`) for the
    loop (14) of the gains as they are now, A = Ad, A_d = Bd F0, d(k) in [d_m, d_M].

    The same check as after an SDP solve (:func:`wncs_design.lmi.verify.verify_certificate`,
    with the stated margin, and the constant-delay necessary condition); nothing of the file's
    own verdict is trusted. Returns a verified Certificate, or None when the file has no
    matrices, they are for another criterion or range, or they fail the check (the caller then
    solves the SDP).
    """
    from ..lmi import analysis, scaling, verify

    c = gs.certificate or {}
    vals = c.get("values")
    if (not isinstance(vals, dict) or not vals or c.get("criterion") != criterion
            or int(c.get("d_m", -1)) != int(gs.d_m) or int(c.get("d_M", -1)) != int(d_M)):
        return None
    s = np.asarray(c.get("balancing_scales", []), dtype=float).ravel()
    if s.shape != (gs.n,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
        return None
    V = {k: np.asarray(v, dtype=float) for k, v in vals.items()}
    Az, Adz = scaling.to_balanced(gs.Ad, gs.Bd @ gs.F0, s)
    t = float(c.get("solver_margin_t", float("nan")))
    bs = c.get("block_scales")
    equil = bool((c.get("verification") or {}).get("equilibrated", isinstance(bs, dict)))
    try:
        if equil and isinstance(bs, dict):
            scales = {k: np.asarray(v, dtype=float) for k, v in bs.items()}
            ver = verify.verify_certificate(criterion, Az, Adz, int(gs.d_m), int(d_M), V,
                                            check_necessary=True, block_scales=scales)
        else:
            scales = None
            ver = verify.verify_certificate(criterion, Az, Adz, int(gs.d_m), int(d_M), V,
                                            check_necessary=True,
                                            shift=verify.default_shift(t, int(d_M)))
    except (ValueError, KeyError, IndexError, np.linalg.LinAlgError):
        return None  # matrices of the wrong shape: not a certificate of these gains
    if not ver.ok or not getattr(ver, "necessary_ok", True):
        return None
    att = [{"solver": "stored matrices", "status": "re-verified in numpy", "t": t,
            "verified": True, "margin": float(ver.margin)}]
    return analysis.Certificate(criterion, int(gs.d_m), int(d_M), True, t,
                                str(c.get("solver", "")) + " (stored)",
                                str(c.get("solver_status", "")), V, ver, att, s, scales)


def stored_certificate_row(gs: GainSet, file: str | os.PathLike | None = None) -> dict:
    """The idealised (14) figure of a gain file without a search: its stored certificate
    re-verified in numpy (:func:`reverify_stored`) for d(k) in [d_m, d_M] of the file.

    Returns a row as ``lmi.certify.certify_all`` gives (criterion, d_m, d_M, certified, margin)
    plus ``source`` = "stored" and ``reason``; d_M is None and certified False when the file has
    no certificate matrices or they do not verify for these gains (a changed F0, a tampered
    file). Milliseconds, where the maximal-d_M search takes seconds of SDPs.
    """
    crit = gain_criterion(gs, file=file)
    row: dict[str, Any] = {"criterion": crit, "d_m": int(gs.d_m), "d_M": None,
                           "certified": False, "margin": float("nan"), "source": "stored"}
    if gs.d_M <= gs.d_m:
        return {**row, "reason": NO_RANGE}
    if not (gs.certificate or {}).get("values"):
        return {**row, "reason": "the gain file stores no certificate matrices to re-verify"}
    cert = reverify_stored(gs, int(gs.d_M), crit)
    if cert is None:
        return {**row, "reason": f"the stored {crit} certificate for d in [{gs.d_m}, {gs.d_M}] "
                                 "does not verify for these gains"}
    return {**row, "d_M": int(gs.d_M), "certified": True, "margin": float(cert.margin),
            "reason": ""}


#: what ``wncs certify GAINS`` states of the idealised model (14) (:func:`idealised_rows`): the
#: file's stored certificate re-verified, a maximal-d_M search per criterion, or nothing
IDEALISED_MODES = ("stored", "search", "none")


def idealised_rows(gs: GainSet, mode: str, criteria: tuple[str, ...] = (),
                   file: str | os.PathLike | None = None) -> list[dict]:
    """The idealised (14) rows of a gain file (A = Ad, A_d = Bd F0, d_m of the file) for
    ``mode`` in IDEALISED_MODES: ``stored_certificate_row``, ``lmi.certify.certify_all`` over
    ``criteria`` (default: all), or none."""
    if mode == "stored":
        return [stored_certificate_row(gs, file=file)]
    if mode == "search":
        from ..lmi import certify as cert_mod
        from ..lmi.criteria import CRITERIA

        problem = cert_mod.DelayProblem(gs.Ad, gs.Bd @ gs.F0, int(gs.d_m), 200,
                                        None if file is None else str(file))
        return cert_mod.certify_all(problem, tuple(criteria) or CRITERIA)
    if mode == "none":
        return []
    raise ValueError(f"unknown mode {mode!r}; expected one of {IDEALISED_MODES}")


#: the certificate status of a gain set whose d_M is not above d_m (nothing to certify)
NO_RANGE = "no delay range certified (d_M = d_m: the gain file claims no interval [d_m, d_M])"


def certify(gs: GainSet, d_M: int | None = None, criterion: str | None = None,
            solvers: tuple[str, ...] | None = None, reuse: bool = False):
    """Certify a gain set's loop for every delay d(k) in [d_m, d_M] (LMI of (14)).

    The loop x[k+1] = Ad x[k] + Bd F0 x[k - d(k)] (A = Ad, A_d = Bd F0) is analyzed by
    ``wncs_design.lmi.analysis.analyze``: an SDP whose matrices are re-verified in numpy
    with a stated margin; only a verified answer is ``certified``.

    Parameters
    ----------
    gs : GainSet
        The gains (Ad (n, n), Bd (n, m), F0 (m, n), d_m).
    d_M : int, optional
        Largest loop delay [samples] to certify (default: ``gs.d_M``).
    criterion : str, optional
        ``"jensen"`` or ``"wirtinger"`` (``wncs_design.lmi.criteria.CRITERIA``; default: the
        gain file's certificate criterion, else wirtinger).
    solvers : tuple of str, optional
        SDP solvers tried in order until one verifies (default:
        ``lmi.solvers.DEFAULT_SOLVERS``: IPM, then CLARABEL, then SCS).
    reuse : bool
        First re-verify the matrices stored in the gain file (:func:`reverify_stored`, numpy
        only); solve the SDP only when that fails.

    Returns
    -------
    Certificate
        ``certified`` (numpy verification passed; False with status :data:`NO_RANGE` and no
        SDP when d_M <= d_m, e.g. nominal gains), ``margin``, the solver's matrices
        ``values`` (balanced coordinates) and the verification's details.
    """
    from ..lmi import analysis

    d_M = int(gs.d_M if d_M is None else d_M)
    criterion = criterion or gain_criterion(gs)
    if d_M <= int(gs.d_m):  # nominal gains: d_M = d_m, no interval for the LMI of (14)
        return analysis.Certificate(criterion, int(gs.d_m), d_M, False, float("nan"), "none",
                                    NO_RANGE, attempts=[{"solver": "none", "status": NO_RANGE}])
    if reuse and (stored := reverify_stored(gs, d_M, criterion)) is not None:
        return stored
    kw = {} if not solvers else {"solvers": tuple(solvers)}
    return analysis.analyze(gs.Ad, gs.Bd @ gs.F0, int(gs.d_m), d_M, criterion, **kw)


def rho_curve(gs: GainSet, d_cap: int) -> tuple[np.ndarray, np.ndarray]:
    """(d, rho(Phi(d))) for d = 0 .. d_cap (spectra.rho_phi, structured method)."""
    from ..lti.spectra import rho_phi

    d = np.arange(0, int(d_cap) + 1)
    rho = np.array([rho_phi(gs.Ad, gs.Bd, gs.F0, gs.F1, gs.G, int(k)) for k in d])
    return d, rho


def stable_to(m: Margins) -> str:
    """"constant-delay stability up to d = N", or, when N is the end of the computed rho curve
    (``d_cap``), that it holds to the cap and nothing beyond it was computed."""
    if m.max_stable_delay >= m.d_cap:
        return (f"constant-delay stability for every d to d = {m.d_cap}, the end of the computed "
                f"range (larger d not computed)")
    return f"constant-delay stability up to d = {m.max_stable_delay}"


def max_stable_prefix(d: np.ndarray, rho: np.ndarray, d_lo: int, limit: float = 1.0) -> int:
    """Largest D with rho < limit for every d in [d_lo, D] on the curve (d_lo - 1: none)."""
    best = int(d_lo) - 1
    for k, r in zip(d, rho, strict=True):
        if k < d_lo:
            continue
        if not (r < limit):
            break
        best = int(k)
    return best


def compute_margins(
    gs: GainSet,
    *,
    d_M: int | None = None,
    criterion: str | None = None,
    solvers: tuple[str, ...] | None = None,
    search: bool = False,
    d_cap: int | None = None,
    file: str | os.PathLike | None = None,
    reuse: bool = False,
) -> Margins:
    """Recompute the margins of ``gs`` (see the module docstring); d_M defaults to gs.d_M.

    search: when the certificate fails at d_M, look for the largest verified d_M below it
    (lmi.analysis.max_certified_dM, a bisection of SDPs: slower). reuse: re-verify the gain
    file's stored certificate matrices in numpy first (:func:`reverify_stored`), solve the SDP
    only when they do not verify.
    """
    from ..lmi import analysis

    d_M = int(gs.d_M if d_M is None else d_M)
    if d_M < gs.d_m:
        raise InputError(f"d_M = {d_M} is below d_m = {gs.d_m}")
    crit = criterion or gain_criterion(gs, file=file)
    cap = max(int(d_cap or DEFAULT_D_CAP), d_M + 1)
    d, rho = rho_curve(gs, cap)
    cert = certify(gs, d_M, crit, solvers, reuse=reuse)
    rng = (d >= gs.d_m) & (d <= d_M)
    m = Margins(
        file=None if file is None else str(file), sha256=_sha256(file), criterion=crit,
        d_m=int(gs.d_m), d_M=d_M, certified=bool(cert.certified),
        cert_margin=float(cert.margin), certificate=jsonable(cert.summary()),
        rho_dM=float(rho[d == d_M][0]), rho_max=float(rho[rng].max()),
        max_stable_delay=max_stable_prefix(d, rho, gs.d_m), d_cap=cap, d=d, rho=rho,
        h=float(gs.h),
    )
    if cert.certified:
        m.d_M_certified = d_M if search else None
    elif search and d_M > gs.d_m + 1:
        kw = {} if not solvers else {"solvers": tuple(solvers)}
        res = analysis.max_certified_dM(gs.Ad, gs.Bd @ gs.F0, int(gs.d_m), crit, d_cap=d_M - 1,
                                        start=d_M - 1, **kw)
        m.d_M_certified = res.d_M
        m.search = jsonable(res.summary())
    return m


# ----------------------------------------------------------------------------- judgement
@dataclass
class Thresholds:
    """What must hold: min_d_M (certified d_M at least this), max_rho (rho(Phi(d_M)) below it),
    stable_delays (lo, hi): Phi(d) Schur for every constant d in [lo, hi]; rho_tol: allowed rise
    of rho(Phi(d_M)) over the baseline's."""

    min_d_M: int | None = None
    max_rho: float = 1.0
    stable_delays: tuple[int, int] | None = None
    rho_tol: float = DEFAULT_RHO_TOL
    sources: dict = field(default_factory=dict)

    @classmethod
    def from_requirements(cls, req: dict | None, **overrides: Any) -> Thresholds:
        """From a spec's ``requirements`` dict, then non-None ``overrides`` (CLI options)."""
        req = dict(req or {})
        t = cls()
        src: dict[str, str] = {}
        for k in ("min_d_M", "max_rho", "stable_delays"):
            if k in req:
                setattr(t, k, req[k] if k != "stable_delays" else tuple(req[k]))
                src[k] = "spec"
        for k, v in overrides.items():
            if v is not None:
                setattr(t, k, v)
                src[k] = "option"
        t.sources = src
        return t


def required_d_M(gs: GainSet, thresholds: Thresholds, baseline: Margins | None) -> int:
    """The d_M the certificate must hold at: the largest of the file's own d_M, min_d_M and
    the baseline's d_M (losing any of them is a regression)."""
    cands = [int(gs.d_M)]
    if thresholds.min_d_M is not None:
        cands.append(int(thresholds.min_d_M))
    if baseline is not None:
        cands.append(int(baseline.d_M))
    return max(cands)


def evaluate(cur: Margins, thresholds: Thresholds, baseline: Margins | None = None
             ) -> list[CheckItem]:
    """Judge ``cur`` (computed at the required d_M) against thresholds and the baseline."""
    items: list[CheckItem] = []
    b = baseline
    ms = (f" samples ({cur.d_m * cur.h * 1e3:g}-{cur.d_M * cur.h * 1e3:g} ms)" if cur.h > 0
          else " samples")
    rng = f"d in [{cur.d_m}, {cur.d_M}]{ms} of the idealised model (14)"
    # 1. the certificate at the required d_M
    if cur.certified:
        msg = f"certified ({cur.criterion}) for {rng}, verified margin {cur.cert_margin:.3g}"
    elif cur.d_M <= cur.d_m:
        msg = (f"no delay range certified: d_M = d_m = {cur.d_m} (the gains claim no interval "
               f"[d_m, d_M] of the idealised model (14); nominal gains? run wncs synth-lmi)")
    else:
        msg = (f"NOT certified ({cur.criterion}) for {rng}: the numpy verification fails "
               f"(margin {cur.cert_margin:.3g})")
        if cur.d_M_certified is not None:
            msg += f"; largest certified d_M is now {cur.d_M_certified}"
        elif cur.search:
            msg += "; no d_M > d_m is certified"
    why = []
    if thresholds.min_d_M is not None:
        why.append(f"min_d_M = {thresholds.min_d_M}")
    if b is not None:
        why.append(f"baseline d_M = {b.d_M}" + ("" if b.certified else " (baseline itself "
                                                                       "not certified)"))
    if why:
        msg += " (required: " + ", ".join(why) + ")"
    items.append(CheckItem("d_M", cur.certified,
                           cur.d_M if cur.certified else cur.d_M_certified, limit=cur.d_M,
                           baseline=None if b is None else b.d_M, message=msg))
    # 2. rho(Phi(d_M)) below max_rho
    ok = cur.rho_dM < thresholds.max_rho
    items.append(CheckItem(
        "rho(Phi(d_M))", ok, cur.rho_dM, limit=thresholds.max_rho,
        baseline=None if b is None else b.rho_dM,
        message=f"rho(Phi({cur.d_M})) = {cur.rho_dM:.6f} "
                f"{'<' if ok else '>='} max_rho = {thresholds.max_rho:g}"))
    # 3. constant-delay stability range
    lo, hi = thresholds.stable_delays or (cur.d_m, cur.d_M)
    if hi > cur.d_cap:
        raise InputError(f"stable_delays upper end {hi} exceeds the scanned range d <= {cur.d_cap}"
                         " (raise --d-cap)")
    sel = (cur.d >= lo) & (cur.d <= hi)
    bad = [int(k) for k in cur.d[sel][~(cur.rho[sel] < thresholds.max_rho)]]
    items.append(CheckItem(
        "stable_delays", not bad, cur.max_stable_delay, limit=[int(lo), int(hi)],
        baseline=None if b is None else b.max_stable_delay,
        message=(f"Phi(d) Schur for every d in [{lo}, {hi}] (" + stable_to(cur) + ")" if not bad else
                 f"Phi(d) not Schur at d = {format_ranges(bad)} within [{lo}, {hi}] (largest rho "
                 f"{float(cur.rho[sel].max()):.6f})")))
    if b is not None:
        # 4. rho(Phi(d_M)) must not rise over the baseline's at the same d_M
        if b.d_M == cur.d_M:
            rise = cur.rho_dM - b.rho_dM
            ok = rise <= thresholds.rho_tol
            items.append(CheckItem(
                "rho(Phi(d_M)) vs baseline", ok, cur.rho_dM, limit=b.rho_dM + thresholds.rho_tol,
                baseline=b.rho_dM, kind="baseline",
                message=f"rho(Phi({cur.d_M})) {b.rho_dM:.6f} -> {cur.rho_dM:.6f} "
                        f"({rise:+.2e}; tolerance {thresholds.rho_tol:g})"))
        # 5. the constant-delay stability range must not shrink
        ok = cur.max_stable_delay >= min(b.max_stable_delay, cur.d_cap)
        items.append(CheckItem(
            "max_stable_delay vs baseline", ok, cur.max_stable_delay,
            limit=b.max_stable_delay, baseline=b.max_stable_delay, kind="baseline",
            message=f"largest d with Phi Schur on [{cur.d_m}, d]: {b.max_stable_delay} -> "
                    f"{cur.max_stable_delay}"))
        # 6. informational: certificate margin
        items.append(CheckItem(
            "certificate margin", True, cur.cert_margin, baseline=b.cert_margin, kind="info",
            message=f"verified LMI margin {b.cert_margin:.3g} -> {cur.cert_margin:.3g} "
                    "(normalized; informational)"))
    return items


def format_ranges(ks: list[int]) -> str:
    """Ascending integers (delays [samples]) as runs, the notation of the check's messages:
    [3, 4, 5, 9] -> '3..5, 9'."""
    out, start, prev = [], None, None
    for k in ks:
        if start is None:
            start = prev = k
        elif k == prev + 1:
            prev = k
        else:
            out.append(f"{start}..{prev}" if prev != start else f"{start}")
            start = prev = k
    if start is not None:
        out.append(f"{start}..{prev}" if prev != start else f"{start}")
    return ", ".join(out)


@dataclass
class CheckResult:
    """Everything ``wncs check`` reports."""

    ok: bool
    items: list[CheckItem]
    margins: Margins
    baseline: Margins | None
    thresholds: Thresholds
    wall_s: float = 0.0

    @property
    def failed(self) -> list[CheckItem]:
        return [i for i in self.items if not i.ok]

    def as_dict(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "failed": [i.name for i in self.failed],
            "checks": [i.as_dict() for i in self.items],
            "margins": _drop_curve(self.margins.summary()),
            "baseline": None if self.baseline is None else _drop_curve(self.baseline.summary()),
            "thresholds": asdict(self.thresholds),
            "wall_s": self.wall_s,
        }


def _drop_curve(d: dict) -> dict:
    return {k: v for k, v in d.items() if k not in ("d", "rho")}


def run_check(
    gains: str | os.PathLike | GainSet,
    *,
    baseline: str | os.PathLike | GainSet | Margins | None = None,
    requirements: dict | None = None,
    min_d_M: int | None = None,
    max_rho: float | None = None,
    rho_tol: float | None = None,
    stable_delays: tuple[int, int] | None = None,
    criterion: str | None = None,
    solvers: tuple[str, ...] | None = None,
    search: bool = False,
    d_cap: int | None = None,
    reuse: bool = False,
    deployed_law: str | None = None,
) -> CheckResult:
    """Recompute the margins of a gain set (and of a baseline) and judge them (``wncs check``).

    The certificate of (14) is checked at the required d_M (``required_d_M``), rho(Phi(d)) of
    (15) on d = 0 .. d_cap. The baseline's margins are recomputed at its own d_M (a baseline
    file identical to ``gains`` is not recomputed twice).

    Parameters
    ----------
    gains : str, PathLike or GainSet
        A gain file or a GainSet.
    baseline : str, PathLike, GainSet or Margins, optional
        Gains whose margins must not be lost (or their already computed :class:`Margins`).
    requirements : dict, optional
        A spec's ``requirements`` (min_d_M, max_rho, stable_delays).
    min_d_M : int, optional
        Certified d_M at least this [samples] (overrides the requirements).
    max_rho : float, optional
        rho(Phi(d_M)) below this (default 1).
    rho_tol : float, optional
        Allowed rise of rho(Phi(d_M)) over the baseline's.
    stable_delays : (int, int), optional
        Phi(d) Schur for every constant d in [lo, hi] [samples].
    criterion : str, optional
        LMI criterion (default: the gain file's).
    solvers : tuple of str, optional
        SDP solvers, in order.
    search : bool
        When the certificate fails at d_M, find the largest verified d_M below it (slower).
    d_cap : int, optional
        Largest delay of the rho(Phi(d)) curve [samples].
    reuse : bool
        Re-verify the gain file's stored certificate matrices in numpy before solving the SDP
        (:func:`reverify_stored`; the baseline is always solved).
    deployed_law : str, optional
        The spec's ``deployment.law``: the running-loop items (``loop_check.loop_items``).

    Returns
    -------
    CheckResult
        ``ok``, the items (each margin with its threshold and pass/fail), the margins of the
        gains and of the baseline.
    """
    import time

    t0 = time.perf_counter()
    th = Thresholds.from_requirements(requirements, min_d_M=min_d_M, max_rho=max_rho,
                                      rho_tol=rho_tol, stable_delays=stable_delays)
    gs, gfile = _load(gains)
    bm = baseline if isinstance(baseline, Margins) else None
    bs = None
    if baseline is not None and bm is None:
        bs, bfile = _load(baseline)
        if bs.Ad.shape != gs.Ad.shape or bs.Bd.shape != gs.Bd.shape:
            raise InputError(f"baseline {bfile or ''} has another plant size ({bs.Ad.shape}, "
                             f"{bs.Bd.shape}) than the gains ({gs.Ad.shape}, {gs.Bd.shape})")
        crit_b = criterion or gain_criterion(bs, gain_criterion(gs, file=gfile), bfile)
        bm = compute_margins(bs, criterion=crit_b, solvers=solvers, d_cap=d_cap, file=bfile)
    crit = criterion or gain_criterion(gs, bm.criterion if bm else DEFAULT_CRITERION, gfile)
    D = required_d_M(gs, th, bm)
    cap = max(int(d_cap or DEFAULT_D_CAP), (th.stable_delays or (0, 0))[1])
    same = (bm is not None and gfile is not None and bm.sha256 == _sha256(gfile)
            and bm.d_M == D and bm.criterion == crit)
    cur = bm if same else compute_margins(gs, d_M=D, criterion=crit, solvers=solvers,
                                          search=search, d_cap=cap, file=gfile, reuse=reuse)
    from .loop_check import loop_items

    items = evaluate(cur, th, bm) + loop_items(gs, bs, deployed_law)
    return CheckResult(all(i.ok for i in items), items, cur, bm, th,
                       wall_s=time.perf_counter() - t0)


def _load(src: str | os.PathLike | GainSet) -> tuple[GainSet, str | None]:
    if isinstance(src, GainSet):
        return src, None
    return read_gains(src), str(src)


# ----------------------------------------------------------------------------- output
from .check_output import format_table, junit_xml, write_junit  # noqa: E402,F401 - the API
