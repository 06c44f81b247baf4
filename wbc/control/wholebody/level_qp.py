"""The exact optimum of one level of the whole-body controller, from a working set of its constraints.

A level of :mod:`wbc.control.wholebody.solver` is the convex least-squares QP, in the coordinates u
of the null space of the levels above,

    min ½ ‖M u − r‖²   s.t.   aᵢᵀ u ≤ βᵢ  (every finite side of lower ≤ C (x + Z u) ≤ upper)

with M = R Z scaled (H = Mᵀ M is positive *semi*-definite: a task has fewer rows than the null space
it acts in). Each equality-constrained subproblem (the working rows as equalities) is solved in
least-squares form, by the null-space method on M — u = u_p + N w with N an orthonormal basis of
the null space of the working rows and w the minimum-norm least-squares solution of
(M N) w = r − M u_p — never through the normal equations Mᵀ M, whose condition number is the
square of M's: a level's residual is often a small remainder of a large right-hand side (the
standing humanoid's posture level: 1200 of 7e5), and the squared conditioning there put the
torques 100 N·m from the optimum while every KKT residual looked small. The multipliers come from
Aᵂᵀ μ = −Mᵀ (M u − r) (least squares).

:func:`refine_working_set` starts from a guess of the binding rows — the previous control step's
(they seldom change from one 1 ms step to the next) — and corrects it: a row with a negative
multiplier is dropped, else the most violated row is added, until the KKT conditions hold (primal
feasibility, multipliers ≥ 0, stationarity, each to rounding); then u is an exact minimiser (the KKT
conditions are sufficient for a convex QP) and a row with a positive multiplier is active at every
minimiser. :func:`primal_active_set` is the textbook primal method (Nocedal and Wright, Algorithm
16.3) from a feasible point (a backend's answer made feasible): every iterate stays feasible, each
round moves to the nearest blocking row (added) or drops the row with the most negative multiplier,
so it does not cycle between working sets as guess-and-correct rounds can on degenerate levels.
Both return None when they do not settle within their budget.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lstsq

__all__ = ["LevelRows", "level_rows", "primal_active_set", "refine_working_set"]

FEASIBILITY_TOL = 1e-9
"""Largest violation of a row accepted, relative to the row's own scale (‖aᵢ‖₁ ‖u‖∞, |βᵢ|, 1)."""

MULTIPLIER_TOL = 1e-10
"""Multipliers above −this fraction of the largest (and of the gradient's scale) count as ≥ 0."""

SIGNIFICANT_MULTIPLIER = 1e-8
"""Multipliers below this fraction of the gradient's scale (max(‖g‖∞, ‖H u‖∞, 1)) are reported as 0."""

STATIONARITY_TOL = 1e-8
"""Largest ‖H u + g + A_Wᵀ μ‖∞ accepted, relative to max(‖g‖∞, ‖H u‖∞, 1)."""


class LevelRows:
    """The rows aᵢᵀ u ≤ βᵢ of a level (``A``, ``b``) and, for each, the constraint row it comes from
    (``source``: index into the controller's stacked C) and its side (``side``: +1 upper, −1 lower)."""

    __slots__ = ("A", "b", "source", "side")

    def __init__(self, A: np.ndarray, b: np.ndarray, source: np.ndarray, side: np.ndarray):
        self.A, self.b, self.source, self.side = A, b, source, side

    def indices(self, keys: set[tuple[int, int]]) -> set[int]:
        """The rows of these (source, side) keys that this level has."""
        return {
            i
            for i, key in enumerate(zip(self.source.tolist(), self.side.tolist(), strict=True))
            if key in keys
        }

    def keys(self, rows) -> set[tuple[int, int]]:
        """The (source, side) keys of these rows."""
        return {(int(self.source[i]), int(self.side[i])) for i in rows}


def level_rows(
    CZ: np.ndarray, lower: np.ndarray, upper: np.ndarray, source: np.ndarray, big: float
) -> LevelRows:
    """Every finite side of ``lower ≤ CZ u ≤ upper`` as a row aᵢᵀ u ≤ βᵢ (bounds beyond ``big`` are
    absent); ``source`` numbers the rows of CZ in the controller's stacked constraints."""
    fin_u, fin_l = upper < big, lower > -big
    A = np.vstack([CZ[fin_u], -CZ[fin_l]])
    b = np.concatenate([upper[fin_u], -lower[fin_l]])
    src = np.concatenate([source[fin_u], source[fin_l]])
    side = np.concatenate([np.ones(int(fin_u.sum()), dtype=int), -np.ones(int(fin_l.sum()), dtype=int)])
    return LevelRows(A, b, src, side)


