"""The QP backends of the QP controllers: ProxSuite (the default, native), DAQP (called directly by
the bounded paths, :mod:`wbc.control.qp_daqp` and :mod:`wbc.control.contact_daqp`) and every
``qpsolvers`` solver.

Imports that say which ``pip install`` a missing backend needs, the default settings (tolerances
on the Jacobi-scaled problem), and the mapping of each backend's own status to the project's
statuses (:mod:`wbc.control.solution`). :class:`BackendResult` is what one backend call returns.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wbc.control import solution as _st
from wbc.exceptions import InvalidInputError, SolverError

__all__ = [
    "DAQP_FLAG_NAMES",
    "NATIVE_SOLVER",
    "PIP_PACKAGES",
    "daqp_available",
    "import_daqp",
    "proxsuite_status",
]

NATIVE_SOLVER = "proxsuite"
"""The default backend: a persistent ProxSuite dense QP (init once, update + warm start)."""

PIP_PACKAGES = {
    "proxsuite": "proxsuite",
    "proxqp": "proxsuite",
    "osqp": "osqp",
    "daqp": "daqp",
    "quadprog": "quadprog",
    "clarabel": "clarabel",
    "highs": "highspy",
    "piqp": "piqp",
    "qpalm": "qpalm",
    "cvxopt": "cvxopt",
    "ecos": "ecos",
    "scs": "scs",
    "hpipm": "hpipm_python",
    "qpoases": "qpoases",
    "qpswift": "qpSWIFT",
    "gurobi": "gurobipy",
    "mosek": "mosek",
    "kvxopt": "kvxopt",
}
"""pip package that provides each backend (named in the error when one is missing)."""

QPSOLVERS_DEFAULTS: dict[str, dict[str, Any]] = {
    # tolerances on the scaled problem (unit-diagonal Hessian, O(1) variables)
    "osqp": {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 20000, "polish": True},
    "proxqp": {"eps_abs": 1e-8, "eps_rel": 0.0},
    "clarabel": {},
    "daqp": {},
    "quadprog": {},
}

PROXSUITE_DEFAULTS: dict[str, Any] = {"eps_abs": 1e-6, "eps_rel": 0.0, "max_iter": 500, "max_iter_in": 100}
"""ProxSuite settings (on the scaled problem): the polish makes the answer exact, so the backend
only has to find the active set. ``max_iter_in`` caps the inner iterations of each outer one
(ProxSuite's default, 1500, let a degenerate problem run 750 000 iterations, seconds)."""

BIG = 1e20  # stands for an infinite bound for backends that want finite numbers

DAQP_ITER_LIMIT = 1000
"""Most DAQP iterations per solve (each one constraint entering or leaving the working set)."""

DAQP_SOLVED = 1
"""DAQP's exit flag of an optimum."""
DAQP_INFEASIBLE = -1
"""DAQP's exit flag of infeasible constraints."""

DAQP_FLAG_NAMES = {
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

DAQP_ACTIVE, DAQP_LOWER = 1, 2  # DAQP's ``sense`` bits: the row is in the working set, at its lower bound
DAQP_INF = 1e30  # DAQP's infinity: bounds beyond it are not constraints

_DAQP: list = []  # [daqp] or [None] once the import was tried


def import_daqp():
    """The ``daqp`` module, or None when it cannot be imported (tried once per process)."""
    if not _DAQP:
        try:
            import daqp
        except ImportError:
            daqp = None
        _DAQP.append(daqp)
    return _DAQP[0]


def daqp_available() -> bool:
    """True when DAQP can be imported (tried once per process)."""
    return import_daqp() is not None


def daqp_flag_name(flag: int) -> str:
    """DAQP's name of an exit flag."""
    return DAQP_FLAG_NAMES.get(flag, f"DAQP_EXITFLAG_{flag}")


def _pip_hint(name: str) -> str:
    package = PIP_PACKAGES.get(name, f"qpsolvers[{name}]")
    return f"pip install {package}"


class BackendResult:
    """What one backend call returned: the scaled solution ``x`` and box multipliers ``z`` (None when
    absent), the project's ``status``, the backend's own ``solver_status``, iterations, seconds, the
    backend's raw result and a message."""

    __slots__ = ("x", "z", "status", "solver_status", "iterations", "solve_time", "raw", "message")

    def __init__(self, x, z, status, solver_status, iterations, solve_time, raw, message):
        self.x, self.z, self.status, self.solver_status = x, z, status, solver_status
        self.iterations, self.solve_time, self.raw, self.message = (iterations, solve_time, raw, message)


def qpsolvers_status(name: str, sol) -> tuple[str, str, int]:
    """(status, the backend's status name, iterations) of a ``qpsolvers`` solve of backend ``name``."""
    extras = getattr(sol, "extras", None) or {}
    iterations = 0
    if name == "osqp" and "info" in extras:
        info = extras["info"]
        raw = str(getattr(info, "status", "unknown"))
        iterations = int(getattr(info, "iter", 0))
    elif name == "proxqp" and "info" in extras:
        info = extras["info"]
        raw = getattr(info.status, "name", str(info.status))
        iterations = int(getattr(info, "iter", 0))
    elif name == "clarabel" and "status" in extras:
        raw = str(extras["status"])
    elif name == "quadprog":
        raw = "solved" if sol.found else "no solution (constraints are inconsistent)"
        its = extras.get("iterations")
        if its is not None:
            iterations = int(np.ravel(its)[0])
    elif name == "daqp":
        # qpsolvers keeps no DAQP exit flag: the cause of a failed solve is not known here
        raw = "found" if sol.found else "not found (qpsolvers passes on no DAQP exit flag: cause unknown)"
    else:
        raw = "found" if sol.found else "not found"
    if sol.found:
        return _st.SOLVED, raw, iterations
    low = raw.lower()
    if "infeasib" in low or "inconsistent" in low:
        return _st.INFEASIBLE, raw, iterations
    if "max" in low and "iter" in low:
        return _st.MAX_ITER, raw, iterations
    return _st.SOLVER_ERROR, raw, iterations


def proxsuite_status(proxqp, qp, out, infeasible: str) -> tuple[str, str, str]:
    """(status, the backend's status name, message) of a ProxSuite solve that ended with ``out``;
    ``infeasible`` is the message of a primal-infeasible problem (shared by both QP controllers)."""
    name = out.name if hasattr(out, "name") else str(out)
    if out == proxqp.QPSolverOutput.PROXQP_SOLVED:
        return _st.SOLVED, name, ""
    if out == proxqp.QPSolverOutput.PROXQP_MAX_ITER_REACHED:
        return _st.MAX_ITER, name, f"ProxSuite reached max_iter={qp.settings.max_iter} without converging"
    if out in (
        proxqp.QPSolverOutput.PROXQP_PRIMAL_INFEASIBLE,
        proxqp.QPSolverOutput.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE,
    ):
        return _st.INFEASIBLE, name, infeasible
    return _st.SOLVER_ERROR, name, f"ProxSuite returned {name}"


def import_proxsuite():
    """``proxsuite.proxqp``; :class:`~wbc.exceptions.SolverError` naming the ``pip install`` when missing."""
    try:
        from proxsuite import proxqp
    except ImportError as exc:
        raise SolverError(
            f"the default QP backend 'proxsuite' is not installed; run: {_pip_hint('proxsuite')}"
        ) from exc
    return proxqp


def import_qpsolvers(name: str):
    """``qpsolvers`` with backend ``name`` available; SolverError (missing: the ``pip install``) or
    InvalidInputError (an unknown name: the valid ones)."""
    try:
        import qpsolvers
    except ImportError as exc:
        raise SolverError(
            f"solver {name!r} goes through qpsolvers, which is not installed; run: "
            f"pip install qpsolvers {PIP_PACKAGES.get(name, '')}".rstrip()
        ) from exc
    known = {n[: -len("_solve_qp")] for n in dir(qpsolvers.solvers) if n.endswith("_solve_qp")}
    if name not in qpsolvers.available_solvers:
        if name in known or name in PIP_PACKAGES:
            raise SolverError(
                f"QP backend {name!r} is not installed; run: {_pip_hint(name)} "
                f"(installed backends: {NATIVE_SOLVER!r} and "
                f"{', '.join(repr(s) for s in sorted(qpsolvers.available_solvers))})"
            )
        raise InvalidInputError(
            f"unknown QP backend {name!r}; valid: {NATIVE_SOLVER!r} (default) or a qpsolvers "
            f"backend: {', '.join(sorted(known | set(qpsolvers.available_solvers)))}"
        )
    return qpsolvers
