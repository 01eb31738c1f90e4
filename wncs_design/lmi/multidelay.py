"""Stability of z[k+1] = A0 z[k] + sum_j B_j v_j[k - tau_j(k)], v_j = C_j z, for SEVERAL
independent time-varying delays tau_j(k) in [lo_j, hi_j] (no bound on their rates).

The criteria of ``criteria.py`` with one set of terms per delay, each on the delayed signal
v_j = C_j z (r_j rows) rather than on the whole state: for the running loop (``lti.loop``) a
delay acts on one measured output or on the command, so every S_j, R_j, X_j is r_j x r_j (1 x 1
for the pendulum) and the SDP stays small although z has 2n + q (+ H) entries.

Lyapunov-Krasovskii functional (``wirtinger``; Seuret, Gouaisbaut, Fridman, IEEE TAC 60(10)
(2015) 2740-2745, Lemma 3 and Theorem 1, per delay):
    V = xi' P xi + sum_j [ sum_{k-lo_j}^{k-1} v_j' S1_j v_j + sum_{k-hi_j}^{k-lo_j-1} v_j' S2_j v_j
        + lo_j sum_{s=-lo_j}^{-1} sum_{k+s}^{k-1} dv_j' R1_j dv_j
        + d12_j sum_{s=-hi_j}^{-lo_j-1} sum_{k+s}^{k-1} dv_j' R2_j dv_j ],
    xi = [z; per j: window means of v_j over [k-lo_j, k-1] and [k-hi_j, k-lo_j-1]],
dv_j[k] = v_j[k+1] - v_j[k], d12_j = hi_j - lo_j; the discrete Wirtinger inequality on each sum
and the reciprocally convex lemma (Park, Ko, Jeong, Automatica 47 (2011)) on each delay's split
at tau_j(k). zeta = [z; per j: v_j[k-lo_j], v_j[k-tau_j], v_j[k-hi_j], nu0_j, nu1_j, nu2_j]
(window means, endpoints included; segments absent when lo_j = 0, lo_j = 1 (nu0 exact) or
d12_j = 0). Phi(tau) is affine in the vector tau, so the 2^J vertices of the box suffice.
``jensen``: the same with Jensen's inequality (xi = z, no means). With ONE delay and C_1 = I the
blocks are exactly those of ``criteria.blocks`` (tested), so the d_M figures agree.

Solving and checking: coordinates balanced by exact powers of two (z and each v_j); every block
enters the SDP as Y_b = D_b M_b D_b >= t I (D_b diagonal, powers of two, Jacobi at a previous
solution), LKF blocks normalized by their total trace; ``verify_multidelay`` rebuilds every
block in float64 from the stored matrices and requires, as ``verify.verify_certificate`` does,
lambda_min(Y_b) >= MARGIN_ABS + 64 N eps ||Y_b|| after normalizing the LKF blocks to a largest
eigenvalue of 1, and the necessary condition: spectral radius < 1 at every constant-delay vertex.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from . import criteria, verify
from .analysis import linear_maps_batched
from .multidelay_sdp import jacobi, solve
from .solvers import DIRECT_SOLVERS

#: "wirtinger_fixed": Wirtinger (and an augmented P) on each fixed segment [k - lo_j, k] only,
#: Jensen + reciprocally convex on the ranges: Phi then does not depend on tau (one -Phi block
#: instead of 2^J vertices: much cheaper, but weaker; measured on the default gains' law-A loop
#: it certifies no square box where "wirtinger" certifies rtt <= 4 samples)
CRITERIA = ("jensen", "wirtinger_fixed", "wirtinger")
DEFAULT_CRITERION = "wirtinger"


def _flags(criterion: str) -> tuple[bool, bool]:
    """(Wirtinger on the fixed segments, Wirtinger on the ranges)."""
    if criterion not in CRITERIA:
        raise ValueError(f"unknown criterion {criterion!r}; expected one of {CRITERIA}")
    return criterion != "jensen", criterion == "wirtinger"
#: vertex count above which the exact vertex enumeration is refused (2^J blocks)
MAX_VARYING = 8


@dataclass(frozen=True)
class Delay:
    """One delayed signal v = C z (r, nz), entering through B (nz, r), tau in [lo, hi]."""

    B: np.ndarray
    C: np.ndarray
    lo: int
    hi: int
    name: str = ""

    @property
    def r(self) -> int:
        return self.C.shape[0]


@dataclass(frozen=True)
class MultiDelaySystem:
    A0: np.ndarray
    delays: tuple[Delay, ...]

    @property
    def nz(self) -> int:
        return self.A0.shape[0]

    def scaled(self, sz: np.ndarray, sv: list[np.ndarray]) -> MultiDelaySystem:
        """Coordinates z = diag(sz) z', v_j = diag(sv_j) v_j' (powers of two: exact)."""
        A0 = self.A0 / sz[:, None] * sz[None, :]
        ds = tuple(Delay(d.B / sz[:, None] * s[None, :], d.C / s[:, None] * sz[None, :],
                         d.lo, d.hi, d.name) for d, s in zip(self.delays, sv, strict=True))
        return MultiDelaySystem(A0, ds)


def from_loop(model) -> MultiDelaySystem:
    """The ``lti.loop.LoopModel``'s channels as a MultiDelaySystem."""
    return MultiDelaySystem(np.asarray(model.A0, float),
                            tuple(Delay(np.asarray(c.B, float), np.asarray(c.C, float),
                                        int(c.lo), int(c.hi), c.name) for c in model.channels))


