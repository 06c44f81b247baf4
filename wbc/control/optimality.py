"""KKT checks of the QP controllers' answers, from the problem data alone.

A controller's result says what it solved (``status``, ``polished``); the functions here check
it independently of the solver that produced it. No multiplier is taken from a solver: for every
inequality row aᵢᵀ x ≤ βᵢ a multiplier zᵢ ≥ 0 (and for every equality row one of either sign) is
fitted so as to minimise the stationarity residual and the complementarity together (a
bound-constrained least-squares problem, ``scipy.optimize.lsq_linear``), so a point that is not
optimal cannot be declared optimal by multipliers chosen for it.

Two problems are checked:

* the convex QP ``min ½ xᵀ H x + gᵀ x`` s.t. ``G x ≤ u``, ``lower ≤ x ≤ upper`` — the contact QP
  (Q1) of :mod:`wbc.control.contact_qp_problem`: :func:`qp_kkt`;
* the lexicographic problem of the ``qp`` controller (:mod:`wbc.control.qp`): first
  f₁ = ½ ‖P x − p‖² over the box (or the equality P x = p with ``exact_force``), then
  f₂ = ½ xᵀ H₂ x + g₂ᵀ x among the minimisers of f₁: :func:`lexicographic_kkt`. The minimisers of
  f₁ share P x, and a torque whose primary multiplier is not zero stays at its limit on all of
  them, so the second level is the QP in f₂ with P x fixed and those torques fixed.

The residuals (qpsolvers' ``Solution`` names, here relative and dimensionless). With the row
scales sᵢ = max(1, |βᵢ|, |aᵢ|ᵀ|x|) (for a torque limit: the limit, at least 1 N·m) and the
gradient scale σ = max(‖H‖∞ ‖x‖∞, ‖g‖∞):

* primal residual: maxᵢ (aᵢᵀ x − βᵢ)⁺ / sᵢ; with an equality P x = p, also
  ‖P x − p‖∞ / max(‖P‖∞ ‖x‖∞, ‖p‖∞);
* dual residual: ‖H x + g + Aᵀ z‖∞ / σ at the multipliers z ≥ 0 that minimise
  ‖(H x + g + Aᵀ z) / σ‖² + Σᵢ (zᵢ ‖aᵢ‖ / σ · (βᵢ − aᵢᵀ x) / sᵢ)² — the second sum is the relative
  complementarity, so a row far from its bound cannot carry a multiplier for free;
* duality gap: |xᵀ H x + gᵀ x + βᵀ z| / max(|xᵀ H x|, |gᵀ x|, |βᵀ z|), the gap of the Lagrangian
  dual at (x, z) (with exact stationarity it is the complementarity Σ zᵢ (βᵢ − aᵢᵀ x)).

A point is optimal to ``tol`` when all three are at most ``tol`` (every level, for the
lexicographic problem). Directions in which the objective is nearly flat (eigenvalues of H
below ``tol`` of its largest: the ε-directions of both controllers) are determined only to that
accuracy: a point moved along them by less than about ``tol`` / ε relative still passes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from wbc.exceptions import WbcError

__all__ = [
    "DEFAULT_TOL",
    "CheckableProblem",
    "LazyProblem",
    "OptimalityCheck",
    "UnstatedProblem",
    "lexicographic_kkt",
    "not_checkable",
    "qp_kkt",
]

DEFAULT_TOL = 1e-6
"""Default relative tolerance of :meth:`wbc.control.solution.SolutionBase.is_optimal`."""

_TINY = 1e-300


@dataclass(frozen=True, slots=True)
class OptimalityCheck:
    """The KKT residuals of one solution (module doc; relative residuals are dimensionless).

    Attributes:
        optimal: every residual at most ``tol``.
        primal_residual: largest relative constraint violation (torque limits, cone rows, the
            force equality of ``exact_force``).
        dual_residual: relative stationarity residual at the best admissible multipliers (the
            largest over the levels of a lexicographic problem).
        duality_gap: relative duality gap at those multipliers (largest over the levels).
        limit_violation: largest violation of the torque limits (N or N·m, ≥ 0).
        cone_violation: largest violation of the contact cone rows (N, ≥ 0; 0 without cones).
        force_residual: ‖force − force_desired‖ (N or N·m); not a condition of optimality (the
            force error is what the QP minimises under the limits), except through the equality
            of ``exact_force``.
        tol: the tolerance of the check.
        reason: what fails (empty when optimal).
    """

    optimal: bool
    primal_residual: float
    dual_residual: float
    duality_gap: float
    limit_violation: float
    cone_violation: float
    force_residual: float
    tol: float
    reason: str = ""


def not_checkable(
    reason: str, tol: float, *, force_residual: float = float("nan"), limit_violation: float = float("nan")
) -> OptimalityCheck:
    """The check of a solution without a well-defined problem (non-finite input, redundant contacts)."""
    nan = float("nan")
    return OptimalityCheck(False, nan, nan, nan, limit_violation, nan, force_residual, tol, reason)


class CheckableProblem(Protocol):
    """What a result keeps of its step's problem: the torque limits in use and the KKT check."""

    lower: np.ndarray
    upper: np.ndarray

    def check(self, tau: np.ndarray, tol: float, *, force_residual: float = ...) -> OptimalityCheck: ...


