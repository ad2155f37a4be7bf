"""Levenberg–Marquardt on reprojection error for the pinhole (analytic Jacobian).

Why this parameterization. With the landmarks' centroid c, Y = R·(X − c) and the centroid at T
in the camera frame,

    u − cx = f·(Y_x + T_x)/(Y_z + T_z) = (m·Y_x + a) / (1 + κ·Y_z),   likewise v with b,

with m = f/T_z (magnification, px/mm), κ = 1/T_z (perspective strength, 1/mm), (a, b) = the
centroid's image offset (px). A face spans little depth, so f and T_z trade off along a curved
valley in (f, T_z) — where an LM in (f, t) crawls (the issue: 10 ms per fit at σ = 1 px) — while
in (m, κ) the image depends on κ almost linearly (κ·Y_z ≈ 0.05) and Gauss–Newton steps go
straight to the bottom. Rotation updates are left-multiplied, R ← exp([ω]×)·R, about the
centroid, so they do not swing the skull around the camera.

Damping: Marquardt's scaling by diag(JᵀJ) (no hand-set weights between radians, px and 1/mm)
with Nielsen's gain-ratio update of λ. The focal prior f = m/κ ∈ [f_min, f_max] is kept by
projection (κ clamped to [m/f_max, m/f_min] after every step); if the result sits on a bound it
is polished with f fixed there (6 parameters: ω, T). A known focal length uses that 6-parameter
model throughout. Robust losses (Huber, Cauchy) by iteratively reweighted least squares.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.linalg.lapack import dposv

from fitting.interface import Intrinsics, SolverResult
from fitting.loss import Loss

EXACT_PX2 = 1e-16  # mean squared residual (px²) below which data count as fitted exactly (1e-8 px RMS)
MAX_ITER = 200  # with the Huber loss valid cases took 128–135 iterations (100 left them unconverged)


class LMOptions(NamedTuple):
    """Options of one LM run: the loss, fixed per-landmark weights (n,) (1/px², e.g. from soft-tissue
    uncertainty; multiplied into the loss's IRLS weights), the iteration cap and the relative tolerance."""

    loss: Loss = Loss()
    weights: np.ndarray | None = None
    max_iter: int = MAX_ITER
    tol: float = 1e-6


class _Run(NamedTuple):
    """The end of one _lm loop: landmarks and parameters there, the accumulated rotation update (4 × 4),
    residuals r (2n,), cost, iterations and why it stopped."""

    Yh: np.ndarray
    p: np.ndarray
    dR: np.ndarray
    r: np.ndarray
    cost: float
    iterations: int
    converged: bool
    message: str


# The Jacobian, factored (both models). Every entry carries 1/D, D the depth term, and
#   du/d(params) = (A0u + pu·A1)/D,  dv/d(params) = (A0v + pv·A1)/D   (pu, pv: projections − principal point)
# with A0u, A0v, A1, the numerators of pu, pv and D itself all linear in (Yx, Yy, Yz, 1), their
# coefficients linear in a few scalars. So one (rows × 4) coefficient matrix C = coef @ _B_*,
# one matmul with the landmarks (homogeneous, Yh = [Y; 1]; see _block), and a few element-wise ops give
# residuals and Jacobian: ~12 numpy calls however many landmarks (a fit is a few hundred µs, and
# the number of numpy calls on these tiny arrays is what costs).
# Free model, params (ω, a, b, m, κ), coef = (m, κ, a, b, 1):
#   A0u = (0, m·Yz, −m·Yy, 1, 0, Yx, 0),  A0v = (−m·Yz, 0, m·Yx, 0, 1, Yy, 0),
#   A1  = (−κ·Yy, κ·Yx, 0, 0, 0, 0, −Yz),  pu·D = m·Yx + a,  pv·D = m·Yy + b,  D = 1 + κ·Yz.
# Fixed f, params (ω, T), coef = (f, f·Tx, f·Ty, Tz, 1):
#   A0u = (0, f·Yz, −f·Yy, f, 0, 0),  A0v = (−f·Yz, 0, f·Yx, 0, f, 0),
#   A1  = (−Yy, Yx, 0, 0, 0, −1),  pu·D = f·(Yx + Tx),  pv·D = f·(Yy + Ty),  D = Yz + Tz.
# Rows of C: 2·k + c for param k, component c (0 = A0u, 1 = A0v); then A1 (npar rows); then pu·D, pv·D, D.
_X, _Yc, _Z, _ONE = 0, 1, 2, 3


def _basis(npar, terms):
    """terms: (coef index, row, column, value): C[row, column] += coef[index]·value."""
    B = np.zeros((5, 3 * npar + 3, 4))
    for i, row, col, v in terms:
        B[i, row, col] += v
    return B.reshape(5, -1)


def _rows(npar):
    a0u = lambda k: 2 * k
    a0v = lambda k: 2 * k + 1
    a1 = lambda k: 2 * npar + k
    return a0u, a0v, a1, 3 * npar, 3 * npar + 1, 3 * npar + 2


_u, _v, _1, _PU, _PV, _D = _rows(7)
_M, _K, _A, _B, _ONE_C = 0, 1, 2, 3, 4  # coef indices, free model
_B_FREE = _basis(7, [
    (_M, _u(1), _Z, 1), (_M, _u(2), _Yc, -1), (_ONE_C, _u(3), _ONE, 1), (_ONE_C, _u(5), _X, 1),
    (_M, _v(0), _Z, -1), (_M, _v(2), _X, 1), (_ONE_C, _v(4), _ONE, 1), (_ONE_C, _v(5), _Yc, 1),
    (_K, _1(0), _Yc, -1), (_K, _1(1), _X, 1), (_ONE_C, _1(6), _Z, -1),
    (_M, _PU, _X, 1), (_A, _PU, _ONE, 1), (_M, _PV, _Yc, 1), (_B, _PV, _ONE, 1),
    (_K, _D, _Z, 1), (_ONE_C, _D, _ONE, 1)])
_u, _v, _1, _PU, _PV, _D = _rows(6)
_F, _FTX, _FTY, _TZ = 0, 1, 2, 3  # coef indices, fixed-f model
_B_FIXED = _basis(6, [
    (_F, _u(1), _Z, 1), (_F, _u(2), _Yc, -1), (_F, _u(3), _ONE, 1),
    (_F, _v(0), _Z, -1), (_F, _v(2), _X, 1), (_F, _v(4), _ONE, 1),
    (_ONE_C, _1(0), _Yc, -1), (_ONE_C, _1(1), _X, 1), (_ONE_C, _1(5), _ONE, -1),
    (_F, _PU, _X, 1), (_FTX, _PU, _ONE, 1), (_F, _PV, _Yc, 1), (_FTY, _PV, _ONE, 1),
    (_ONE_C, _D, _Z, 1), (_TZ, _D, _ONE, 1)])
del _u, _v, _1, _PU, _PV, _D


def _block(B, npar):
    """The same coefficients laid out as (rows, u/v half, 4): row k = (A0u_k | A0v_k), row
    npar + k = (A1_k | A1_k), then (pu·D | pv·D), (D | D). Then C.reshape(2·rows, 4) @ Yh,
    reshaped (rows, 2n) for free, has the u columns then the v columns: already the layout of
    r and Jᵀ, with 2-D ops only (3-D broadcasting costs ~2× per call on these sizes)."""
    B3 = B.reshape(5, 3 * npar + 3, 4)
    B8 = np.zeros((5, 2 * npar + 2, 8))
    for k in range(npar):
        B8[:, k, :4], B8[:, k, 4:] = B3[:, 2 * k], B3[:, 2 * k + 1]
        B8[:, npar + k, :4] = B8[:, npar + k, 4:] = B3[:, 2 * npar + k]
    B8[:, 2 * npar, :4], B8[:, 2 * npar, 4:] = B3[:, 3 * npar], B3[:, 3 * npar + 1]
    B8[:, 2 * npar + 1, :4] = B8[:, 2 * npar + 1, 4:] = B3[:, 3 * npar + 2]
    return B8.reshape(5, -1)


_B8_FREE = _block(_B_FREE, 7)
_B8_FIXED = _block(_B_FIXED, 6)


def _rj_core(Yh, coef, B8, npar, uvf, safe):
    """K = [Jᵀ; r] (npar + 1, 2n): the Jacobian's rows, then the residuals r = (u residuals,
    v residuals), so K·Kᵀ gives JᵀJ, Jᵀr and r·r in one matmul. None if a landmark is at or
    behind the camera (D ≤ 0); safe = D > 0 is known without looking (see _rj_free_h).
    Yh = [Yᵀ; 1] (4, n), uvf = (u observed…, v observed…) minus the principal point."""
    G = ((coef @ B8).reshape(-1, 4) @ Yh).reshape(2 * npar + 2, -1)
    if not safe and _MIN(G[-1]) <= 0:
        return None
    G *= 1.0 / G[-1]
    P = G[-2]  # (2n,): the projections minus the principal point
    K = np.empty((npar + 1, len(P)))
    np.multiply(G[npar:2 * npar], P, out=K[:npar])
    K[:npar] += G[:npar]
    np.subtract(P, uvf, out=K[npar])
    return K


def _rj_free_h(Yh, p, uvf, reach_mm=math.inf):
    """reach_mm: the landmarks' largest distance from their centroid (mm, rotation-invariant), so
    D = 1 + κ·Yz ≥ 1 − κ·reach_mm > 0 needs no look at Yz when κ·reach_mm < 1."""
    a, b, m, k = p.tolist()
    if not (m > 0 and k > 0):
        return None
    return _rj_core(Yh, np.array((m, k, a, b, 1.0)), _B8_FREE, 7, uvf, k * reach_mm < 1.0)


def _rj_fixed_h(Yh, p, uvf, f, reach_mm=math.inf):
    """D = Yz + Tz > 0 is sure when Tz > reach_mm."""
    tx, ty, tz = p.tolist()
    return _rj_core(Yh, np.array((f, f * tx, f * ty, tz, 1.0)), _B8_FIXED, 6, uvf, tz > reach_mm)


_MAX = np.maximum.reduce
_MIN = np.minimum.reduce  # ndarray.min() goes through two Python wrappers: ~3 µs against ~1


def _homog(Y):
    """Y (n, 3) → Yh = [Yᵀ; 1] (4, n)."""
    Yh = np.empty((4, len(Y)))
    Yh[:3] = Y.T
    Yh[3] = 1.0
    return Yh


def _split(K):
    return None if K is None else (K[-1], K[:-1])


def _rj_free(Y, p, uvc):
    """Residuals r = (u residuals, v residuals) (2n,) and the Jacobian as Jᵀ (7, 2n) in
    (ω, a, b, m, κ); uvc = observations minus the principal point; Y (n, 3) = R·(X − c)."""
    return _split(_rj_free_h(_homog(Y), np.asarray(p, float), np.ascontiguousarray(uvc.T).reshape(-1)))


def _rj_fixed(Y, p, uvc, f):
    """Residuals and Jᵀ (6, 2n) in (ω, T) with f fixed, laid out as _rj_free."""
    return _split(_rj_fixed_h(_homog(Y), np.asarray(p, float), np.ascontiguousarray(uvc.T).reshape(-1), f))


def _rodrigues4(w) -> np.ndarray:
    """exp([w]×) as a 4 × 4 homogeneous matrix (it multiplies Yh = [Y; 1]); built from a flat
    tuple (a nested list costs twice as much to convert)."""
    wx, wy, wz = w[:3].tolist()
    th2 = wx * wx + wy * wy + wz * wz
    if th2 < 1e-24:
        a, b = 1.0, 0.0
    else:
        th = math.sqrt(th2)
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / th2
    return np.array((
        1.0 - b * (wy * wy + wz * wz), b * wx * wy - a * wz, b * wx * wz + a * wy, 0.0,
        b * wx * wy + a * wz, 1.0 - b * (wx * wx + wz * wz), b * wy * wz - a * wx, 0.0,
        b * wx * wz - a * wy, b * wy * wz + a * wx, 1.0 - b * (wx * wx + wy * wy), 0.0,
        0.0, 0.0, 0.0, 1.0)).reshape(4, 4)


def make_weighting(loss: Loss, weights: np.ndarray | None):
    """None for plain least squares, else e2 ↦ (per-landmark weights, cost): the loss's IRLS weights
    times fixed per-landmark weights (e.g. 1/variance from soft-tissue uncertainty)."""
    if loss.trivial and weights is None:
        return None
    bw = None if weights is None else np.asarray(weights, float)
    if loss.trivial:
        return lambda e2: (bw, float(bw @ e2))

    def wfun(e2):
        w, rho = loss.weight(e2), loss.rho(e2)
        if bw is None:
            return w, float(rho.sum())
        return w * bw, float(bw @ rho)

    return wfun


def _normal(K, wfun, n):
    """(JᵀWJ, JᵀWr, W, cost) from K = [Jᵀ; r]: one matmul (W = IRLS × fixed weights, if any)."""
    if wfun is None:
        KK = K @ K.T
        return KK[:-1, :-1], KK[:-1, -1], None, float(KK[-1, -1])
    r = K[-1]
    w, cost = wfun(r[:n] ** 2 + r[n:] ** 2)
    KK = (K * np.concatenate((w, w))) @ K.T
    return KK[:-1, :-1], KK[:-1, -1], w, cost


def _lm(Yh, p, rj, project_p, wfun, max_iter, tol):
    """Generic LM loop over (ω, p) on homogeneous landmarks Yh = [Y; 1] (4, n); rj returns K = [Jᵀ; r]
    or None for a point outside the model's domain. Returns (Yh, p, R_update (4 × 4), r, cost,
    iterations, converged, message) as a _Run."""
    Rtot = _EYE4
    n = Yh.shape[1]
    K = rj(Yh, p)
    A, g, _, cost = _normal(K, wfun, n)
    lam, nu = 1e-3, 2.0
    if cost <= EXACT_PX2 * n:  # exact already (a minimal solution on exact data)
        return _Run(Yh, p, Rtot, K[-1], cost, 0, True, "converged")
    for it in range(1, max_iter + 1):
        dg = A.diagonal() * lam
        Ad = A.copy()
        Ad.ravel()[::len(Ad) + 1] += dg
        _, step, info = dposv(Ad, g)
        if info != 0:  # not positive definite at this λ: damp harder
            lam, nu = lam * nu, nu * 2
            if lam > 1e12:
                return _Run(Yh, p, Rtot, K[-1], cost, it, False, "normal equations singular")
            continue
        step = -step
        pred = float(step @ (dg * step - g))  # 2 × the decrease the linear model predicts
        if pred <= 2 * tol * cost:
            # the model promises no relative decrease worth a step: a minimum (checked before
            # paying for the trial evaluation, so a converged start costs one Jacobian)
            return _Run(Yh, p, Rtot, K[-1], cost, it, True, "converged")
        dR = _rodrigues4(step)
        Yn = dR @ Yh
        pn, clamped = project_p(p + step[3:])
        Kn = rj(Yn, pn)
        if Kn is not None:
            An, gn, _, cost_n = _normal(Kn, wfun, n)
        else:
            cost_n = math.inf  # a step through the camera plane is rejected, never believed
        rho = (cost - cost_n) / pred
        if rho > 0:
            small = (cost - cost_n) <= tol * cost and not clamped
            Yh, p, K, A, g, cost = Yn, pn, Kn, An, gn, cost_n
            Rtot = dR @ Rtot
            lam *= max(1 / 3, 1 - (2 * rho - 1) ** 3)
            nu = 2.0
            if small or cost <= EXACT_PX2 * n:  # exact data: done
                return _Run(Yh, p, Rtot, K[-1], cost, it, True, "converged")
            if clamped:  # reached a focal bound: the caller continues with f fixed there
                return _Run(Yh, p, Rtot, K[-1], cost, it, False, "bound")
        elif clamped:  # the step wants out of the focal prior: continue on the bound (the caller checks KKT)
            return _Run(Yh, p, Rtot, K[-1], cost, it, False, "bound")
        else:  # rejected: A and g stay (same point), only λ grows
            lam, nu = lam * nu, nu * 2
            if lam > 1e12:
                # no step helps: a minimum if the Gauss–Newton decrement is negligible
                ok = float(g @ np.linalg.lstsq(A, g, rcond=None)[0]) <= 1e-8 * max(cost, 1e-30)
                why = "converged" if ok else "damping exhausted away from a minimum"
                return _Run(Yh, p, Rtot, K[-1], cost, it, ok, why)
    return _Run(Yh, p, Rtot, K[-1], cost, max_iter, False, f"no convergence in {max_iter} iterations")


_EYE4 = np.eye(4)
_EYE = {6: np.eye(6), 7: np.eye(7)}


def refine(X: np.ndarray, uv: np.ndarray, R0: np.ndarray, t0: np.ndarray, f0: float, cam: Intrinsics,
           opts: LMOptions = LMOptions()) -> SolverResult:
    """Levenberg–Marquardt from the camera (R0 (3, 3), t0 (3,) mm, f0 px) on landmarks X (n, 3) mm
    observed at uv (n, 2) px, inside cam's focal range (a single value: focal length known)."""
    c = X.sum(axis=0) / len(X)
    R = np.asarray(R0, float)
    Yh = _homog((X - c) @ R.T)
    T = R @ c + np.asarray(t0, float)
    n = len(X)
    uvcT = np.concatenate((uv[:, 0] - cam.cx, uv[:, 1] - cam.cy))  # (u…, v…) minus the principal point
    if T[2] <= 0 or _MIN(Yh[2, :n]) + T[2] <= 0:
        return SolverResult(R, T - R @ c, f0, math.inf, math.inf, 0, False, "start has landmarks behind the camera")
    wfun = make_weighting(opts.loss, opts.weights)
    # the landmarks' largest distance from their centroid (+ a margin for rounding drift):
    # rotation-invariant, so it bounds |Yz| at every iterate (see _rj_free_h)
    reach = 1.000001 * math.sqrt(float(_MAX((Yh[:3] * Yh[:3]).sum(axis=0))))
    f_min, f_max = cam.f_min, cam.f_max
    fixed = _Fixed(uvcT, wfun, opts.max_iter, opts.tol, reach)
    if cam.fixed_focal:
        return fixed.run(Yh, T, R, c, f_min, None, 0)[0]
    f = min(max(f0, f_min), f_max)
    its = 0

    def proj(q):  # keep f = m/κ inside the prior
        lo, hi = q[2] / f_max, q[2] / f_min
        if q[3] < lo:
            q[3] = lo
            return q, True
        if q[3] > hi:
            q[3] = hi
            return q, True
        return q, False

    def rj(Yh_, q):
        return _rj_free_h(Yh_, q, uvcT, reach)

    for _release in range(3):  # free → bound → (released if the bound no longer holds) → ...
        p = np.array([f * T[0] / T[2], f * T[1] / T[2], f / T[2], 1.0 / T[2]])
        run = _lm(Yh, p, rj, proj, wfun, opts.max_iter, opts.tol)
        Yh, its = run.Yh, its + run.iterations
        R = run.dR[:3, :3] @ R
        a, b, m, k = run.p
        f = m / k
        T = np.array([a / m, b / m, 1.0 / k])
        if run.message != "bound":
            return SolverResult(R, T - R @ c, f, run.cost, _sse(run.r), its, run.converged, run.message, None)
        bound = "min" if f <= math.sqrt(f_min * f_max) else "max"
        f = f_min if bound == "min" else f_max
        res, Yh, T = fixed.run(Yh, T, R, c, f, bound, its)
        # KKT check: does the cost still fall if f moves inward from the bound? Then release it.
        P = Yh[:3, :n] + T[:, None]
        d = P[:2] / P[2]  # ∂(u, v)/∂f at fixed pose: the column the bound removed
        rb = f * d - uvcT.reshape(2, n)
        wb = 1.0 if opts.weights is None else np.asarray(opts.weights, float)
        g_f = float(((d * rb) * wb).sum())  # ∝ ∂cost/∂f (robust weights left out: a sign test)
        inward = g_f > 0 if bound == "max" else g_f < 0
        if not inward or _release == 2:
            return res
        R, its = res.R, res.iterations
        f = f * (0.999 if bound == "max" else 1.001)
    return res


def _sse(r) -> float:
    return float(r @ r)


class _Fixed(NamedTuple):
    """LM in (ω, T) with f fixed (known focal length, or the prior's bound). At the bound's
    optimal pose the partial in f is the profile cost's total derivative (envelope theorem)."""

    uvcT: np.ndarray
    wfun: object
    max_iter: int
    tol: float
    reach: float

    def run(self, Yh, T, R, c, f, bound, its):
        """(SolverResult, Yh, T) after the fixed-f run from pose (Yh, T, R) about centroid c."""
        uvcT, reach = self.uvcT, self.reach
        run = _lm(Yh, T, lambda Y_, q: _rj_fixed_h(Y_, q, uvcT, f, reach), lambda q: (q, False), self.wfun,
                  self.max_iter, self.tol)
        R = run.dR[:3, :3] @ R
        res = SolverResult(R, run.p - R @ c, f, run.cost, _sse(run.r), its + run.iterations, run.converged,
                           run.message, bound)
        return res, run.Yh, run.p


def fixed_focal_system(X: np.ndarray, uv: np.ndarray, R: np.ndarray, t: np.ndarray, f: float, cx: float, cy: float):
    """The fixed-f model at camera (R, t, f): residuals r (2n,) = (u…, v…) px, Jᵀ (6, 2n) in (ω, T),
    T (3,) the landmarks' centroid in the camera frame (mm) and the observations minus the principal
    point (2n,); r and Jᵀ are None when a landmark is at or behind the camera."""
    c = X.sum(axis=0) / len(X)
    T = R @ c + t
    uvcT = np.concatenate((uv[:, 0] - cx, uv[:, 1] - cy))
    K = _rj_fixed_h(_homog((X - c) @ R.T), T, uvcT, f)
    if K is None:
        return None, None, T, uvcT
    return K[-1], K[:-1], T, uvcT