# ----------------------------------------------------------------------------- layout


@dataclass
class _Seg:
    """Selection matrices of one delay's zeta segments (r, N) and its flags."""

    Cz: np.ndarray
    E1: np.ndarray
    Ed: np.ndarray
    E2: np.ndarray
    N0: np.ndarray | None
    N1: np.ndarray | None
    N2: np.ndarray | None


def _layout(sys: MultiDelaySystem, criterion: str) -> tuple[int, list[dict]]:
    """zeta size N and, per delay, the offsets of its segments (None = absent)."""
    off = sys.nz
    out = []
    wf, wr = _flags(criterion)
    for d in sys.delays:
        r = d.r
        seg: dict = {}
        # the order of criteria._blocks_*: x_dm, x_d, x_dM, nu0, nu1, nu2
        names = []
        if d.lo > 0:
            names.append("E1")
        if d.hi > d.lo:
            names += ["Ed", "E2"]
        if wf and d.lo >= 2:
            names.append("N0")
        if wr and d.hi > d.lo:
            names += ["N1", "N2"]
        for nm in names:
            seg[nm] = off
            off += r
        out.append(seg)
    return off, out


def _segments(sys: MultiDelaySystem, criterion: str) -> tuple[int, np.ndarray, list[_Seg]]:
    N, lay = _layout(sys, criterion)
    nz = sys.nz
    E0 = np.zeros((nz, N))
    E0[:, :nz] = np.eye(nz)

    def sel(o, r):
        E = np.zeros((r, N))
        E[:, o:o + r] = np.eye(r)
        return E

    segs = []
    for d, seg in zip(sys.delays, lay, strict=True):
        r = d.r
        Cz = d.C @ E0
        E1 = sel(seg["E1"], r) if "E1" in seg else Cz
        if "Ed" in seg:
            Ed, E2 = sel(seg["Ed"], r), sel(seg["E2"], r)
        else:
            Ed = E2 = E1
        N0 = N1 = N2 = None
        if "N0" in seg:
            N0 = sel(seg["N0"], r)
        elif d.lo == 1:
            N0 = 0.5 * (Cz + E1)
        if "N1" in seg:
            N1, N2 = sel(seg["N1"], r), sel(seg["N2"], r)
        segs.append(_Seg(Cz, E1, Ed, E2, N0, N1, N2))
    return N, E0, segs


_LAST_SEGMENTS: list = [None, None, None]


def _segments_of(sys: MultiDelaySystem, criterion: str):
    """``_segments`` of the last system asked again (the linear maps evaluate the blocks once
    per decision variable on one system: the selection matrices need building once)."""
    if _LAST_SEGMENTS[0] is not sys or _LAST_SEGMENTS[1] != criterion:
        _LAST_SEGMENTS[:] = [sys, criterion, _segments(sys, criterion)]
    return _LAST_SEGMENTS[2]


