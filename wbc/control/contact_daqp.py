"""The contact QP (Q1) by DAQP's dual active-set method, warm-started with a working set.

DAQP (Arnström, Bemporad and Axehill, "A dual active-set solver for embedded quadratic programming
using recursive LDLᵀ updates", IEEE TAC 2022; a dependency of ``wbc``) solves a strictly convex QP
by a dual active-set method: every iterate is the exact optimum of the equality-constrained QP on
its working set with multipliers ≥ 0; a violated constraint enters, a constraint whose multiplier
would turn negative leaves, and the method stops when the iterate is primal feasible — the exact
optimum of the QP — or proves the constraints infeasible (a constraint that must enter with no
working row able to leave: the dual is unbounded along that direction). Each iteration updates an
LDLᵀ factor in O(k²), so the number of iterations, not the conditioning of H (eigenvalues ~ε of its
largest along the internal-force torques, :mod:`wbc.control.contact_qp_problem`), bounds its time;
:data:`ITER_LIMIT` caps them.

:func:`solve_scaled` hands DAQP the Jacobi-scaled (Q1) of
:func:`~wbc.control.contact_qp_problem.scaled_contact_qp` (unit-diagonal Hessian, cone rows of
unit norm), its working set marked active (``sense``) when one is given: the previous control
step's, in the row numbering of :mod:`wbc.control.contact_polish` (cone rows, then the finite
upper limits, then the finite lower limits). It returns DAQP's exit flag, Γ in N or N·m and the
rows DAQP ended with active, in that numbering: the controller solves the equality-constrained
QP of that working set again (:func:`~wbc.control.contact_polish.polish_working_set`) and keeps
the answer only when its KKT conditions hold.

When DAQP does not settle on (Q1) (it can cycle on degenerate, infeasible constraints with this
H), ``feasibility=True`` decides whether the constraints can hold at all by the same method on the
best-conditioned QP with those constraints (H = I).

DAQP is a dependency of ``wbc``; :func:`available` says whether it can be imported (once;
:func:`wbc.control.qp_backends.import_daqp`): without it the controller uses its own primal
active-set rounds and ProxSuite.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from wbc.control.contact_qp_problem import ContactQPMatrices, ScaledContactQP
from wbc.control.qp_backends import (
    DAQP_ACTIVE,
    DAQP_INF,
    DAQP_INFEASIBLE,
    DAQP_ITER_LIMIT,
    DAQP_LOWER,
    DAQP_SOLVED,
    daqp_available,
    daqp_flag_name,
    import_daqp,
)

__all__ = ["DAQP_INFEASIBLE", "DAQP_SOLVED", "ITER_LIMIT", "DaqpResult", "available", "solve_scaled"]

ITER_LIMIT = DAQP_ITER_LIMIT
"""Most DAQP iterations per solve (:data:`wbc.control.qp_backends.DAQP_ITER_LIMIT`)."""

available = daqp_available
_daqp = import_daqp


@dataclass(slots=True)
class DaqpResult:
    """One DAQP solve: ``flag`` (DAQP's exit flag,
    :data:`~wbc.control.qp_backends.DAQP_FLAG_NAMES`), ``tau`` (N or N·m; None unless solved),
    ``work`` (the rows active at the end, in the numbering of :mod:`wbc.control.contact_polish`),
    ``iterations``, ``seconds``."""

    flag: int
    tau: np.ndarray | None
    work: set
    iterations: int
    seconds: float

    @property
    def name(self) -> str:
        return daqp_flag_name(self.flag)


def solve_scaled(
    mats: ContactQPMatrices, sqp: ScaledContactQP, initial=None, *, feasibility: bool = False
) -> DaqpResult | None:
    """DAQP on the scaled (Q1) (module doc), warm-started with the row set ``initial`` (None: no
    working set); None when DAQP is not installed or raises.

    ``feasibility``: the constraints of (Q1) alone, as min ½ ‖z − z₀‖² under them (z₀ the warm
    start): the projection of the clipped ideal torques onto the feasible set. Its Hessian is the
    identity, so the dual active set cannot cycle on the ill-conditioning of H (eigenvalues ~ε of
    the largest); it decides feasibility when DAQP does not settle on (Q1) itself (its answer is
    not the optimum of (Q1))."""
    daqp = _daqp()
    if daqp is None:
        return None
    k = mats.g.size
    n_in = mats.G.shape[0]
    fin_u, fin_l = np.flatnonzero(np.isfinite(mats.upper)), np.flatnonzero(np.isfinite(mats.lower))
    upper = np.empty(k + n_in)
    lower = np.empty(k + n_in)
    upper[:k] = np.minimum(sqp.ub, DAQP_INF)
    lower[:k] = np.maximum(sqp.lb, -DAQP_INF)
    if n_in:
        A = np.ascontiguousarray(sqp.G)
        upper[k:] = np.minimum(sqp.upper_g, DAQP_INF)
        lower[k:] = -DAQP_INF
    else:
        A = np.zeros((0, k))
    sense = np.zeros(k + n_in, dtype=np.int32)
    if initial:
        for i in initial:
            if i < n_in:
                sense[k + i] = DAQP_ACTIVE
            elif i < n_in + fin_u.size:
                sense[fin_u[i - n_in]] |= DAQP_ACTIVE
            elif i < n_in + fin_u.size + fin_l.size:
                j = fin_l[i - n_in - fin_u.size]
                # a torque held at both of its limits: neither (the method chooses)
                sense[j] = 0 if sense[j] & DAQP_ACTIVE else DAQP_ACTIVE | DAQP_LOWER
    t0 = time.perf_counter()
    try:
        if feasibility:
            hess, grad = np.eye(k), -sqp.z0
        else:
            hess, grad = np.ascontiguousarray(sqp.H), sqp.g
        z, _, flag, info = daqp.solve(hess, grad, A, upper, lower, sense, iter_limit=ITER_LIMIT)
    except (ValueError, RuntimeError, ArithmeticError, TypeError):
        return None
    seconds = time.perf_counter() - t0
    flag, iterations = int(flag), int(info.get("iterations", 0))
    if flag != DAQP_SOLVED:
        return DaqpResult(flag, None, set(), iterations, seconds)
    lam = np.asarray(info["lam"], dtype=float)
    work = set((np.flatnonzero(lam[k:] > 0.0)).tolist())
    pos_u = np.full(k, -1)
    pos_u[fin_u] = np.arange(fin_u.size)
    pos_l = np.full(k, -1)
    pos_l[fin_l] = np.arange(fin_l.size)
    for j in np.flatnonzero(lam[:k] > 0.0):
        if pos_u[j] >= 0:
            work.add(int(n_in + pos_u[j]))
    for j in np.flatnonzero(lam[:k] < 0.0):
        if pos_l[j] >= 0:
            work.add(int(n_in + fin_u.size + pos_l[j]))
    tau = np.asarray(z, dtype=float) * sqp.sd
    return DaqpResult(flag, tau, work, iterations, seconds)
