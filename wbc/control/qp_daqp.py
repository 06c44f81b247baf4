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
from wbc.control.qp_backends import BackendResult
from wbc.control.qp_problem import ScaledQP

__all__ = ["DAQP_SOLVED", "ITER_LIMIT", "available", "solve_box"]

ITER_LIMIT = 1000
"""Most DAQP iterations per solve (each one limit entering or leaving the working set)."""

DAQP_SOLVED = 1
"""DAQP's exit flag of an optimum."""

FLAG_NAMES = {
    1: "DAQP_SOLVED",
    2: "DAQP_SOFT_OPTIMAL",
    -1: "DAQP_INFEASIBLE",
    -2: "DAQP_CYCLING",
    -3: "DAQP_UNBOUNDED",
    -4: "DAQP_ITERLIMIT",
    -5: "DAQP_NONCONVEX",
    -6: "DAQP_OVERDETERMINED_INITIAL",
}
"""DAQP's exit flags by name."""

_ACTIVE, _LOWER = 1, 2  # DAQP's ``sense`` bits: the limit is in the working set, at its lower bound
_INF = 1e30  # DAQP's infinity: bounds beyond it are not constraints

_module: list = []  # [daqp] or [None] once the import was tried


def available() -> bool:
    """True when DAQP can be imported (tried once per process)."""
    return _daqp() is not None


def _daqp():
    if not _module:
        try:
            import daqp
        except ImportError:
            daqp = None
        _module.append(daqp)
    return _module[0]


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
    upper = np.minimum(sqp.ub, _INF)
    lower = np.maximum(sqp.lb, -_INF)
    sense = np.zeros(k, dtype=np.int32)
    if side is not None:
        sense[(side > 0) & (upper < _INF)] = _ACTIVE
        sense[(side < 0) & (lower > -_INF)] = _ACTIVE | _LOWER
    t0 = time.perf_counter()
    try:
        z, _, flag, info = daqp.solve(
            np.ascontiguousarray(H), g, np.zeros((0, k)), upper, lower, sense, iter_limit=ITER_LIMIT
        )
    except (ValueError, RuntimeError, ArithmeticError, TypeError):
        return None
    elapsed = time.perf_counter() - t0
    flag, iterations = int(flag), int(info.get("iterations", 0))
    name = FLAG_NAMES.get(flag, f"DAQP_EXITFLAG_{flag}")
    if flag != DAQP_SOLVED:
        status = _st.INFEASIBLE if flag == -1 else _st.MAX_ITER if flag == -4 else _st.SOLVER_ERROR
        return BackendResult(None, None, status, name, iterations, elapsed, None, f"DAQP returned {name}")
    x = np.asarray(z, dtype=float)
    lam = np.asarray(info["lam"], dtype=float)[:k]
    return BackendResult(x, lam, _st.SOLVED, name, iterations, elapsed, None, "")