def variables(criterion: str, sys: MultiDelaySystem) -> list[criteria.VarSpec]:
    """Decision variables: P, then per delay j S1_j, R1_j (lo_j > 0), S2_j, R2_j, X_j
    (hi_j > lo_j)."""
    wf, wr = _flags(criterion)
    nxi = sys.nz + sum(d.r * (wf * (d.lo > 0) + wr * (d.hi > d.lo)) for d in sys.delays)
    v = [criteria.VarSpec("P", (nxi, nxi))]
    for j, d in enumerate(sys.delays):
        r = d.r
        if d.lo > 0:
            v += [criteria.VarSpec(f"S1_{j}", (r, r)), criteria.VarSpec(f"R1_{j}", (r, r))]
        if d.hi > d.lo:
            v += [criteria.VarSpec(f"S2_{j}", (r, r)), criteria.VarSpec(f"R2_{j}", (r, r))]
            xr = 2 * r if wr else r
            v.append(criteria.VarSpec(f"X_{j}", (xr, xr), symmetric=False))
    return v


def positive_vars(criterion: str, sys: MultiDelaySystem) -> list[str]:
    return [v.name for v in variables(criterion, sys) if v.symmetric]


def vertices(sys: MultiDelaySystem) -> list[tuple[int, ...]]:
    """Every corner of the delay box (constant delays keep their single value)."""
    return list(itertools.product(*[(d.lo, d.hi) if d.hi > d.lo else (d.lo,)
                                    for d in sys.delays]))


def blocks(criterion: str, sys: MultiDelaySystem, V: dict, bk) -> dict:
    """Named blocks that must all be positive definite: LKF matrices, one reciprocally convex
    block per varying delay, and -Phi at every vertex of the delay box ("-Phi(tau=...)")."""
    out, Psi, HD, Gm, _ = _pieces(criterion, sys, V, bk)
    P = V["P"]
    if not _flags(criterion)[1]:  # Jensen + reciprocally convex: Phi does not depend on tau
        cross = Gm(vertices(sys)[0]).T @ P @ HD
        out["-Phi"] = bk.sym(-(Psi + cross + bk.tr(cross)))
        return out
    for tau in vertices(sys):
        cross = Gm(tau).T @ P @ HD if _nonzero(P) else 0.0 * Psi
        out[f"-Phi(tau={','.join(map(str, tau))})"] = bk.sym(-(Psi + cross + bk.tr(cross)))
    return out


def _nonzero(M) -> bool:
    """False only for an all-zero numpy value (its terms are skipped: the linear maps evaluate
    the blocks at one basis variable at a time, every other variable zero)."""
    return not isinstance(M, np.ndarray | float | int) or bool(np.any(M))


