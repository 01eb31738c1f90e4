"""Certificate of law T's running loop: one LTI system, a Lyapunov matrix re-verified in numpy.

Law T (``runtime.lawt``) makes the running loop z[k+1] = A_T z[k] (``lti.loop.law_t_model``) for
EVERY delay sequence whose command delays are <= La and measurement delays <= Ls (lost packets
and later ones excluded: the runtime monitor flags them). Its certificate:

1. structural: rho(A_T) < 1; with the exact model the loop separates, so the eigenvalues of
   A_T are those of the delay-free servo loop (12)-(13) (``lti.loop.delay_free_loop``) and of
   the filter (Ad - K C), plus zeros (the buffers): ``separation_error`` is the largest
   distance of each of those to the spectrum of A_T among its eigenvalues of modulus > 0.9
   (the buffers' zero eigenvalue is defective, so its computed copies spread on a small circle);
2. a Lyapunov matrix: in balanced coordinates A_s = S^-1 A_T S (S = diag(sz),
   ``scipy.linalg.matrix_balance``), P solves (A_s^K)' P A_s^K - P = -I
   (``lyapunov``, Smith's doubling) for the smallest K = 1, 2, 4, ... that passes
   with ``SAFETY`` times the required margin
   (V(z) = z' P z decreasing every K ticks proves rho(A_T)^K < 1, i.e. rho(A_T) < 1; K > 1
   because A_T is far from normal: with K = 1, lambda_min(-Phi) / lambda_max(P) ~ 1e-9);
3. re-verified in numpy (``verify``) exactly as ``lmi.verify`` does for (14): P normalized to
   lambda_max 1, lambda_min(P) >= 64 size eps ||P|| and
   lambda_min(P - (A_s^K)' P A_s^K) >= MARGIN_ABS + 64 size eps ||.||, with A_T rebuilt from the
   gain file (no solver). The stored P, sz, K and the lags are what ``wncs verify`` needs.
4. robustness at the plant input (``input_margin``): a certified bound gamma >= ||T_u||_inf of
   the loop seen from the plant input, so by the small-gain theorem the loop stays stable for
   every actuator gain error within +-1/gamma (constant or time-varying) or unmodelled stable
   input dynamics of H-inf norm < 1/gamma; its bounded-real matrix is stored and re-verified
   like P (``verify_input_margin``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sl

from ..lti import loop
from .verify import MARGIN_ABS

MAX_STEPS = 1024
#: certify only with this factor over the required margin, so that the stored certificate
#: re-verifies on another BLAS (the required margin itself is ``lmi.verify``'s)
SAFETY = 4.0


@dataclass
class LawTCertificate:
    """rho: spectral radius of A_T; separation_error (see module doc); P (nz, nz) normalized,
    sz (nz,) balancing scales, steps K; margin: lambda_min(-Phi) after normalization; ok."""

    lags: tuple[int, int]
    nz: int
    rho: float
    separation_error: float
    P: np.ndarray | None
    sz: np.ndarray | None
    steps: int
    margin: float
    required: float
    ok: bool
    message: str = ""


def model(gains, lags: tuple[int, int] | None = None) -> loop.LoopModel:
    """Law T's running loop for a gain file and lags (La, Ls) (default: the Controller's)."""
    return loop.loop_model(gains, "T", lags=lags)


def lyapunov(AK: np.ndarray, max_iter: int = 64) -> np.ndarray:
    """P = sum_j (AK')^j AK^j, the solution of AK' P AK - P = -I for a Schur AK (Smith's
    doubling: P += B' P B, B = B^2, until B vanishes)."""
    P, B = np.eye(AK.shape[0]), AK.copy()
    for _ in range(max_iter):
        P = P + B.T @ P @ B
        B = B @ B
        if not np.all(np.isfinite(B)) or float(np.abs(B).max()) < 1e-18:
            break
    return 0.5 * (P + P.T)


def separation_error(gains, mdl: loop.LoopModel, ev: np.ndarray | None = None) -> float:
    """Largest distance from an eigenvalue of the delay-free loop or of Ad - K C to those of
    A_T of modulus > 0.9 (0 when there is none above 0.9; module doc)."""
    from ..runtime.controller import Controller

    ctrl = Controller(gains, (), "T", lag_actuator=mdl.facts["La"], lag_sensor=mdl.facts["Ls"])
    ref = np.concatenate([np.linalg.eigvals(loop.delay_free_loop(ctrl)),
                          np.linalg.eigvals(ctrl.Ad - ctrl.K @ ctrl.C)])
    ev = np.linalg.eigvals(mdl.A0) if ev is None else ev
    big_ref, big = ref[np.abs(ref) > 0.9], ev[np.abs(ev) > 0.9]
    if big_ref.size == 0:
        return 0.0
    if big.size == 0:
        return float("inf")
    return float(max(np.min(np.abs(big - r)) for r in big_ref))


def _check(A: np.ndarray, P: np.ndarray, sz: np.ndarray, K: int) -> tuple[bool, float, float, str]:
    """numpy re-verification (module doc, item 3) -> (ok, margin, required, message)."""
    As = A * (1.0 / sz)[:, None] * sz[None, :]
    AK = np.linalg.matrix_power(As, int(K))
    P = 0.5 * (P + P.T)
    lam = np.linalg.eigvalsh(P)
    if not np.all(np.isfinite(lam)) or lam.max() <= 0:
        return False, float("nan"), float("nan"), "P is not positive"
    P = P / lam.max()
    eps = np.finfo(float).eps
    size = P.shape[0]
    lp = float(lam.min() / lam.max())
    req_p = 64 * size * eps                     # ||P||_2 = 1 after normalization
    Phi = P - AK.T @ P @ AK
    Phi = 0.5 * (Phi + Phi.T)
    lf = np.linalg.eigvalsh(Phi)                # symmetric: ||Phi||_2 = max |lambda|
    lq = float(lf.min())
    req = MARGIN_ABS + 64 * size * eps * float(np.abs(lf).max())
    if lp < req_p:
        return False, lq, req, f"P not positive definite with margin ({lp:.3g} < {req_p:.3g})"
    if lq < req:
        return False, lq, req, f"-Phi fails the margin ({lq:.3g} < {req:.3g})"
    return True, lq, req, "P > 0 and P - (A^K)' P A^K > 0 with margin"


def certify(gains, lags: tuple[int, int] | None = None,
            max_steps: int = MAX_STEPS) -> LawTCertificate:
    """Certify law T's running loop for lags (La, Ls) (module doc); never raises on failure."""
    mdl = model(gains, lags)
    A = mdl.A0
    la_ls = (int(mdl.facts["La"]), int(mdl.facts["Ls"]))
    ev = np.linalg.eigvals(A)
    rho = float(np.max(np.abs(ev)))
    sep = separation_error(gains, mdl, ev)
    if not rho < 1.0:
        return LawTCertificate(la_ls, mdl.nz, rho, sep, None, None, 0, float("nan"),
                               float("nan"), False, f"rho(A_T) = {rho:.6f} >= 1")
    _, (sz, _) = sl.matrix_balance(A, permute=False, separate=True)
    sz = np.asarray(sz, float)
    As = A * (1.0 / sz)[:, None] * sz[None, :]
    K, last = 1, None
    while K <= max_steps:
        AK = np.linalg.matrix_power(As, K)
        P = lyapunov(AK)
        ok, margin, req, msg = _check(A, P, sz, K)
        last = (P / np.linalg.eigvalsh(P).max(), margin, req, msg)
        if ok and margin >= SAFETY * req:
            return LawTCertificate(la_ls, mdl.nz, rho, sep, last[0], sz, K, margin, req, True,
                                   msg)
        # the margin ratio grows about linearly in K: jump to the power of 2 expected to pass
        want = 2 * SAFETY * req / margin if margin > 0 else 2.0
        K = max(2 * K, 2 ** int(np.ceil(np.log2(K * max(want, 1.0)))))
    P, margin, req, msg = last
    return LawTCertificate(la_ls, mdl.nz, rho, sep, P, sz, K // 2, margin, req, False,
                           f"no K <= {max_steps} passes: {msg}")


def verify(gains, lags: tuple[int, int], P: np.ndarray, sz: np.ndarray,
           steps: int) -> tuple[bool, float, str]:
    """Re-check stored matrices against the running loop rebuilt from the gain file (no
    solver) -> (ok, margin, message)."""
    A = model(gains, (int(lags[0]), int(lags[1]))).A0
    P, sz = np.asarray(P, float), np.asarray(sz, float).ravel()
    if P.shape != A.shape or sz.shape != (A.shape[0],):
        return False, float("nan"), (f"stored P {P.shape} / sz {sz.shape} do not fit the running "
                                     f"loop ({A.shape[0]} states)")
    ok, margin, _, msg = _check(A, P, sz, int(steps))
    return ok, margin, msg


# ------------------------------------------------------------------ robustness at the plant input
#: the bounds gamma on ||T_u||_inf tried, as multiples of the computed peak (first that verifies)
INPUT_GAMMA_FACTORS = (1.01, 1.05, 1.2)
#: lifting steps K tried for the bounded-real certificate (the K-tick lifted system has the same
#: H-infinity norm and a better-conditioned storage function; module doc of ``input_margin``)
INPUT_LIFT_STEPS = (1, 8, 32)
#: regularisations eps of the bounded-real Riccati equation tried (Q = C'C + eps I)
INPUT_EPS = (1e-6, 1e-4, 1e-2)


@dataclass
class InputMargin:
    """Robustness of law T's running loop at the plant input (``input_margin``).

    gamma_peak: ||T_u||_inf as computed (``hinf_norm``, SLICOT AB13DD) at
    theta_peak [rad/sample]; gamma: the bound certified by a numpy-verified bounded-real
    matrix P (nz, nz, balanced coordinates sz) of the ``steps``-tick lifted loop; margin
    r = 1 / gamma (0 when not ok); check, required: the verification's worst eigenvalue and
    what it had to reach; ok."""

    lags: tuple[int, int]
    gamma_peak: float
    theta_peak: float
    gamma: float
    margin: float
    P: np.ndarray | None
    sz: np.ndarray | None
    steps: int
    check: float
    required: float
    ok: bool
    message: str = ""


def input_channel(mdl: loop.LoopModel, Bd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B_u (nz, m), C_u (m, nz)) of law T's model: v = C_u z is the command acting on the plant
    at tick k (u[k - La - L] from the command buffer, or the law's u[k] when La + L = 0), and
    x[k+1] = Ad x + Bd v; a plant whose input is v + Delta(v) has z[k+1] = A_T z + B_u Delta(v)."""
    nz, m = mdl.nz, int(mdl.facts["m"])
    D = int(mdl.facts["La"]) + int(mdl.facts["L"])
    if D >= 1:
        Cu = np.zeros((m, nz))
        s = mdl.parts["ubuf"].start + (D - 1) * m
        Cu[:, s:s + m] = np.eye(m)
    else:
        Cu = np.asarray(mdl.Fu, float)
    Bu = np.zeros((nz, m))
    Bu[mdl.parts["x"]] = np.asarray(Bd, float).reshape(-1, m)
    return Bu, Cu


def hinf_norm(A: np.ndarray, B: np.ndarray, C: np.ndarray, tol: float = 1e-10) -> tuple[float, float]:
    """(||C (zI - A)^-1 B||_inf, the frequency of the peak [rad/sample]) of a stable
    discrete-time system, by SLICOT's AB13DD (through slycot, as python-control's ``linfnorm``
    calls it with the same arguments; imported directly: ``import control`` costs about 3 s
    here, slycot 0.3 s), relative accuracy ``tol``."""
    from slycot import ab13dd

    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    gpeak, fpeak = ab13dd("D", "I", "S", "Z", n, m, p, np.asarray(A, float), np.eye(n),
                          np.asarray(B, float), np.asarray(C, float), np.zeros((p, m)), tol)
    return float(gpeak), float(fpeak)


#: frequencies of ``grid_hinf``'s grid [rad/sample]: 0, then log-spaced from 1e-4 to pi (5 %
#: apart), refined at the best ``GRID_REFINE`` local maxima
GRID = np.concatenate(([0.0], np.geomspace(1e-4, np.pi, 240)))
GRID_REFINE = 3


def grid_hinf(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[float, float]:
    """(max of sigma_max(C (zI - A)^-1 B) over ``GRID``, refined by a bounded scalar search
    around the best local maxima; its frequency [rad/sample]) of a stable discrete-time
    system: a LOWER bound of the H-inf norm, about 100 times cheaper than ``hinf_norm``
    (SLICOT TB05AD: one Hessenberg reduction, then O(n^2) per frequency). A search score
    (``design.law_t_joint``), never a certificate; measured on the default loop: 5.5692 against
    AB13DD's 5.5696."""
    import scipy.optimize as so
    from slycot import tb05ad

    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    ah, bh, ch = tb05ad(n, m, p, 1.0 + 0.0j, np.asarray(A, float), np.asarray(B, float),
                        np.asarray(C, float), job="NG")[:3]

    def gain(w: float) -> float:
        g = tb05ad(n, m, p, complex(np.cos(w), np.sin(w)), ah, bh, ch, job="NH")[0]
        return float(abs(g[0, 0]) if g.size == 1 else np.linalg.norm(g, 2))

    g = np.array([gain(w) for w in GRID])
    inner = np.flatnonzero((g[1:-1] >= g[:-2]) & (g[1:-1] >= g[2:])) + 1
    peaks = sorted(set(inner.tolist()) | {0, GRID.size - 1}, key=lambda i: -g[i])[:GRID_REFINE]
    best, where = float(g.max()), float(GRID[int(g.argmax())])
    for i in peaks:
        lo, hi = GRID[max(i - 1, 0)], GRID[min(i + 1, GRID.size - 1)]
        r = so.minimize_scalar(lambda w: -gain(w), bounds=(lo, hi), method="bounded",
                               options={"xatol": 1e-7 * max(hi, 1e-3)})
        if -r.fun > best:
            best, where = float(-r.fun), float(r.x)
    return best, where


def _lifted(A, B, C, K: int):
    """The K-tick lifted system (A^K, B_K, C_K, D_K) of (A, B, C, 0): the same H-inf norm."""
    nz, m = B.shape
    p = C.shape[0]
    Ap = [np.eye(nz)]
    for _ in range(K):
        Ap.append(A @ Ap[-1])
    BK = np.hstack([Ap[K - 1 - j] @ B for j in range(K)])
    CK = np.vstack([C @ Ap[i] for i in range(K)])
    DK = np.zeros((p * K, m * K))
    for i in range(1, K):
        for j in range(i):
            DK[i * p:(i + 1) * p, j * m:(j + 1) * m] = C @ Ap[i - 1 - j] @ B
    return Ap[K], BK, CK, DK


def _check_brl(A, B, C, gamma: float, P, sz, K: int) -> tuple[bool, float, float, str]:
    """numpy check of the bounded-real inequality of the K-lifted, balanced loop:
    P > 0 and [[A'PA - P + C'C, A'PB + C'D], [., B'PB + D'D - gamma^2 I]] < 0, both beyond
    SAFETY times the rounding bound 64 size eps ||.|| (P normalized to lambda_max 1)."""
    sz = np.asarray(sz, float)
    As = A * (1.0 / sz)[:, None] * sz[None, :]
    AK, BK, CK, DK = _lifted(As, B / sz[:, None], C * sz[None, :], int(K))
    P = 0.5 * (P + P.T)
    lam = np.linalg.eigvalsh(P)
    if not np.all(np.isfinite(lam)) or lam.max() <= 0:
        return False, float("nan"), float("nan"), "P is not positive"
    s = float(lam.max())
    eps = np.finfo(float).eps
    AP = AK.T @ P
    top = np.hstack([AP @ AK - P + CK.T @ CK, AP @ BK + CK.T @ DK])
    bot = np.hstack([(AP @ BK + CK.T @ DK).T, BK.T @ P @ BK + DK.T @ DK
                     - gamma ** 2 * np.eye(BK.shape[1])])
    M = np.vstack([top, bot]) / s
    M = 0.5 * (M + M.T)
    lm = np.linalg.eigvalsh(M)
    worst = float(lm.max())
    req = SAFETY * 64 * M.shape[0] * eps * float(np.abs(lm).max())
    req_p = SAFETY * 64 * P.shape[0] * eps
    if lam.min() / s < req_p:
        return False, worst, req, f"P not positive definite with margin ({lam.min() / s:.3g} < {req_p:.3g})"
    if worst > -req:
        return False, worst, req, f"bounded-real inequality fails the margin ({-worst:.3g} < {req:.3g})"
    return True, worst, req, "P > 0 and the bounded-real inequality < 0 with margin"


def input_margin(gains, lags: tuple[int, int] | None = None) -> InputMargin:
    """How large a model error at the plant input law T's running loop tolerates.

    With v the command acting on the plant (``input_channel``) and T_u(z) = C_u (zI - A_T)^-1 B_u
    the loop seen from the plant input, the small-gain theorem keeps the loop stable for every
    plant whose input is v + Delta(v) with Delta of l2 gain below r = 1 / ||T_u||_inf: a
    constant or time-varying gain error in (1 - r, 1 + r), or unmodelled stable dynamics of
    H-inf norm below r (the plant x+ = Ad x + Bd (1 + Delta) v; the gain file's Ad, Bd, C
    otherwise). ||T_u||_inf is computed by SLICOT's AB13DD (``hinf_norm``); the
    bound gamma used for r is then CERTIFIED: a bounded-real matrix P of the K-tick lifted loop
    (same H-inf norm; K = 1, 8, 32 tried), from the Riccati equation with Q = C'C + eps I, in
    balanced coordinates, re-verified in numpy (``_check_brl``) for the first gamma of
    ``INPUT_GAMMA_FACTORS`` x the peak that passes. The check's margin is SAFETY times the
    rounding bound 64 size eps ||.||, not ``lmi.verify``'s absolute 1e-9: P spans about ten
    decades on these loops (the prediction of an unstable plant over N steps), which no
    absolute margin of a normalized P survives. Never raises on failure (ok False, margin 0).
    """
    mdl = model(gains, lags)
    la_ls = (int(mdl.facts["La"]), int(mdl.facts["Ls"]))
    A = mdl.A0
    Bu, Cu = input_channel(mdl, gains.Bd)

    def fail(msg, peak=float("nan"), theta=float("nan")):
        return InputMargin(la_ls, peak, theta, float("inf"), 0.0, None, None, 0, float("nan"),
                           float("nan"), False, msg)

    peak, theta, why = _peak(A, Bu, Cu)
    if why:
        return fail(why, peak, theta)
    _, (sz, _) = sl.matrix_balance(A, permute=False, separate=True)
    sz = np.asarray(sz, float)
    As = A * (1.0 / sz)[:, None] * sz[None, :]
    Bs, Cs = Bu / sz[:, None], Cu * sz[None, :]
    last = "no bound tried"
    for fac in INPUT_GAMMA_FACTORS:
        gamma = peak * fac
        for K in INPUT_LIFT_STEPS:
            AK, BK, CK, DK = _lifted(As, Bs, Cs, K)
            for eps in INPUT_EPS:
                try:
                    P = sl.solve_discrete_are(AK, BK, CK.T @ CK + eps * np.eye(A.shape[0]),
                                              DK.T @ DK - gamma ** 2 * np.eye(BK.shape[1]),
                                              s=CK.T @ DK)
                except (np.linalg.LinAlgError, ValueError) as e:
                    last = f"Riccati at gamma {gamma:.4g}, K {K}, eps {eps:g}: {e}"
                    continue
                P = 0.5 * (P + P.T)
                ok, chk, req, msg = _check_brl(A, Bu, Cu, gamma, P, sz, K)
                if ok:                  # P as solved: the inequality is not homogeneous in P
                    return InputMargin(la_ls, peak, theta, gamma, 1.0 / gamma, P, sz, K, chk,
                                       req, True, msg)
                last = f"gamma {gamma:.4g}, K {K}, eps {eps:g}: {msg}"
    return fail(f"no bound certified ({last})", peak, theta)


def _peak(A: np.ndarray, Bu: np.ndarray, Cu: np.ndarray,
          norm=None) -> tuple[float, float, str]:
    """(||T_u||_inf, its frequency, "") of a stable loop; else (nan or the value, nan, why).
    ``norm``: the H-inf norm routine, (A, B, C) -> (peak, frequency) (default ``hinf_norm``)."""
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    if not rho < 1.0:
        return float("nan"), float("nan"), f"rho(A_T) = {rho:.6f} >= 1: no margin"
    peak, theta = (hinf_norm if norm is None else norm)(A, Bu, Cu)
    if not np.isfinite(peak) or peak <= 0:
        return peak, theta, f"||T_u||_inf not computed ({peak})"
    return peak, theta, ""


def _margin(gains, lags: tuple[int, int], norm=None) -> float:
    """1 / ||T_u||_inf of law T's loop by ``norm`` (``_peak``); 0 when the loop is not stable."""
    mdl = model(gains, lags)
    peak, _, why = _peak(mdl.A0, *input_channel(mdl, gains.Bd), norm=norm)
    return 0.0 if why else 1.0 / peak


def computed_input_margin(gains, lags: tuple[int, int]) -> float:
    """1 / ||T_u||_inf of law T's loop as computed (AB13DD), NOT certified; 0 when the loop is
    not stable (``input_margin`` certifies)."""
    return _margin(gains, lags)


def screened_input_margin(gains, lags: tuple[int, int]) -> float:
    """1 / (``grid_hinf``'s lower bound of ||T_u||_inf) of law T's loop: an upper estimate of
    ``computed_input_margin`` for a search to rank candidates by (the default score of
    ``design.kalman_margin``; 0 when the loop is not stable); neither computed by AB13DD nor
    certified."""
    return _margin(gains, lags, norm=grid_hinf)


def verify_input_margin(gains, lags: tuple[int, int], gamma: float, P: np.ndarray,
                        sz: np.ndarray, steps: int) -> tuple[bool, float, str]:
    """Re-check a stored input-margin certificate against law T's running loop rebuilt from the
    gain file (no solver) -> (ok, worst eigenvalue, message)."""
    mdl = model(gains, (int(lags[0]), int(lags[1])))
    A = mdl.A0
    P, sz = np.asarray(P, float), np.asarray(sz, float).ravel()
    if P.shape != A.shape or sz.shape != (A.shape[0],):
        return False, float("nan"), (f"stored P {P.shape} / sz {sz.shape} do not fit the running "
                                     f"loop ({A.shape[0]} states)")
    gamma = float(gamma)
    if not (np.isfinite(gamma) and gamma > 0):
        return False, float("nan"), f"stored gamma {gamma} is not a positive number"
    if int(steps) not in INPUT_LIFT_STEPS:      # a hostile file must not make the lift huge
        return False, float("nan"), (f"stored lifting steps {steps} not one of "
                                     f"{INPUT_LIFT_STEPS}")
    if not np.all(np.isfinite(sz)) or np.any(sz == 0):
        return False, float("nan"), "stored balancing scales are not finite and nonzero"
    Bu, Cu = input_channel(mdl, gains.Bd)
    ok, chk, _, msg = _check_brl(A, Bu, Cu, gamma, P, sz, int(steps))
    return ok, chk, msg
