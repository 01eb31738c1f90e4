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