def _pieces(criterion: str, sys: MultiDelaySystem, V: dict, bk):
    """(LKF and reciprocally convex blocks, Psi, HD, Gm(tau), ranges): Phi(tau) = Psi +
    sym(Gm(tau)' P HD); ``ranges`` lists, per varying delay j (Wirtinger on the ranges), (j,
    xi row offset of its range mean, c_j = (N1_j - N2_j) / 2), dGm/dtau_j = 2 c_j / d12_j in
    those rows."""
    for d in sys.delays:
        if not 0 <= d.lo <= d.hi:
            raise ValueError(f"need 0 <= lo <= hi, got [{d.lo}, {d.hi}] for delay {d.name!r}")
    if sum(d.hi > d.lo for d in sys.delays) > MAX_VARYING:
        raise ValueError(f"more than {MAX_VARYING} varying delays (2^J vertices)")
    N, E0, segs = _segments_of(sys, criterion)
    nz = sys.nz
    wf, wr = _flags(criterion)
    P = V["P"]
    Hp = sys.A0 @ E0
    for d, s in zip(sys.delays, segs, strict=True):
        Hp = Hp + d.B @ s.Ed
    Hy = Hp - E0
    out = {k: V[k] for k in positive_vars(criterion, sys)}
    out = {f"{k}>0": M for k, M in out.items()}
    Psi = np.zeros((N, N))
    HD_rows = [Hy]
    for j, (d, s) in enumerate(zip(sys.delays, segs, strict=True)):
        dv = d.C @ Hy
        W = 0.0
        lo, d12 = d.lo, d.hi - d.lo
        if lo > 0:
            S1, R1 = V[f"S1_{j}"], V[f"R1_{j}"]
            W = W + lo**2 * R1
            T0 = s.Cz - s.E1
            if _nonzero(S1):
                Psi = Psi + s.Cz.T @ S1 @ s.Cz - s.E1.T @ S1 @ s.E1
            if _nonzero(R1):
                Psi = Psi - T0.T @ R1 @ T0
            if wf:
                if _nonzero(R1):
                    T1 = s.Cz + s.E1 - 2 * s.N0
                    Psi = Psi - criteria.wirtinger_factor(lo) * (T1.T @ R1 @ T1)
                HD_rows.append((1.0 / lo) * (s.Cz - s.E1))
        if d12 > 0:
            S2, R2, X = V[f"S2_{j}"], V[f"R2_{j}"], V[f"X_{j}"]
            W = W + d12**2 * R2
            if _nonzero(S2):
                Psi = Psi + s.E1.T @ S2 @ s.E1 - s.E2.T @ S2 @ s.E2
            if wr:
                Om = np.vstack([s.E1 - s.Ed, s.E1 + s.Ed - 2 * s.N1, s.Ed - s.E2,
                                s.Ed + s.E2 - 2 * s.N2])
                Z = np.zeros((d.r, d.r))
                Rt = bk.bmat([[R2, Z], [Z, 3.0 * R2]])
                HD_rows.append((1.0 / d12) * (s.E1 - s.E2))
            else:
                Om = np.vstack([s.E1 - s.Ed, s.Ed - s.E2])
                Rt = R2
            RCC = bk.bmat([[Rt, X], [bk.tr(X), Rt]])
            out[f"RCC_{j}>=0"] = bk.sym(RCC)
            if _nonzero(R2) or _nonzero(X):
                Psi = Psi - Om.T @ RCC @ Om
        if (lo > 0 or d12 > 0) and _nonzero(W):
            Psi = Psi + dv.T @ W @ dv
    HD = np.vstack(HD_rows)
    if _nonzero(P):
        Psi = Psi + HD.T @ P @ HD

    def Gm(tau) -> np.ndarray:
        rows = [E0]
        it = iter(tau)
        for d, s in zip(sys.delays, segs, strict=True):
            t = next(it)
            lo, hi, d12 = d.lo, d.hi, d.hi - d.lo
            if wf and lo > 0:
                rows.append((1.0 / lo) * ((lo + 1) * s.N0 - s.Cz))
            if wr and d12 > 0:
                rows.append((1.0 / d12) * ((t - lo + 1) * s.N1 + (hi - t + 1) * s.N2
                                           - s.E1 - s.Ed))
        return np.vstack(rows)

    assert HD.shape[0] == P.shape[-2] and N >= nz
    ranges, off = [], nz
    for j, (d, s) in enumerate(zip(sys.delays, segs, strict=True)):
        if wf and d.lo > 0:
            off += d.r
        if wr and d.hi > d.lo:
            ranges.append((j, off, 0.5 * (s.N1 - s.N2)))
            off += d.r
    return out, Psi, HD, Gm, ranges


def robust_variables(criterion: str, sys: MultiDelaySystem) -> list[criteria.VarSpec]:
    """``variables`` plus one scalar lam_j per varying delay (``robust_blocks``)."""
    return variables(criterion, sys) + [criteria.VarSpec(f"lam_{j}", (1, 1))
                                        for j, d in enumerate(sys.delays) if d.hi > d.lo]