class LazyProblem:
    """A problem built on its first check (``build``: a zero-argument callable), for the steps that
    did not need its matrices (the ideal torques within every constraint)."""

    __slots__ = ("lower", "upper", "_build", "_problem")

    def __init__(self, lower: np.ndarray, upper: np.ndarray, build: Callable[[], CheckableProblem]):
        self.lower, self.upper, self._build, self._problem = lower, upper, build, None

    def check(self, tau, tol: float, *, force_residual: float = float("nan")) -> OptimalityCheck:
        if self._problem is None:
            try:
                self._problem = self._build()
            except (WbcError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
                return not_checkable(
                    f"the problem could not be built: {exc}",
                    tol,
                    force_residual=force_residual,
                    limit_violation=_limit_violation(self.lower, self.upper, tau),
                )
            self._build = None
        return self._problem.check(tau, tol, force_residual=force_residual)


class UnstatedProblem:
    """The torque limits of a step whose QP is not defined, and why (:func:`not_checkable`)."""

    __slots__ = ("lower", "upper", "reason")

    def __init__(self, lower: np.ndarray, upper: np.ndarray, reason: str):
        self.lower, self.upper, self.reason = lower, upper, reason

    def check(self, tau, tol: float, *, force_residual: float = float("nan")) -> OptimalityCheck:
        return not_checkable(
            self.reason,
            tol,
            force_residual=force_residual,
            limit_violation=_limit_violation(self.lower, self.upper, tau),
        )


def _finite(*arrays) -> bool:
    return all(np.isfinite(a).all() for a in arrays if a is not None)


def _inf_norm(a: np.ndarray) -> float:
    """‖a‖∞ of a matrix (largest absolute row sum) or of a vector."""
    if a.ndim == 2:
        return float(np.abs(a).sum(axis=1).max(initial=0.0))
    return float(np.abs(a).max(initial=0.0))


class _Rows:
    """Inequality rows aᵢᵀ x ≤ βᵢ as columns ``cols`` (k × n, the aᵢ) with β, the row scales
    sᵢ = max(1, |βᵢ|, |aᵢ|ᵀ|x|) and the relative slacks (βᵢ − aᵢᵀ x) / sᵢ (< 0: violated)."""

    __slots__ = ("cols", "beta", "rel_slack")

    def __init__(self, cols: np.ndarray, beta: np.ndarray, x: np.ndarray):
        self.cols, self.beta = cols, beta
        ax = cols.T @ x
        scale = np.maximum(np.maximum(1.0, np.abs(beta)), np.abs(cols).T @ np.abs(x))
        self.rel_slack = (beta - ax) / scale

    @classmethod
    def box(cls, lower, upper, x, skip=()):
        """The finite limits as rows: x_i ≤ upper_i, then −x_i ≤ −lower_i (torques in ``skip`` left out)."""
        k = x.size
        keep = np.ones(k, dtype=bool)
        keep[list(skip)] = False
        fin_u = np.flatnonzero(np.isfinite(upper) & keep)
        fin_l = np.flatnonzero(np.isfinite(lower) & keep)
        cols = np.zeros((k, fin_u.size + fin_l.size))
        cols[fin_u, np.arange(fin_u.size)] = 1.0
        cols[fin_l, fin_u.size + np.arange(fin_l.size)] = -1.0
        return cls(cols, np.concatenate((upper[fin_u], -lower[fin_l])), x)

    def join(self, other: _Rows) -> _Rows:
        out = object.__new__(_Rows)
        out.cols = np.hstack((self.cols, other.cols))
        out.beta = np.concatenate((self.beta, other.beta))
        out.rel_slack = np.concatenate((self.rel_slack, other.rel_slack))
        return out

    @property
    def primal(self) -> float:
        return float(np.maximum(-self.rel_slack, 0.0).max(initial=0.0))


def _fit(grad, scale, free, beta_free, rows: _Rows, xhx: float, gx: float, xmax: float):
    """The multipliers of  grad + F ν + Σ zᵢ aᵢ = 0  (ν free, z ≥ 0) that minimise the relative
    dual residual² + the relative complementarity² (Σ ((zᵢ ‖aᵢ‖ / scale) · slackᵢ/sᵢ)²).

    Returns (dual residual, duality gap, z): the residuals relative (module doc), z in the units
    of ``grad`` per unit of aᵢᵀ x. Equality columns F are eliminated by projecting onto the
    orthogonal complement of their range (an SVD), then ν is their least-squares fit.
    """
    s = max(scale, _TINY)
    r0 = grad / s
    q = None
    if free.shape[1]:
        u, sv, _ = np.linalg.svd(free, full_matrices=False)
        q = u[:, sv > 1e-12 * sv[0]] if sv.size and sv[0] > 0.0 else None

    def perp(a):
        return a if q is None else a - q @ (q.T @ a)

    cols = rows.cols
    n = cols.shape[1]
    if n:
        norms = np.linalg.norm(cols, axis=0)
        norms[norms == 0.0] = 1.0
        unit = cols / norms
        system = np.vstack((perp(unit), np.diag(rows.rel_slack)))
        rhs = np.concatenate((-perp(r0), np.zeros(n)))
        from scipy.optimize import lsq_linear  # (on first check: scipy.optimize takes ~0.1 s to load)

        y = np.maximum(lsq_linear(system, rhs, bounds=(0.0, np.inf), method="bvls", tol=1e-14).x, 0.0)
        res = r0 + unit @ y
        z = y * s / norms
    else:
        res, z = r0, np.zeros(0)
    bz = float(rows.beta @ z) if n else 0.0
    if free.shape[1]:
        nu = np.linalg.lstsq(free, -res, rcond=1e-12)[0]
        res = res + free @ nu
        bz += float(beta_free @ nu) * s
    dual = float(np.abs(res).max(initial=0.0))
    # (the bounds' scale in the denominator too: at x = 0 on a zero limit every other term is 0
    # and a rounding-level multiplier of a far bound would otherwise make the gap 1)
    bmax = float(np.abs(rows.beta).max(initial=0.0)) if n else 0.0
    gap = abs(xhx + gx + bz) / max(abs(xhx), abs(gx), abs(bz), s * max(xmax, bmax), _TINY)
    return dual, gap, z


def _limit_violation(lower, upper, x) -> float:
    return max(float((lower - x).max(initial=0.0)), float((x - upper).max(initial=0.0)), 0.0)


def qp_kkt(
    H, g, G, u, lower, upper, x, tol: float, *, force_residual: float = float("nan")
) -> OptimalityCheck:
    """The KKT check of x for ``min ½ xᵀ H x + gᵀ x`` s.t. ``G x ≤ u``, ``lower ≤ x ≤ upper``."""
    x = np.asarray(x, dtype=float)
    if not _finite(H, g, G, u, x):
        return not_checkable("the problem or the torques are not finite", tol, force_residual=force_residual)
    k = x.size
    rows = _Rows.box(lower, upper, x)
    n_c = G.shape[0]
    if n_c:
        rows = _Rows(G.T, u, x).join(rows)
    hx = H @ x
    scale = max(_inf_norm(H) * _inf_norm(x), _inf_norm(g))
    dual, gap, _ = _fit(
        hx + g, scale, np.zeros((k, 0)), np.zeros(0), rows, float(x @ hx), float(g @ x), _inf_norm(x)
    )
    cone = float(np.maximum(G @ x - u, 0.0).max(initial=0.0)) if n_c else 0.0
    limit = _limit_violation(lower, upper, x)
    return _verdict(rows.primal, dual, gap, limit, cone, force_residual, tol, "")


def lexicographic_kkt(
    P, p, H2, g2, lower, upper, x, tol: float, *, exact: bool = False, force_residual: float = float("nan")
) -> OptimalityCheck:
    """The KKT check of x for the lexicographic problem (module doc): f₁ = ½ ‖P x − p‖² over the
    box (``exact``: P x = p), then f₂ = ½ xᵀ H₂ x + g₂ᵀ x among f₁'s minimisers."""
    x = np.asarray(x, dtype=float)
    if not _finite(P, p, H2, g2, x):
        return not_checkable("the problem or the torques are not finite", tol, force_residual=force_residual)
    k = x.size
    rows = _Rows.box(lower, upper, x)
    primal = rows.primal
    xmax = _inf_norm(x)
    px = P @ x
    where = []
    fixed = np.zeros(0, dtype=int)
    if exact:
        eq = _inf_norm(px - p) / max(_inf_norm(P) * xmax, _inf_norm(p), _TINY)
        if eq > tol:
            where.append("the force equality")
        primal = max(primal, eq)
        dual1 = gap1 = 0.0
    else:
        grad1 = P.T @ (px - p)
        scale1 = max(_inf_norm(P.T @ P) * xmax, _inf_norm(P.T @ p))
        dual1, gap1, z = _fit(
            grad1, scale1, np.zeros((k, 0)), np.zeros(0), rows, float(px @ px), -float(p @ px), xmax
        )
        if max(dual1, gap1) > tol:
            where.append("the force error (primary)")
        # a torque held by a primary multiplier stays at its limit on every minimiser of f₁
        held = z > tol * max(scale1, _TINY)
        fixed = np.flatnonzero(np.abs(rows.cols[:, held]).sum(axis=1) > 0.0)
        rows = _Rows.box(lower, upper, x, skip=fixed)
    # level 2: f₂ with P x held (ν free) and the held torques fixed; the other limits as rows
    free = np.hstack((P.T, np.eye(k)[:, fixed]))
    beta_free = np.concatenate((p if exact else px, x[fixed]))
    h2x = H2 @ x
    scale2 = max(_inf_norm(H2) * xmax, _inf_norm(g2))
    dual2, gap2, _ = _fit(h2x + g2, scale2, free, beta_free, rows, float(x @ h2x), float(g2 @ x), xmax)
    if max(dual2, gap2) > tol:
        where.append("the null-space term among the force's minimisers (secondary)")
    limit = _limit_violation(lower, upper, x)
    return _verdict(
        primal, max(dual1, dual2), max(gap1, gap2), limit, 0.0, force_residual, tol, "; ".join(where)
    )


def _verdict(primal, dual, gap, limit, cone, force_residual, tol, where: str) -> OptimalityCheck:
    reasons = []
    if primal > tol:
        reasons.append(f"primal residual {primal:.3g} > {tol:g}")
    if dual > tol:
        reasons.append(f"dual residual {dual:.3g} > {tol:g}")
    if gap > tol:
        reasons.append(f"duality gap {gap:.3g} > {tol:g}")
    if where and reasons:
        reasons.append(f"in {where}")
    ok = not reasons
    return OptimalityCheck(ok, primal, dual, gap, limit, cone, force_residual, tol, "; ".join(reasons))
