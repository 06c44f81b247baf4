"""The backends of the contact QP (Q1) on its Jacobi-scaled form: the persistent ProxSuite problem
of a :class:`~wbc.control.contact_qp.ContactQP` and the ``qpsolvers`` backends.

Each runner returns (z, duals, status, backend status, iterations, seconds, message, raw result):
z in the scaled variable (Γ = ``sqp.sd`` ∘ z), the duals in ProxSuite's layout (the cone rows, then
the box: positive at an upper limit, negative at a lower one) for the polish
(:mod:`wbc.control.contact_polish`). A backend's exception is reported as ``solver_error``, never
raised. ProxSuite's first "primal infeasible" is confirmed by a second, stricter solve
(:data:`RECHECK`).
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np

from wbc.control import solution as _st
from wbc.control.contact_qp_problem import ContactQPMatrices, ScaledContactQP
from wbc.control.qp_backends import BIG, proxsuite_status, qpsolvers_status

__all__ = ["RECHECK", "run_proxsuite", "run_qpsolvers"]

RECHECK: dict[str, Any] = {"eps_primal_inf": 1e-10, "max_iter": 200, "max_iter_in": 50}
"""Settings of the second, stricter solve when ProxSuite first reports a problem infeasible: its
default infeasibility test (eps_primal_inf = 1e-4 on the scaled problem) can be fooled by a thin
feasible set, where an exact solver finds a feasible optimum. The caps bound its time (without a
cap on the inner iterations one hostile input ran for tens of seconds; docs/reliability.md).
Only reached without DAQP, whose infeasibility proof the shortcut uses instead."""


def run_proxsuite(ctrl, mats: ContactQPMatrices, sqp: ScaledContactQP):
    """ProxSuite on the scaled (Q1): (z, duals, status, name, iterations, s, message, results)."""
    proxqp = ctrl._proxqp
    k, n_in = mats.g.size, mats.G.shape[0]
    Hs, gs, Gs, ls, us, lb, ub, x0 = sqp.H, sqp.g, sqp.G, sqp.lower_g, sqp.upper_g, sqp.lb, sqp.ub, sqp.z0
    qp = ctrl._qp
    try:
        if not ctrl.warm_start or qp is None or qp.model.dim != k or qp.model.n_in != n_in:
            qp = proxqp.dense.QP(k, 0, n_in, True)
            for key, value in ctrl._settings.items():
                setattr(qp.settings, key, value)
            if ctrl.warm_start:
                qp.settings.initial_guess = proxqp.InitialGuess.WARM_START
            qp.init(Hs, gs, None, None, Gs, ls, us, lb, ub)
            if ctrl.warm_start:
                ctrl._qp = qp
        else:
            qp.update(Hs, gs, None, None, Gs, ls, us, lb, ub)
        t0 = time.perf_counter()
        if ctrl.warm_start:
            qp.solve(x0, None, None)
        else:
            qp.solve()
        elapsed = time.perf_counter() - t0
    except (ValueError, RuntimeError, ArithmeticError, TypeError) as exc:
        ctrl.reset()
        return (
            None,
            None,
            _st.SOLVER_ERROR,
            f"raised {type(exc).__name__}",
            0,
            0.0,
            f"ProxSuite raised {type(exc).__name__}: {exc}",
            None,
        )
    res = qp.results
    out = res.info.status
    iters = int(res.info.iter)
    if out == proxqp.QPSolverOutput.PROXQP_PRIMAL_INFEASIBLE:
        # confirm with a fresh, stricter solve (module doc of RECHECK)
        strict = proxqp.dense.QP(k, 0, n_in, True)
        for key, value in {**ctrl._settings, **RECHECK}.items():
            setattr(strict.settings, key, value)
        strict.settings.initial_guess = proxqp.InitialGuess.WARM_START
        t0 = time.perf_counter()
        try:
            strict.init(Hs, gs, None, None, Gs, ls, us, lb, ub)
            strict.solve(x0, None, None)
        except (ValueError, RuntimeError, ArithmeticError, TypeError):
            strict = None
        elapsed += time.perf_counter() - t0
        if strict is not None and strict.results.info.status == proxqp.QPSolverOutput.PROXQP_SOLVED:
            res, out = strict.results, strict.results.info.status
            iters += int(res.info.iter)
            ctrl.reset()  # the persistent QP was left in its infeasible state
    status, name, message = proxsuite_status(
        proxqp,
        qp,
        out,
        "infeasible: the contact cones and the torque limits cannot hold "
        "together (the robot would slip, tip or fall)",
    )
    if status != _st.SOLVED:
        ctrl.reset()
    duals = np.array(res.z) if res.z is not None else np.zeros(0)
    return np.array(res.x), duals, status, name, iters, elapsed, message, res


def run_qpsolvers(ctrl, mats: ContactQPMatrices, sqp: ScaledContactQP):
    """A ``qpsolvers`` backend on the scaled (Q1), the cone rows as G z ≤ h: (z, duals, status,
    name, iterations, s, message, the ``qpsolvers.Solution``)."""
    qpsolvers = ctrl._qpsolvers
    k = mats.g.size
    lbf = np.where(np.isfinite(sqp.lb), sqp.lb, -BIG)
    ubf = np.where(np.isfinite(sqp.ub), sqp.ub, BIG)
    problem = qpsolvers.Problem(sqp.H, sqp.g, sqp.G, sqp.upper_g, None, None, lbf, ubf)
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the status is reported in the Solution instead
            sol = qpsolvers.solve_problem(problem, solver=ctrl.solver, initvals=sqp.z0, **ctrl._settings)
    except Exception as exc:  # noqa: BLE001 - a backend's own error type; reported, never raised
        return (
            None,
            None,
            _st.SOLVER_ERROR,
            f"raised {type(exc).__name__}",
            0,
            time.perf_counter() - t0,
            f"{ctrl.solver} raised {type(exc).__name__}: {exc}",
            None,
        )
    elapsed = time.perf_counter() - t0
    status, name, iters = qpsolvers_status(ctrl.solver, sol)
    message = "" if status == _st.SOLVED else f"{ctrl.solver} returned {name}"
    if status == _st.INFEASIBLE:
        message = (
            f"infeasible ({ctrl.solver}): the contact cones and the torque limits cannot hold "
            "together (the robot would slip, tip or fall)"
        )
    x = None if sol.x is None else np.asarray(sol.x, dtype=float)
    n_in = mats.G.shape[0]
    zin = getattr(sol, "z", None)
    zin = np.zeros(n_in) if zin is None or np.size(zin) != n_in else np.asarray(zin, dtype=float)
    zb = getattr(sol, "z_box", None)
    zb = np.zeros(k) if zb is None or np.size(zb) != k else np.asarray(zb, dtype=float)
    duals = np.concatenate((zin, zb))
    # an interior-point backend's multipliers of inactive rows are small but not zero: the
    # polish starts from the rows whose multiplier matters (and those at their bound)
    top = float(np.abs(duals).max(initial=0.0))
    duals[np.abs(duals) <= 1e-6 * top] = 0.0
    return x, duals, status, name, iters, elapsed, message, sol