def robust_blocks(criterion: str, sys: MultiDelaySystem, V: dict, bk) -> dict:
    """One LMI that implies -Phi(tau) > 0 on the whole box ("wirtinger"; numpy or batch backend).

    Phi is affine in tau: with tau_j = mid_j + delta_j d12_j / 2, |delta_j| <= 1,
    Phi(tau) = Phi(mid) + sum_j delta_j sym(a_j b_j'), a_j = c_j' (N, r_j) constant and
    b_j = HD' P E_j (N, r_j) (E_j: the xi rows of delay j's range mean; ``_pieces``). Since
    -delta sym(a b') <= lam a a' + b b' / lam for |delta| <= 1, lam > 0 (Young; for one delay
    this is Petersen's lemma, no loss), the block
        [[-Phi(mid) - sum_j lam_j a_j a_j', B], [B', diag(lam_j I)]] > 0,  B = [b_1 ...],
    (a Schur complement) implies every vertex block of ``blocks``: one block of size N + sum r_j
    instead of 2^J of size N. The vertex blocks stay what is verified."""
    out, Psi, HD, Gm, ranges = _pieces(criterion, sys, V, bk)
    if not ranges:
        return blocks(criterion, sys, V, bk)
    P = V["P"]
    mid = tuple(0.5 * (d.lo + d.hi) for d in sys.delays)
    X = -Psi
    if _nonzero(P):
        cross = Gm(mid).T @ P @ HD
        X = X - (cross + bk.tr(cross))
    Bs, lams = [], []
    for j, off, c in ranges:
        r = c.shape[0]
        lam = V[f"lam_{j}"][..., :1, :1]            # (1, 1), or a stack (k, 1, 1): broadcasts
        X = X - lam * (c.T @ c)
        Bs.append(HD.T @ P[..., :, off:off + r])
        lams.append((lam, r))
    B = np.concatenate(Bs, axis=-1)
    # diag(lam_j I_rj) as a block matrix (np.diag of the same products for one matrix)
    L = bk.bmat([[lam * np.eye(r) if i == j else np.zeros((r, q)) for j, (_, q) in
                  enumerate(lams)] for i, (lam, r) in enumerate(lams)])
    out["-Phi(robust)"] = bk.sym(bk.bmat([[X, B], [bk.tr(B), L]]))
    return out


# ----------------------------------------------------------------------------- the SDP


def linear_maps(criterion: str, sys: MultiDelaySystem):
    """Each block as a linear map of the stacked decision vector (cf. ``analysis.linear_maps``):
    (index [(name, i, j)], {block: (N_b, C_b (N_b^2, nv))})."""
    return linear_maps_batched(variables(criterion, sys),
                               lambda V, bk: blocks(criterion, sys, V, bk))


# ----------------------------------------------------------------------------- verification


@dataclass
class MultiCertificate:
    """A (verified or not) certificate for a MultiDelaySystem. ``values`` and ``block_scales``
    are in the scaled coordinates ``sz``, ``sv`` (see ``MultiDelaySystem.scaled``)."""

    criterion: str
    bands: list[tuple[int, int]]
    certified: bool
    margin: float
    min_slack: float
    t: float = float("nan")
    status: str = ""
    values: dict[str, np.ndarray] = field(default_factory=dict)
    block_scales: dict[str, np.ndarray] = field(default_factory=dict)
    sz: np.ndarray | None = None
    sv: list[np.ndarray] = field(default_factory=list)
    necessary_ok: bool = True
    vertex_max_radius: float = float("nan")
    message: str = ""


def lifted_matrix(sys: MultiDelaySystem, taus: tuple[int, ...]) -> np.ndarray:
    """Companion matrix of z[k+1] = A0 z[k] + sum_j B_j C_j z[k - tau_j] (constant tau) on
    [z[k]; ...; z[k - max tau]]."""
    nz = sys.nz
    D = max(taus) if taus else 0
    M = np.zeros((nz * (D + 1), nz * (D + 1)))
    M[:nz, :nz] = sys.A0
    for d, t in zip(sys.delays, taus, strict=True):
        M[:nz, t * nz:(t + 1) * nz] += d.B @ d.C
    if D > 0:
        M[nz:, :D * nz] = np.eye(D * nz)
    return M


def buffered_matrix(sys: MultiDelaySystem, taus: tuple[int, ...]) -> np.ndarray:
    """The same constant-delay system on [z[k]; per delay j: v_j[k-1], .., v_j[k - tau_j]]
    (nz + sum_j r_j tau_j): only the delayed signals are buffered, not the whole state, so it
    is much smaller than ``lifted_matrix`` (r_j = 1 against nz for the running loop). Both have
    the nonzero eigenvalues of det(lambda I - A0 - sum_j lambda^-tau_j B_j C_j) = 0 (tested)."""
    nz = sys.nz
    n = nz + sum(d.r * int(t) for d, t in zip(sys.delays, taus, strict=True))
    M = np.zeros((n, n))
    M[:nz, :nz] = sys.A0
    off = nz
    for d, t in zip(sys.delays, taus, strict=True):
        r, t = d.r, int(t)
        if t == 0:
            M[:nz, :nz] += d.B @ d.C
            continue
        M[off:off + r, :nz] = d.C                        # v_j[k] enters the buffer
        M[:nz, off + (t - 1) * r:off + t * r] += d.B     # v_j[k - tau_j] drives z
        for i in range(1, t):                            # the buffer shifts
            M[off + i * r:off + (i + 1) * r, off + (i - 1) * r:off + i * r] = np.eye(r)
        off += r * t
    return M


