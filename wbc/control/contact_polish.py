"""The active-set polish of the contact QP (Q1): its exact optimum from a working set of constraints.

Every constraint of (Q1) (:mod:`wbc.control.contact_qp_problem`) is written aᵢᵀ Γ ≤ βᵢ: the cone
rows G Γ ≤ u, then Γ ≤ upper and −Γ ≤ −lower for the finite limits. :func:`polish_working_set` refines a
working set (ProxSuite's active set, or the previous control step's) by primal active-set rounds,
each one equality-constrained KKT solve (:func:`working_set_kkt`: the Schur complement of H, on
the independent rows by a pivoted QR when the rows are dependent), until the KKT conditions
of the convex QP hold: then Γ is its exact optimum. :func:`row_key` and :func:`violated_rows` let
the controller reuse a working set from one step to the next.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from wbc.control.contact_qp_problem import FEASIBILITY_TOL, ContactQPMatrices
from wbc.util import linalg

__all__ = ["polish_working_set", "row_key", "violated_rows", "working_set_kkt"]


def polish_working_set(
    mats: ContactQPMatrices, tau, duals, n_in, max_rounds: int = 30, initial=None
) -> tuple[np.ndarray, set, int] | None:
    """The exact optimum by an active-set refinement started at ProxSuite's active set, or None.

    Every constraint is written aᵢᵀ Γ ≤ βᵢ (cone rows G Γ ≤ u, Γ ≤ upper, −Γ ≤ −lower). The first
    working set holds the rows with a positive ProxSuite multiplier or at their bound (1e-7
    relative). Each round solves min ½ Γᵀ H Γ + gᵀ Γ with the working rows as equalities (one KKT
    system; least squares when rows are dependent), then drops the row with the most negative
    multiplier, or else adds the most violated row; it stops when the KKT conditions hold —
    primal feasible (1e-9 relative), multipliers ≥ 0 (1e-9 of the largest), stationary (1e-8
    relative) — and returns (Γ, working set, rounds): Γ is the exact optimum of the convex QP.
    None if it does not settle within ``max_rounds``. ``initial`` (a set of row indices) replaces
    the first working set (the controller passes the previous step's, without ProxSuite).
    """
    H, g, G, u, lower, upper = mats.H, mats.g, mats.G, mats.u, mats.lower, mats.upper
    k = g.size
    fin_u, fin_l = np.flatnonzero(np.isfinite(upper)), np.flatnonzero(np.isfinite(lower))
    eye = np.eye(k)
    a_all = np.vstack((G, eye[fin_u], -eye[fin_l]))
    b_all = np.concatenate((u, upper[fin_u], -lower[fin_l]))
    scale_t = max(1.0, float(np.abs(tau).max(initial=0.0)))
    row_scale = np.maximum(np.abs(a_all).sum(axis=1) * scale_t, np.abs(b_all))
    row_scale = np.maximum(row_scale, 1.0)
    zin = duals[:n_in] if duals.size >= n_in else np.zeros(n_in)
    zbox = duals[n_in : n_in + k] if duals.size >= n_in + k else np.zeros(k)
    z_all = np.concatenate((zin, np.maximum(zbox[fin_u], 0.0), np.maximum(-zbox[fin_l], 0.0)))
    gap = b_all - a_all @ tau
    if initial is None:
        work = set(np.flatnonzero((z_all > 1e-12) | (gap <= 1e-7 * row_scale)).tolist())
    else:
        work = {int(i) for i in initial if 0 <= i < b_all.size}
    gscale = max(1.0, float(np.abs(g).max(initial=0.0)))
    try:
        lh = linalg.cholesky_lower(H)
    except linalg.NotPositiveDefinite:
        lh = None
    x_free = mats.ideal if lh is None else linalg.cho_solve(lh, -g)  # the unconstrained minimiser
    exact = False  # True: this round's KKT system by least squares (after a Schur round failed)
    for rounds in range(1, max_rounds + 1):
        idx = np.array(sorted(work), dtype=int)
        na = idx.size
        if na == 0:
            if lh is None:
                return None
            x, mult = x_free, np.zeros(0)
        else:
            x, mult = working_set_kkt(H, g, None if exact else lh, x_free, a_all[idx], b_all[idx])
        if not np.isfinite(x).all():
            if not exact:
                exact = True
                continue
            return None
        if na:
            mtol = 1e-9 * max(float(np.abs(mult).max()), 1e-300)
            worst = int(np.argmin(mult))
            if mult[worst] >= -mtol and mult[worst] < 0 and lh is not None:
                # a wrong-sign multiplier below the relative tolerance still matters when its row
                # holds x along the flat ε-directions of H: the first-order move of x on dropping
                # it, H⁻¹ aᵢ μᵢ, decides (largest move first)
                neg = np.flatnonzero(mult < 0)
                move = np.abs(linalg.cho_solve(lh, a_all[idx[neg]].T * mult[neg])).max(axis=0)
                worst = int(neg[np.argmax(move)])
                if move.max() <= 1e-9 * max(1.0, float(np.abs(x).max())):
                    worst = -1
            if worst >= 0 and mult[worst] < 0 and (mult[worst] < -mtol or lh is not None):
                work.discard(int(idx[worst]))
                exact = False
                continue
        viol = (a_all @ x - b_all) / row_scale
        worst = int(np.argmax(viol)) if viol.size else -1
        if viol.size and viol[worst] > FEASIBILITY_TOL:
            if worst in work:  # a held row violated: the solve was inaccurate
                if not exact:
                    exact = True
                    continue
                return None
            work.add(worst)
            exact = False
            continue
        grad = H @ x + g + (a_all[idx].T @ mult if na else 0.0)
        if float(np.abs(grad).max()) > 1e-8 * max(gscale, float(np.abs(H @ x).max())):
            if not exact:
                exact = True
                continue
            return None
        return np.minimum(np.maximum(x, lower), upper), work, rounds
    return None


def row_key(mats: ContactQPMatrices) -> tuple:
    """What the row indices of :func:`polish_working_set` depend on: cone rows and finite bounds."""
    return (mats.G.shape[0], np.isfinite(mats.upper).tobytes(), np.isfinite(mats.lower).tobytes())


def violated_rows(mats: ContactQPMatrices, tau) -> set:
    """Row indices (as in :func:`polish_working_set`) of the constraints ``tau`` violates."""
    fin_u, fin_l = np.isfinite(mats.upper), np.isfinite(mats.lower)
    n_in = mats.G.shape[0]
    gap_c = mats.G @ tau - mats.u if n_in else np.zeros(0)
    hi = (tau - mats.upper)[fin_u]
    lo = (mats.lower - tau)[fin_l]
    return set(np.flatnonzero(np.concatenate((gap_c, hi, lo)) > 0).tolist())


def working_set_kkt(H, g, lh, x_free, A, b) -> tuple[np.ndarray, np.ndarray]:
    """(x, μ) of min ½ xᵀHx + gᵀx s.t. A x = b: by the Schur complement S = A H⁻¹ Aᵀ = YᵀY
    (Y = L_H⁻¹ Aᵀ) when S is well conditioned — S μ = A x_free − b, x = x_free − L_H⁻ᵀ Y μ, plus one
    step of iterative refinement —, else (dependent rows) on the independent rows alone, chosen by a
    QR factorisation of Y with column pivoting (Y Π = Q R; the rows whose |R_jj| exceed
    :data:`DEPENDENT_ROWS` of |R_00|), μ = 0 on the others (:func:`_independent_rows_kkt`); when
    ``lh`` is None (H not positive definite) the least-squares solution of the full KKT system."""
    if lh is not None:
        y = linalg.tri_solve(lh, A.T, lower=True)
        try:
            ls = linalg.cholesky_lower(y.T @ y)
            if linalg.triangular_rcond(ls, lower=True) > 1e-7:
                mult = linalg.cho_solve(ls, A @ x_free - b)
                x = x_free - linalg.tri_solve(lh, y @ mult, lower=True, trans=True)
                # one step of iterative refinement on the KKT residual (same factors)
                r1 = -g - H @ x - A.T @ mult
                r2 = b - A @ x
                dfree = linalg.cho_solve(lh, r1)
                dmult = linalg.cho_solve(ls, A @ dfree - r2)
                x = x + dfree - linalg.tri_solve(lh, y @ dmult, lower=True, trans=True)
                return x, mult + dmult
        except linalg.NotPositiveDefinite:
            pass
        return _independent_rows_kkt(H, g, lh, x_free, A, b, y)
    k, na = g.size, b.size
    kkt = np.zeros((k + na, k + na))
    kkt[:k, :k] = H
    kkt[:k, k:] = A.T
    kkt[k:, :k] = A
    sol, *_ = np.linalg.lstsq(kkt, np.concatenate((-g, b)), rcond=1e-14)
    return sol[:k], sol[k:]


DEPENDENT_ROWS = 1e-7
"""A working row is dependent on the others when its pivoted-QR diagonal |R_jj| of Y = L_H⁻¹ Aᵀ is
at most this fraction of the largest (Y's columns are the rows in the metric of H)."""


def _independent_rows_kkt(H, g, lh, x_free, A, b, y) -> tuple[np.ndarray, np.ndarray]:
    """:func:`working_set_kkt` on the independent rows of A (Y = L_H⁻¹ Aᵀ given): Y Π = Q R by
    LAPACK's dgeqp3, r the rows with |R_jj| > DEPENDENT_ROWS · |R_00|, S_r = R_rᵀ R_r. Dependent
    rows get μ = 0; x satisfies them when b is consistent (the polish checks it)."""
    na = b.size
    qr, jpvt, _, _, info = _geqp3(y)
    mult = np.zeros(na)
    if info != 0:
        return np.full_like(x_free, np.nan), mult
    diag = np.abs(np.diagonal(qr))
    if diag.size == 0 or not diag[0] > 0.0:
        return x_free.copy(), mult
    r = int(np.count_nonzero(diag > DEPENDENT_ROWS * diag[0]))
    keep = jpvt[:r] - 1
    rr = np.triu(qr[:r, :r])
    yk, ak, bk = y[:, keep], A[keep], b[keep]
    try:
        mk = _rtr_solve(rr, ak @ x_free - bk)
        x = x_free - linalg.tri_solve(lh, yk @ mk, lower=True, trans=True)
        # one step of iterative refinement on the KKT residual of the kept rows
        r1 = -g - H @ x - ak.T @ mk
        r2 = bk - ak @ x
        dfree = linalg.cho_solve(lh, r1)
        dm = _rtr_solve(rr, ak @ dfree - r2)
        x = x + dfree - linalg.tri_solve(lh, yk @ dm, lower=True, trans=True)
    except linalg.NotPositiveDefinite:
        return np.full_like(x_free, np.nan), mult
    mult[keep] = mk + dm
    return x, mult


def _rtr_solve(rr, rhs):
    """(RᵀR)⁻¹ rhs for an upper-triangular R."""
    return linalg.tri_solve(rr, linalg.tri_solve(rr, rhs, lower=False, trans=True), lower=False)


def _geqp3(a):
    """LAPACK dgeqp3 (QR with column pivoting) of a copy of ``a``: (QR factors, 1-based pivots,
    τ, work, info)."""
    return lapack.dgeqp3(np.array(a, dtype=float, order="F"))
