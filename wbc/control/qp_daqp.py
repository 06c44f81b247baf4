"""The free QP's ε-QP by DAQP's dual active-set method: the bounded backend of the ``qp`` controller.

DAQP (Arnström, Bemporad and Axehill, IEEE TAC 2022; a dependency of ``wbc``) solves a strictly
convex QP by a dual active-set method: every iterate is the exact optimum of the
equality-constrained QP on its working set, and each iteration (one limit entering or leaving)
updates an LDLᵀ factor in O(k²). The ε-QP of :mod:`wbc.control.qp` (H = Pᵀ P + ε H₂, positive
definite for ε > 0, Jacobi-scaled to a unit diagonal by
:func:`~wbc.control.qp_problem.scaled_qp`) with box constraints only is its simplest case: the
answer is the ε-QP's exact optimum and its active set, in a time set by the number of limits that
change (at most :data:`ITER_LIMIT`), not by the conditioning of H (eigenvalues ~ε of the largest
along the force null space), which is what slows ProxSuite's iterations and the polish rounds.

The controller uses it where ProxSuite and the polish are slow: when X is rank deficient and when
the shortcut's active-set method used up its step budget (:mod:`wbc.control.qp`, "Bounded solve
time" in ``docs/reliability.md``); its answer is then polished and verified as a ProxSuite answer is.

:func:`available` says whether DAQP can be imported (once): without it the controller calls
ProxSuite on every path, as before.
"""

from __future__ import annotations

import time

import numpy as np

from wbc.control import solution as _st
from wbc.control.qp_backends import (
    DAQP_ACTIVE,
    DAQP_INF,
    DAQP_ITER_LIMIT,
    DAQP_LOWER,
    DAQP_SOLVED,
    BackendResult,
    daqp_available,
    daqp_flag_name,
    import_daqp,
)
from wbc.control.qp_problem import ScaledQP

__all__ = ["DAQP_SOLVED", "ITER_LIMIT", "available", "solve_box"]

ITER_LIMIT = DAQP_ITER_LIMIT
"""Most DAQP iterations per solve (:data:`wbc.control.qp_backends.DAQP_ITER_LIMIT`)."""

available = daqp_available
_daqp = import_daqp


def solve_box(sqp: ScaledQP, side: np.ndarray | None = None, H=None, g=None) -> BackendResult | None:
    """DAQP on the scaled ε-QP (box constraints only), warm-started with the working set ``side``
    (+1 at the upper limit, −1 at the lower one, 0 free; None: none); None when DAQP is not
    installed or raises.

    ``H``, ``g``: another Hessian and gradient in the same scaled variables (a smaller ε), with the
    limits of ``sqp``.

    The result's ``x`` is the scaled solution, ``z`` the box multipliers in the sign convention of
    ProxSuite's (> 0 at an upper limit, < 0 at a lower one), which the polish reads as the active
    set."""
    daqp = _daqp()
    if daqp is None:
        return None
    H = sqp.H if H is None else H
    g = sqp.g if g is None else g
    k = g.size
    upper = np.minimum(sqp.ub, DAQP_INF)
    lower = np.maximum(sqp.lb, -DAQP_INF)
    sense = np.zeros(k, dtype=np.int32)
    if side is not None:
        sense[(side > 0) & (upper < DAQP_INF)] = DAQP_ACTIVE
        sense[(side < 0) & (lower > -DAQP_INF)] = DAQP_ACTIVE | DAQP_LOWER
    t0 = time.perf_counter()
    try:
        z, _, flag, info = daqp.solve(
            np.ascontiguousarray(H), g, np.zeros((0, k)), upper, lower, sense, iter_limit=ITER_LIMIT
        )
    except (ValueError, RuntimeError, ArithmeticError, TypeError):
        return None
    elapsed = time.perf_counter() - t0
    flag, iterations = int(flag), int(info.get("iterations", 0))
    name = daqp_flag_name(flag)
    if flag != DAQP_SOLVED:
        status = _st.INFEASIBLE if flag == -1 else _st.MAX_ITER if flag == -4 else _st.SOLVER_ERROR
        return BackendResult(None, None, status, name, iterations, elapsed, None, f"DAQP returned {name}")
    x = np.asarray(z, dtype=float)
    lam = np.asarray(info["lam"], dtype=float)[:k]
    return BackendResult(x, lam, _st.SOLVED, name, iterations, elapsed, None, "")