_RADIUS: dict = {}


def corner_radius(sys: MultiDelaySystem, taus: tuple[int, ...]) -> float:
    """Spectral radius of ``lifted_matrix(sys, taus)``, computed on the smaller
    ``buffered_matrix`` (the same nonzero eigenvalues), memoized on the system's matrices and
    the delays (the region search asks the same corners of one loop again and again)."""
    key = (sys.A0.tobytes(), tuple(d.B.tobytes() + d.C.tobytes() for d in sys.delays),
           tuple(int(t) for t in taus))
    if key not in _RADIUS:
        if len(_RADIUS) > 4096:
            _RADIUS.clear()
        _RADIUS[key] = float(np.abs(np.linalg.eigvals(buffered_matrix(sys, taus))).max())
    return _RADIUS[key]


def vertex_radius(sys: MultiDelaySystem) -> float:
    """max spectral radius over the constant delays at the box's corners (necessary: < 1)."""
    return max(corner_radius(sys, t) for t in vertices(sys))


def verify_multidelay(criterion: str, sys: MultiDelaySystem, values: dict,
                      block_scales: dict, sz: np.ndarray, sv: list[np.ndarray],
                      check_necessary: bool = True) -> MultiCertificate:
    """Re-check a certificate in numpy (module docstring): no solver involved."""
    bands = [(d.lo, d.hi) for d in sys.delays]
    specs = variables(criterion, sys)
    missing = [s.name for s in specs if s.name not in values]
    fail = MultiCertificate(criterion, bands, False, float("-inf"), float("-inf"))
    if missing:
        fail.message = f"missing {missing}"
        return fail
    sym = {s.name: s.symmetric for s in specs}
    V = {}
    for k in sym:
        M = np.asarray(values[k], float).reshape([s.shape for s in specs if s.name == k][0])
        V[k] = 0.5 * (M + M.T) if sym[k] else M
    if any(not np.all(np.isfinite(M)) for M in V.values()):
        fail.message = "non-finite matrices"
        return fail
    ss = sys.scaled(np.asarray(sz, float), [np.asarray(s, float) for s in sv])
    bk = criteria.NumpyBackend()

    def scaled(V):
        B = blocks(criterion, ss, V, bk)
        out = {}
        for name, M in B.items():
            D = np.asarray(block_scales.get(name, np.ones(M.shape[0])), float)
            Y = D[:, None] * np.asarray(M, float) * D[None, :]
            out[name] = 0.5 * (Y + Y.T)
        return out

    Y = scaled(V)
    pos = [f"{k}>0" for k in positive_vars(criterion, sys)]
    top = max(float(np.linalg.eigvalsh(Y[k]).max()) for k in pos)
    if not np.isfinite(top) or top <= 0:
        fail.message = "LKF matrices not > 0"
        return fail
    V = {k: M / top for k, M in V.items()}
    Y = scaled(V)
    eps = np.finfo(float).eps
    margin = slack = np.inf
    for M in Y.values():
        lam = float(np.linalg.eigvalsh(M).min())
        delta = verify.MARGIN_ABS + 64 * M.shape[0] * eps * float(np.linalg.norm(M, 2))
        margin, slack = min(margin, lam), min(slack, lam - delta)
    ok = bool(slack >= 0)
    cert = MultiCertificate(criterion, bands, ok, float(margin), float(slack), values=V,
                            block_scales=dict(block_scales), sz=np.asarray(sz, float),
                            sv=[np.asarray(s, float) for s in sv],
                            message="all blocks positive definite with margin" if ok
                            else "a block fails the margin")
    if check_necessary:
        rho = vertex_radius(sys)
        cert.vertex_max_radius = rho
        cert.necessary_ok = bool(rho < 1.0)
        if not cert.necessary_ok:
            cert.certified = False
            cert.message = f"necessary condition violated: vertex radius {rho:.6f} >= 1"
    return cert