def _lstsq(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minimum-norm least-squares solution (rank-revealing QR; relative threshold 1e-13)."""
    if a.size == 0:
        return np.zeros(a.shape[1] if b.ndim == 1 else (a.shape[1], b.shape[1]))
    return lstsq(a, b, cond=1e-13, lapack_driver="gelsy", check_finite=False)[0]


def _eqp(M: np.ndarray, r: np.ndarray, A_w: np.ndarray, b_w: np.ndarray) -> np.ndarray:
    """min ½ ‖M u − r‖² s.t. A_w u = b_w (minimum-norm u), by the null-space method on M."""
    n = M.shape[1]
    if A_w.shape[0] == 0:
        return _lstsq(M, r)
    _, sv, vt = np.linalg.svd(A_w, full_matrices=True)
    top = float(sv.max()) if sv.size else 0.0
    rank = int((sv > 1e-12 * top).sum()) if top > 0 else 0
    u_p = _lstsq(A_w, b_w) if rank else np.zeros(n)
    null = vt[rank:].T
    if null.shape[1] == 0:
        return u_p
    return u_p + null @ _lstsq(M @ null, r - M @ u_p)


def _multipliers(M, r, A_w, u) -> tuple[np.ndarray, np.ndarray, float]:
    """(gradient Mᵀ (M u − r), μ of Aᵂᵀ μ = −gradient by least squares, the gradient's scale
    max(‖Mᵀ r‖∞, ‖Mᵀ M u‖∞, 1))."""
    mu = M.T @ (M @ u)
    mr = M.T @ r
    grad = mu - mr
    scale = max(1.0, float(np.abs(mr).max(initial=0.0)), float(np.abs(mu).max(initial=0.0)))
    return grad, (_lstsq(A_w.T, -grad) if A_w.shape[0] else np.zeros(0)), scale


def _release_negative(mult, idx, work: set, mscale: float) -> bool:
    """Drop from ``work`` the working row with the most negative multiplier, if one is below
    −:data:`MULTIPLIER_TOL` × ``mscale``; whether one was dropped."""
    if not idx.size:
        return False
    worst = int(np.argmin(mult))
    if mult[worst] < -MULTIPLIER_TOL * mscale:
        work.discard(int(idx[worst]))
        return True
    return False


def _row_scale(row_norm, b, u) -> np.ndarray:
    """Each row's scale for its violation: max(‖aᵢ‖₁ ‖u‖∞, |βᵢ|, 1)."""
    return np.maximum(np.maximum(row_norm * max(1.0, float(np.abs(u).max(initial=0.0))), np.abs(b)), 1.0)


def _settle(M, r, rows, idx, u, mult, grad, mscale):
    """The KKT verdict of a point with no negative multiplier left: (u, multipliers, rows) or None."""
    A = rows.A
    stat = grad + (A[idx].T @ mult if idx.size else 0.0)
    if float(np.abs(stat).max(initial=0.0)) > STATIONARITY_TOL * mscale:
        return None
    full = np.zeros(rows.b.size)
    full[idx] = np.where(mult > SIGNIFICANT_MULTIPLIER * mscale, mult, 0.0)
    return u, full


def refine_working_set(
    M: np.ndarray, r: np.ndarray, rows: LevelRows, work: set[int], max_rounds: int
) -> tuple[np.ndarray, np.ndarray, set[int], int] | None:
    """(u, multipliers of every row, working set, rounds) of the level's exact minimiser, or None.

    Args:
        M, r: the level's least-squares matrix and right-hand side (½ ‖M u − r‖²).
        rows: its constraint rows (:func:`level_rows`).
        work: the first working set (row indices), e.g. the previous step's binding rows.
        max_rounds: the budget of equality-constrained solves.
    """
    A, b = rows.A, rows.b
    nr = b.size
    work = {i for i in work if 0 <= i < nr}
    row_norm = np.abs(A).sum(axis=1) if nr else np.zeros(0)
    for rounds in range(1, max_rounds + 1):
        idx = np.array(sorted(work), dtype=int)
        u = _eqp(M, r, A[idx], b[idx])
        if not np.isfinite(u).all():
            return None
        grad, mult, mscale = _multipliers(M, r, A[idx], u)
        if _release_negative(mult, idx, work, mscale):
            continue
        if nr:
            viol = (A @ u - b) / _row_scale(row_norm, b, u)
            worst = int(np.argmax(viol))
            if viol[worst] > FEASIBILITY_TOL:
                if worst in work:  # a held row violated: the solve lost accuracy
                    return None
                work.add(worst)
                continue
        out = _settle(M, r, rows, idx, u, mult, grad, mscale)
        return None if out is None else (out[0], out[1], work, rounds)
    return None


def primal_active_set(
    M: np.ndarray, r: np.ndarray, rows: LevelRows, u0: np.ndarray, max_rounds: int
) -> tuple[np.ndarray, np.ndarray, set[int], int] | None:
    """(u, multipliers of every row, working set, rounds) of the level's exact minimiser from the
    feasible point ``u0``, or None (``u0`` infeasible, a non-finite solve, or the budget spent)."""
    A, b = rows.A, rows.b
    nr = b.size
    u = np.array(u0, dtype=float)
    row_norm = np.abs(A).sum(axis=1) if nr else np.zeros(0)
    gap = (b - A @ u) / _row_scale(row_norm, b, u) if nr else np.zeros(0)
    if nr and gap.min() < -FEASIBILITY_TOL:
        return None
    work = set(np.flatnonzero(gap <= FEASIBILITY_TOL).tolist()) if nr else set()
    for rounds in range(1, max_rounds + 1):
        idx = np.array(sorted(work), dtype=int)
        p = _eqp(M, r - M @ u, A[idx], np.zeros(idx.size))
        if not np.isfinite(p).all():
            return None
        if float(np.abs(p).max(initial=0.0)) <= 1e-12 * max(1.0, float(np.abs(u).max(initial=0.0))):
            grad, mult, mscale = _multipliers(M, r, A[idx], u)
            if _release_negative(mult, idx, work, mscale):
                continue
            out = _settle(M, r, rows, idx, u, mult, grad, mscale)
            return None if out is None else (out[0], out[1], work, rounds)
        alpha, block = 1.0, -1
        if nr:
            ap = A @ p
            cand = np.flatnonzero(ap > 1e-14 * row_norm * max(1.0, float(np.abs(p).max())))
            cand = cand[~np.isin(cand, idx)]
            if cand.size:
                ratios = np.maximum(b[cand] - A[cand] @ u, 0.0) / ap[cand]
                j = int(np.argmin(ratios))
                if ratios[j] < 1.0:
                    alpha, block = float(ratios[j]), int(cand[j])
        u = u + alpha * p
        if block >= 0:
            work.add(block)
    return None
