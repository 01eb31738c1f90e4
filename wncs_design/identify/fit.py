"""Identification of the joint model (31): theta'' + a1 theta' + a2 theta = b1 u(t - L).

Method (Section V-B says a1, a2, b1 "were identified experimentally using the input and output
sequences"; this module is one way to do that):

1. ARX initialization: linear least squares on the sampled model
   theta[k] = -c1 theta[k-1] - c2 theta[k-2] + n1 u[k-1-L] + n2 u[k-2-L], refined by
   Steiglitz-McBride iterations (output noise biases plain ARX), mapped back to (a1, a2) through
   the discrete poles (s = ln z / h) and to b1 (and the initial states) by a linear fit with
   (a1, a2) fixed; the spec's values and, last, a coarse (omega_n, zeta) grid are other starts.
2. Output-error fit of the *sampled continuous* model: the exact ZOH discretization (5) of
   A = [[0, 1], [-a2, -a1]], B = [0, b1]^T with the input delayed by L samples is simulated from a
   free initial state per experiment and the sum of squared output errors is minimized, with
   casadi + IPOPT (symbolic ZOH by scaling-and-squaring of the augmented exponential) or with
   scipy.optimize.least_squares (the fallback, and an independent second method).
   With --estimate-delay every integer L in 0..max_delay is scored on a common set of samples
   and the output-error minimum wins.
3. Standard errors from the output-error Jacobian, cov = s^2 (J^T J)^-1, s^2 = RSS / (N - n_p);
   held-out NRMSE (%), residual whiteness (autocorrelation bounds + Ljung-Box) and the input /
   residual cross-correlation; excitation check by the condition number of the normalized
   sensitivity matrix.

Units: h [s], L [samples], a1 [1/s], a2 [1/s^2], b1 [1/s^2], u and theta [rad].
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy import special

from ..errors import DataError, SolverError
from ..formats.iolog import Experiment
from .arx import _grid_init, arx_fit
from .joint import PARAMS, _fit_b1_x0, _oe_residual, _segments, _sim, expm_squarings, joint_zoh

#: Limit on the condition number of the column-normalized sensitivity matrix dtheta/dln(p) of
#: (a1, a2, b1), initial states projected out. Measured at 0.5 % noise: PRBS / chirp / random
#: steps give 3-60, a single step 230 (relative standard errors 0.8 %), a steady-state single
#: sine 1.5e4 (relative standard errors ~180 %: one frequency fixes only gain and phase).
COND_LIMIT = 1e3

#: Fewest samples (per log, estimation part) to fit 3 parameters + 2 initial states sensibly.
MIN_SAMPLES = 50


# --------------------------------------------------------------------------------------------
# output-error fit: casadi + IPOPT, and scipy least_squares
# --------------------------------------------------------------------------------------------


def casadi_expm(M, order: int = 12, squarings: int = 4):
    """exp(M) of a small (n, n) casadi matrix by scaling-and-squaring a Taylor series of ``order``
    terms and ``squarings`` squarings (smooth in M: the symbolic ZOH (5) of the casadi fit).

    With ||M|| <= ~3 (a2 h ~ 2 for the paper) the truncation error is far below 1e-15.
    """
    import casadi as ca

    n = M.shape[0]
    Ms = M / (2.0 ** squarings)
    E = ca.DM.eye(n)
    term = ca.DM.eye(n)
    for k in range(1, order + 1):
        term = ca.mtimes(term, Ms) / k
        E = E + term
    for _ in range(squarings):
        E = ca.mtimes(E, E)
    return E



def _oe_casadi(p0: np.ndarray, x00: np.ndarray, segs, h: float, tol: float,
               block: int = 100) -> dict:
    """Output-error fit with casadi + IPOPT (single shooting, Gauss-Newton Hessian).

    (a1, a2, b1) = p0 * w and x0_i = xsc * s_i are the variables (scaled to O(1)). The exact ZOH
    (Ad, Bd) is a symbolic function of w; the recursion x[j+1] = Ad x[j] + Bd v[j] is an SX block
    of ``block`` samples chained by mapaccum (fast to build and to evaluate). The objective is
    sum_j (y[j] - x[j][0])^2 / (N ysc^2); IPOPT gets the exact gradient and the Gauss-Newton
    Hessian 2 J^T J of the residual Jacobian J (forward mode), the standard choice for
    least-squares fits (same minimizer, no second derivatives through the recursion).
    """
    import casadi as ca

    n_exp = len(segs)
    ysc = max(float(np.std(np.concatenate([y for _, y in segs]))), 1e-12)
    xsc = np.array([ysc, ysc / h * 0.1])
    w = ca.MX.sym("w", 3)
    s = ca.MX.sym("s", 2 * n_exp)
    p = ca.DM(p0) * w
    M = ca.MX.zeros(3, 3)
    M[0, 1] = 1.0
    M[1, 0] = -p[1]
    M[1, 1] = -p[0]
    M[1, 2] = p[2]
    E = casadi_expm(M * h, squarings=expm_squarings(p0, h))
    Ad, Bd = E[:2, :2], E[:2, 2]

    B = block
    xk = ca.SX.sym("x", 2)
    vb = ca.SX.sym("v", B)
    yb = ca.SX.sym("y", B)
    wb = ca.SX.sym("wt", B)
    ad = ca.SX.sym("ad", 2, 2)
    bd = ca.SX.sym("bd", 2)
    x = xk
    res = []
    for j in range(B):
        res.append(wb[j] * (yb[j] - x[0]))
        x = ca.mtimes(ad, x) + bd * vb[j]
    blk = ca.Function("blk", [xk, vb, yb, wb, ad, bd], [x, ca.vertcat(*res)])

    n_tot = sum(y.size for _, y in segs)
    rs = []
    for i, (v, y) in enumerate(segs):
        n = y.size
        nb = -(-n // B)
        pad = nb * B - n
        vp = np.concatenate([v[:n], np.zeros(pad)]).reshape(nb, B).T
        yp = np.concatenate([y, np.zeros(pad)]).reshape(nb, B).T
        wp = np.concatenate([np.ones(n), np.zeros(pad)]).reshape(nb, B).T
        acc = blk.mapaccum(f"acc{i}", nb, [0], [0])
        _, R = acc(ca.DM(xsc) * s[2 * i: 2 * i + 2], ca.DM(vp), ca.DM(yp), ca.DM(wp), Ad, Bd)
        rs.append(ca.vec(R))
    r = ca.vertcat(*rs) / (ysc * math.sqrt(n_tot))
    z = ca.vertcat(w, s)
    f = ca.sumsqr(r)
    Jr = ca.jacobian(r, z)
    lam_f = ca.MX.sym("lam_f")
    hess = ca.Function("nlp_hess_l", [z, ca.MX.sym("p", 0), lam_f, ca.MX.sym("lam_g", 0)],
                       [ca.triu(2 * lam_f * ca.mtimes(Jr.T, Jr))],
                       ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.tol": tol, "ipopt.max_iter": 200, "hess_lag": hess}
    solver = ca.nlpsol("oe", "ipopt", {"x": z, "f": f}, opts)
    xinit = np.concatenate([np.ones(3), (x00 / xsc).ravel()])
    lbx = np.concatenate([np.full(3, 1e-3), np.full(2 * n_exp, -np.inf)])
    sol = solver(x0=xinit, lbx=lbx)
    st = solver.stats()
    zopt = np.array(sol["x"]).ravel()
    return {
        "p": p0 * zopt[:3],
        "x0s": zopt[3:].reshape(n_exp, 2) * xsc,
        "success": bool(st.get("success", False)),
        "status": str(st.get("return_status", "")),
        "iterations": int(st.get("iter_count", -1)),
    }


def _oe_scipy(p0: np.ndarray, x00: np.ndarray, segs, h: float, tol: float,
              max_nfev: int = 500) -> dict:
    """Output-error fit with scipy.optimize.least_squares (trust region reflective)."""
    from scipy.optimize import least_squares

    n_exp = len(segs)
    ysc = max(float(np.std(np.concatenate([y for _, y in segs]))), 1e-12)
    xsc = np.array([ysc, ysc / h * 0.1])

    def fun(w: np.ndarray) -> np.ndarray:
        return _oe_residual(p0 * w[:3], segs, h, w[3:].reshape(n_exp, 2) * xsc) / ysc

    xinit = np.concatenate([np.ones(3), (x00 / xsc).ravel()])
    lb = np.concatenate([np.full(3, 1e-3), np.full(2 * n_exp, -np.inf)])
    res = least_squares(fun, xinit, bounds=(lb, np.inf), method="trf", x_scale="jac",
                        xtol=tol, ftol=tol, gtol=tol, max_nfev=max_nfev)
    return {
        "p": p0 * res.x[:3],
        "x0s": res.x[3:].reshape(n_exp, 2) * xsc,
        "success": bool(res.success),
        "status": str(res.message),
        "iterations": int(res.nfev),
    }


def _jacobian(p: np.ndarray, x0s: np.ndarray, segs, h: float) -> np.ndarray:
    """d theta_hat / d (a1, a2, b1, x0s) by central differences, (N_tot, 3 + 2 n_exp)."""
    n_exp = len(segs)
    z = np.concatenate([p, x0s.ravel()])
    cols = []
    for j in range(z.size):
        dz = 1e-6 * max(abs(z[j]), 1e-3 if j < 3 else 1e-6)
        zp, zm = z.copy(), z.copy()
        zp[j] += dz
        zm[j] -= dz
        rp = _oe_residual(zp[:3], segs, h, zp[3:].reshape(n_exp, 2))
        rm = _oe_residual(zm[:3], segs, h, zm[3:].reshape(n_exp, 2))
        cols.append(-(rp - rm) / (2 * dz))  # residual = y - yhat
    return np.column_stack(cols)


def sensitivity_cond(p: np.ndarray, x0s: np.ndarray, segs, h: float) -> float:
    """Condition number of the normalized sensitivity d theta_hat / d ln(a1, a2, b1).

    The initial-state directions are projected out first (they are nuisance parameters), and
    each column is scaled to unit norm: a large value means the log cannot tell the three
    parameters apart.
    """
    Jf = _jacobian(p, x0s, segs, h)
    Jp = Jf[:, :3] * p
    Jx = Jf[:, 3:]
    if Jx.size:
        q, _ = np.linalg.qr(Jx)
        Jp = Jp - q @ (q.T @ Jp)
    nrm = np.linalg.norm(Jp, axis=0)
    if np.any(nrm == 0) or not np.all(np.isfinite(Jp)):
        return math.inf
    sv = np.linalg.svd(Jp / nrm, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf


# --------------------------------------------------------------------------------------------
# residual tests
# --------------------------------------------------------------------------------------------


def whiteness(res: list[np.ndarray], u: list[np.ndarray] | None = None, lags: int = 25,
              alpha: float = 0.01) -> dict:
    """Residual whiteness: normalized autocorrelation r(tau)/r(0), tau = 1..lags, against the
    +-z_{1-alpha/2}/sqrt(N) bounds, and the Ljung-Box statistic Q = N(N+2) sum r^2/(N-tau) ~
    chi2(lags). Optionally the input/residual cross-correlation at tau = 0..lags (same bounds).

    ``white`` is True when the Ljung-Box p-value >= alpha (the standard test at level alpha).
    """
    rho = np.zeros(lags)
    N = 0
    for e in res:
        e = e - e.mean()
        N += e.size
        rho += np.array([e[:-tau] @ e[tau:] if tau < e.size else 0.0
                         for tau in range(1, lags + 1)])
    r0 = sum(float(np.sum((e - e.mean()) ** 2)) for e in res)
    rho = rho / r0
    bound = float(special.ndtri(1 - alpha / 2)) / math.sqrt(N)
    tau = np.arange(1, lags + 1)
    Q = float(N * (N + 2) * np.sum(rho**2 / (N - tau)))
    pval = float(special.chdtrc(lags, Q))
    out = {
        "lags": lags, "alpha": alpha, "bound": float(bound),
        "max_abs_autocorr": float(np.max(np.abs(rho))),
        "n_outside": int(np.sum(np.abs(rho) > bound)),
        "ljung_box_Q": Q, "ljung_box_p": pval, "white": bool(pval >= alpha),
        "autocorr": rho,
    }
    if u is not None:
        xc = np.zeros(lags + 1)
        su = 0.0
        for e, uu in zip(res, u, strict=True):
            e = e - e.mean()
            uu = uu - uu.mean()
            xc += np.array([e[tau:] @ uu[: e.size - tau] if tau < e.size else 0.0
                            for tau in range(lags + 1)])  # sum_k e[k+tau] u[k]
            su += float(np.sum(uu**2))
        xc = xc / math.sqrt(r0 * su) if su > 0 else xc * np.nan
        out["max_abs_crosscorr_u"] = float(np.nanmax(np.abs(xc)))
        out["n_outside_crosscorr_u"] = int(np.sum(np.abs(xc) > bound))
    return out


def nrmse_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """NRMSE (%) = 100 ||y - yhat|| / ||y - mean(y)|| (0 is a perfect fit)."""
    den = float(np.linalg.norm(y - np.mean(y)))
    return 100.0 * float(np.linalg.norm(y - yhat)) / den if den > 0 else math.inf


# --------------------------------------------------------------------------------------------
# the whole identification
# --------------------------------------------------------------------------------------------


@dataclass
class IdentResult:
    """Identified parameters of (31) and the evidence for them."""

    a1: float
    a2: float
    b1: float
    L: int
    h: float
    stderr: dict
    ci95: dict
    cov: np.ndarray
    nrmse_percent: float
    nrmse_on: str              # "held-out" or "estimation"
    whiteness: dict
    cond: float
    method: str
    solver_status: str
    iterations: int
    delay_estimated: bool
    delay_costs: dict = field(default_factory=dict)
    n_samples: int = 0
    n_estimation: int = 0
    noise_std: float = 0.0
    x0s: np.ndarray | None = None
    arx: dict = field(default_factory=dict)
    seconds: float = 0.0
    notes: list = field(default_factory=list)

    @property
    def params(self) -> dict:
        return {"a1": self.a1, "a2": self.a2, "b1": self.b1}

    def summary(self) -> dict:
        """Plain dict for JSON output (arrays kept as arrays; echo_json converts them)."""
        w = dict(self.whiteness)
        w.pop("autocorr", None)
        return {
            "a1": self.a1, "a2": self.a2, "b1": self.b1, "L": self.L, "h": self.h,
            "stderr": self.stderr, "ci95": self.ci95, "cov": self.cov,
            "nrmse_percent": self.nrmse_percent, "nrmse_on": self.nrmse_on,
            "whiteness": w, "cond": self.cond, "method": self.method,
            "solver_status": self.solver_status, "iterations": self.iterations,
            "delay_estimated": self.delay_estimated,
            "delay_costs": {str(k): v for k, v in self.delay_costs.items()},
            "n_samples": self.n_samples, "n_estimation": self.n_estimation,
            "noise_std": self.noise_std, "arx_init": self.arx, "seconds": self.seconds,
            "notes": self.notes,
        }


def _init_params(exps: list[Experiment], L: int, k0: int, prior: np.ndarray | None,
                 grid: bool = True, sm_iters: int = 20) -> tuple:
    """Start for the output-error fit: (a1, a2) from ARX + Steiglitz-McBride (or the prior, or
    a coarse grid), each with b1 and x0 by linear least squares; the lowest output error wins."""
    arx = arx_fit(exps, L, max(k0, L + 2), sm_iters=sm_iters)
    segs = _segments(exps, L, k0)
    h = exps[0].h
    notes = []
    cand = []
    if arx.p is not None and arx.p[0] > 0 and arx.p[1] > 0:
        cand.append(("arx-sm", arx.p[:2]))
    else:
        notes.append("ARX poles gave no stable continuous (a1, a2); tried other starts")
    if prior is not None:
        cand.append(("prior", np.asarray(prior, dtype=float)[:2]))
    if not cand:
        if not grid:
            raise SolverError("no start for the output-error fit")
        cand.append(("grid", np.array(_grid_init(segs, h))))
    best = None
    for src, (a1, a2) in cand:
        b1, x0s, rss = _fit_b1_x0(a1, a2, segs, h)
        if best is None or rss < best[4]:
            best = (src, np.array([a1, a2, b1]), x0s, arx, rss)
    if best[1][2] <= 0:
        raise SolverError(f"initial b1 = {best[1][2]:.4g} <= 0 ({best[0]} start): the log's "
                          "input and output do not look like model (31) with a positive gain")
    return best, notes


def _check_experiments(exps: list[Experiment], L: int) -> None:
    h = exps[0].h
    for e in exps:
        if abs(e.h - h) > 1e-9 * h:
            raise DataError(f"sample time {e.h} s differs from {h} s of the first log",
                            file=e.name)
        if e.N < MIN_SAMPLES + L + 2:
            raise DataError(f"too short to identify a1, a2, b1: {e.N} samples in the estimation "
                            f"part, need at least {MIN_SAMPLES + L + 2} (with L = {L})",
                            file=e.name)
        if float(np.ptp(e.u)) == 0.0:
            raise DataError("not exciting enough to identify a1, a2, b1: the input u is "
                            f"constant over the {e.N} samples fitted (condition number inf)",
                            file=e.name)


def delay_cost(exps: list[Experiment], L: int, k0: int, prior: np.ndarray | None = None,
               max_nfev: int = 100) -> float:
    """Output-error cost of the input delay L [samples]: the sum of squared output errors of a
    scipy least-squares fit of (31) from the best start (:func:`_init_params`) on the common
    samples k >= k0 of the experiments (k0 >= L + 2, the same for every candidate L).

    A delay longer than the true one drives the fit towards an ever faster joint (a degenerate
    direction): ``max_nfev`` evaluations (100 in the delay search of :func:`identify`) bound that
    cost, and its error is high.
    """
    h = exps[0].h
    init, _ = _init_params(exps, L, k0, prior)
    segs = _segments(exps, L, k0)
    fit = _oe_scipy(init[1], init[2], segs, h, 1e-8, max_nfev=max_nfev)
    return float(np.sum(_oe_residual(fit["p"], segs, h, fit["x0s"]) ** 2))


def identify(
    exps: list[Experiment],
    L: int | None = None,
    *,
    estimate_delay: bool = False,
    max_delay: int = 30,
    holdout: float = 0.3,
    method: str = "casadi",
    prior: tuple[float, float, float] | None = None,
    tol: float = 1e-10,
    cond_limit: float = COND_LIMIT,
    progress: bool | None = None,
) -> IdentResult:
    """Fit a1, a2, b1 (and L when ``estimate_delay``) of the joint model (31) to I/O logs.

    When estimating, L in 0..max_delay is chosen by minimum output-error cost over a common
    set of samples: every candidate gets the cheap Steiglitz-McBride start, the best three and
    the neighbours of the best get a full output-error fit (``delay_costs`` lists them).

    Parameters
    ----------
    exps : list of Experiment
        Experiments sharing one sample time h [s] (input u, joint angle y).
    L : int, optional
        The known input delay [samples] (required unless ``estimate_delay``).
    estimate_delay : bool
        Estimate L too.
    max_delay : int
        Largest L tried when estimating [samples].
    holdout : float
        Fraction of each log kept out of the fit (its tail) for the NRMSE; 0: in-sample.
    method : str
        ``"casadi"`` (IPOPT) or ``"scipy"`` (least_squares); casadi falls back to scipy when
        it is not installed or IPOPT does not converge (recorded in ``method`` and ``notes``).
    prior : (float, float, float), optional
        (a1 [1/s], a2 [1/s^2], b1 [1/s^2]) used as an alternative start (e.g. the spec's).
    tol : float
        Convergence tolerance of the output-error fit.
    cond_limit : float
        Largest condition number of the sensitivity matrix for the parameters to count as
        identifiable.
    progress : bool, optional
        A tqdm bar on stderr for the delay search (None: when stderr is a terminal).

    Returns
    -------
    IdentResult
        a1, a2, b1, L, the fit's NRMSE on the holdout, residual whiteness, conditioning, notes.
    """
    t_start = time.perf_counter()
    if not exps:
        raise DataError("no logs given")
    if method not in ("casadi", "scipy"):
        raise ValueError(f"method must be 'casadi' or 'scipy', not {method!r}")
    if not estimate_delay and (L is None or L < 0):
        raise DataError("the delay L [samples] must be given (spec plant.L) or estimated")
    h = exps[0].h
    est = [e.split(holdout)[0] for e in exps]
    notes: list[str] = []
    _check_experiments(est, max_delay if estimate_delay else int(L))
    if prior is not None:
        prior = np.asarray(prior, dtype=float)

    delay_costs: dict[int, float] = {}
    if estimate_delay:
        k0 = max_delay + 2
        # shortlist by the output error of the Steiglitz-McBride start (b1, x0 optimal), then a
        # full output-error fit for the best few and their neighbours
        import sys

        from tqdm.auto import tqdm

        start_rss = {}
        bar = tqdm(range(max_delay + 1), desc="delay search", file=sys.stderr, leave=False,
                   disable=not (sys.stderr.isatty() if progress is None else progress))
        for d in bar:
            try:
                start_rss[d] = _init_params(est, d, k0, prior, grid=False, sm_iters=4)[0][4]
            except SolverError:
                start_rss[d] = math.inf
        order = sorted(start_rss, key=start_rss.get)
        shortlist = set(order[:3])
        shortlist |= {d + s for d in order[:1] for s in (-1, 1) if 0 <= d + s <= max_delay}
        if L is not None and 0 <= L <= max_delay:
            shortlist |= {int(L)}
        best_fit = None
        for d in sorted(shortlist):
            cost = delay_cost(est, d, k0, prior)
            delay_costs[d] = cost
            if best_fit is None or cost < best_fit[0]:
                best_fit = (cost, d)
        L = best_fit[1]
    L = int(L)
    k0 = L
    segs = _segments(est, L, k0)
    (src, p0, x00, arx, _), init_notes = _init_params(est, L, k0, prior)
    notes += init_notes
    cond0 = sensitivity_cond(p0, x00, segs, h)
    if not np.isfinite(cond0) or cond0 > cond_limit:
        raise DataError(f"not exciting enough to identify a1, a2, b1: condition number "
                        f"{cond0:.3g} of the normalized sensitivity matrix exceeds "
                        f"{cond_limit:.0e}; use a richer input (PRBS, chirp) or a longer log",
                        file=", ".join(e.name for e in exps))

    used = method
    fit = None
    if method == "casadi":
        try:
            fit = _oe_casadi(p0, x00, segs, h, tol)
            if not fit["success"]:
                notes.append(f"IPOPT did not converge ({fit['status']}); used scipy fallback")
                fit = None
        except ImportError:
            notes.append("casadi not installed; used scipy least_squares fallback")
            fit = None
        if fit is None:
            used = "scipy"
    if fit is None:
        fit = _oe_scipy(p0, x00, segs, h, tol)
        if not fit["success"]:
            raise SolverError(f"output-error fit did not converge: {fit['status']}")
    p, x0s = fit["p"], fit["x0s"]
    if not np.all(np.isfinite(p)):
        raise SolverError("output-error fit returned non-finite parameters")

    r = _oe_residual(p, segs, h, x0s)
    n_tot = r.size
    n_par = 3 + 2 * len(segs)
    s2 = float(r @ r) / max(n_tot - n_par, 1)
    Jf = _jacobian(p, x0s, segs, h)
    try:
        cov_full = s2 * np.linalg.inv(Jf.T @ Jf)
    except np.linalg.LinAlgError as exc:
        raise DataError("not exciting enough: singular output-error Jacobian") from exc
    cov = cov_full[:3, :3]
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    tq = float(special.stdtrit(max(n_tot - n_par, 1), 0.975))
    cond = sensitivity_cond(p, x0s, segs, h)
    if not np.isfinite(cond) or cond > cond_limit:
        raise DataError(f"not exciting enough to identify a1, a2, b1: condition number "
                        f"{cond:.3g} of the normalized sensitivity matrix at the fit exceeds "
                        f"{cond_limit:.0e}; use a richer input (PRBS, chirp) or a longer log",
                        file=", ".join(e.name for e in exps))

    # residuals per experiment for whiteness; held-out NRMSE by free simulation of whole logs
    res_list, u_list, off = [], [], 0
    for (v, y) in segs:
        res_list.append(r[off: off + y.size])
        u_list.append(v)
        off += y.size
    wt = whiteness(res_list, u_list)
    Ad, Bd = joint_zoh(p[0], p[1], p[2], h)
    ys, yh = [], []
    for e, x0, e_est in zip(exps, x0s, est, strict=True):
        v_all = e.u[k0 - L: e.N - L]
        yhat = _sim(Ad, Bd, v_all, x0)
        if holdout > 0:
            sl = slice(e_est.N - k0, None)
        else:
            sl = slice(None)
        ys.append(e.theta[k0:][sl])
        yh.append(yhat[sl])
    nr = nrmse_percent(np.concatenate(ys), np.concatenate(yh))

    return IdentResult(
        a1=float(p[0]), a2=float(p[1]), b1=float(p[2]), L=L, h=h,
        stderr={k: float(s) for k, s in zip(PARAMS, se, strict=True)},
        ci95={k: [float(v - tq * s), float(v + tq * s)] for k, v, s in
              zip(PARAMS, p, se, strict=True)},
        cov=cov, nrmse_percent=nr, nrmse_on="held-out" if holdout > 0 else "estimation",
        whiteness=wt, cond=cond,
        method={"casadi": "output-error, casadi+IPOPT",
                "scipy": "output-error, scipy least_squares"}[used],
        solver_status=fit["status"], iterations=fit["iterations"],
        delay_estimated=bool(estimate_delay), delay_costs=delay_costs,
        n_samples=int(sum(e.N for e in exps)), n_estimation=int(n_tot),
        noise_std=math.sqrt(s2), x0s=x0s,
        arx={"source": src, "a1": float(p0[0]), "a2": float(p0[1]), "b1": float(p0[2]),
             "cond_regressor": arx.cond},
        seconds=time.perf_counter() - t_start, notes=notes,
    )