def balancing(sys: MultiDelaySystem) -> tuple[np.ndarray, list[np.ndarray]]:
    """Power-of-two scales: z balanced on |A0 - I| + sum |B_j C_j|, then each v_j to unit
    row norm of C_j (in the balanced z)."""
    from .scaling import balancing_scales

    Ad = sum(np.abs(d.B @ d.C) for d in sys.delays) if sys.delays else 0 * sys.A0
    sz = balancing_scales(sys.A0, Ad)
    sv = []
    for d in sys.delays:
        nrm = np.linalg.norm(d.C * sz[None, :], axis=1)
        sv.append(np.exp2(np.round(np.log2(np.where(nrm > 0, nrm, 1.0)))))
    return sz, sv


#: ``analyze``'s modes: "exact" the vertex SDP (2^J blocks) only; "robust" the one-block SDP
#: (``robust_blocks``) only; "robust+exact" the robust SDP first, the vertex SDP where its
#: solution does not verify (the same verdict as "exact", faster where the robust one verifies)
MODES = ("exact", "robust", "robust+exact")


def analyze(sys: MultiDelaySystem, criterion: str = DEFAULT_CRITERION,
            solver: str = DIRECT_SOLVERS[0], passes: int = 3,
            check_necessary: bool = True, mode: str = "robust+exact") -> MultiCertificate:
    """Certify ``sys`` for every delay sequence in its bands: solve the equilibrated SDP
    (re-equilibrating at the solution up to ``passes`` times while the margin is small) and
    re-verify in numpy; certified only if the numpy verification passes (of the vertex blocks,
    whichever SDP of ``MODES`` found the matrices)."""
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; expected one of {MODES}")
    bands = [(d.lo, d.hi) for d in sys.delays]
    rho = float("nan")
    if check_necessary:
        rho = vertex_radius(sys)
        if rho >= 1.0:
            return MultiCertificate(criterion, bands, False, float("nan"), float("nan"),
                                    status="necessary condition fails", necessary_ok=False,
                                    vertex_max_radius=rho,
                                    message=f"constant-delay vertex radius {rho:.6f} >= 1")
    sz, sv = balancing(sys)
    ss = sys.scaled(sz, sv)
    robust = (mode != "exact" and _flags(criterion)[1]
              and sum(d.hi > d.lo for d in sys.delays) >= 2)
    best = None
    if robust:
        best = _passes(criterion, sys, ss, sz, sv, solver, passes, robust=True)
        if not best.certified and mode == "robust+exact":
            best = None
    if best is None:
        best = _passes(criterion, sys, ss, sz, sv, solver, passes, robust=False)
    if best.certified and check_necessary:
        best.vertex_max_radius = rho
        best.necessary_ok = rho < 1.0
    return best


def _passes(criterion, sys, ss, sz, sv, solver, passes, robust) -> MultiCertificate:
    """The SDP (vertex blocks, or with ``robust`` the one-block form) solved up to ``passes``
    times, re-equilibrated at each solution; the best numpy verification of the vertex blocks
    (their Jacobi scales at the solution, when the robust form found it)."""
    bands = [(d.lo, d.hi) for d in sys.delays]
    bk = criteria.NumpyBackend()
    if robust:
        specs = robust_variables(criterion, sys)
        maps = linear_maps_batched(specs, lambda V, b: robust_blocks(criterion, ss, V, b))
    else:
        specs = variables(criterion, sys)
        maps = linear_maps(criterion, ss)
    scales: dict = {}
    best: MultiCertificate | None = None
    for _ in range(max(1, passes)):
        status, t, vals = solve(maps, scales, specs,
                                [f"{k}>0" for k in positive_vars(criterion, sys)], solver)
        if not vals:
            if best is None:
                best = MultiCertificate(criterion, bands, False, float("nan"), float("nan"),
                                        t, status, message="solver returned no point")
            break
        lkf = {k: v for k, v in vals.items() if not k.startswith("lam_")}
        vscales = jacobi(blocks(criterion, ss, lkf, bk)) if robust else scales
        c = verify_multidelay(criterion, sys, lkf, vscales, sz, sv, check_necessary=False)
        c.t, c.status = t, status + (" (robust form)" if robust else "")
        if best is None or (c.certified, c.margin) > (best.certified, best.margin):
            best = c
        if status == "optimal" and (t < -1e-6 or (c.certified and c.margin >= 1e-7)):
            break
        if t < -1e-3:
            break
        scales = jacobi((robust_blocks if robust else blocks)(criterion, ss, vals, bk))
    return best
