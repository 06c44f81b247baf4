"""The ``qp`` controller with contact forces: actuated torques under torque limits, friction cones
and CoP limits.

The problem (Q1) — the task-force error, the null-space motion and the internal forces, under the
torque box and the contact cones, in the actuated torques alone — and its matrices are in
:mod:`wbc.control.contact_qp_problem`; the active-set polish that makes its answer exact is in
:mod:`wbc.control.contact_polish`. This module is the controller: the step's checks, the shortcut
when the contact ideal torques satisfy every constraint, the active-set method alone, ProxSuite,
the result and the fallbacks.

Solver
------
First (``shortcut=True``, with ``polish``) an active-set method alone, warm-started with the
previous step's working set (or the rows the ideal torques violate): the constraints that bind tend
to stay the same from one control step to the next. When DAQP is installed
(:mod:`wbc.control.contact_daqp`, the ``[solvers]`` extra) it is DAQP's dual active set on the
scaled problem below, that working set marked active — from the previous step's it settles in a
few iterations, from a wrong guess it still ends at the exact optimum or with a proof that the
problem is infeasible, in at most :data:`~wbc.control.contact_daqp.ITER_LIMIT` iterations of
O(k²); its working set is then solved again exactly (the polish below) and kept only when the KKT
conditions hold. Without DAQP it is the primal rounds of
:func:`~wbc.control.contact_polish.polish_working_set` alone, at most :data:`SHORTCUT_ROUNDS`
from the previous step's working set (:data:`COLD_ROUNDS` from the violated rows). Its answer is
accepted only when the KKT conditions hold (then ``solver_status="active_set"``, ``iterations`` =
its rounds and iterations; DAQP's infeasibility proof gives ``status="infeasible"``,
``solver_status="DAQP_INFEASIBLE"`` and the fallback torques); else ProxSuite is run:
one persistent ProxSuite dense QP (``proxsuite.proxqp.dense.QP(k, 0, n_cone, box_constraints=True)``),
``init`` once and ``update`` at every later step, warm-started (``InitialGuess.WARM_START``,
``solve(x0, None, None)``) with the contact ideal torques clipped into the box. The problem is
Jacobi-scaled (Γ = c · d ∘ z, d_i = H_ii^{-1/2}, c the magnitude of the warm start; cone rows then
normalised to unit norm) so that ProxSuite sees a unit-diagonal Hessian and O(1) variables; its
tolerance is ``eps_abs=1e-9`` on that scaled problem, its iterations capped
(:data:`PROXSUITE_DEFAULTS`). The answer is then polished: the equality-constrained QP on the
active set read off ProxSuite's multipliers is solved exactly (one KKT system), rows with a
wrong-sign multiplier dropped and violated rows added until the KKT conditions hold (primal and
dual feasible, stationary; ``Solution.polished``). When no working set passes, ProxSuite's answer
is returned only if it passes the KKT check of (Q1) (:mod:`wbc.control.optimality`, tolerance
1e-6 relative); else the step is a flagged ``solver_error`` fallback: with ``polish`` the
controller never reports an unverified answer as solved.

Every :class:`~wbc.control.solution.Solution` keeps the step's problem (Q1):
``sol.check()`` / ``sol.is_optimal(tol)`` verify its KKT conditions from that data alone
(:mod:`wbc.control.optimality`).

Failures never give NaN torques
-------------------------------
Wrong shapes raise :class:`~wbc.exceptions.InvalidInputError` (a programming error). Non-finite
q, v, force or Γ₀ (a sensor glitch): ``status="invalid_input"``, ``fallback=True`` (zero torques
for a non-finite q; else the fallback torques computed with the bad entries taken as 0). An
infeasible problem (the cones and the torque limits cannot hold together: the robot would slip,
tip or fall), an unconverged or failing solver: ``fallback=True``, ``status`` one of
``"infeasible"``, ``"max_iter"``, ``"solver_error"``, and the fallback torques: Γ_h + α (Γ* − Γ_h)
with the largest α ∈ [0, 1] within the box when Γ_h itself is (the holding kept, the force part
reduced), else Γ* scaled uniformly into the box. They may violate the cones: ``cone_margin`` < 0
says by how much. Redundant contacts, or a task direction the contacts hold still, give
``status="solver_error"`` with the holding torques (or zero) clipped into the box.
"""

from __future__ import annotations

import time
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from wbc.control import contact_daqp
from wbc.control import solution as _st
from wbc.control.contact_backends import run_proxsuite, run_qpsolvers
from wbc.control.contact_mappings import force_torques
from wbc.control.contact_polish import polish_working_set, row_key, violated_rows
from wbc.control.contact_qp_problem import (
    DEFAULT_MOTION_WEIGHT,
    DEFAULT_SECONDARY_WEIGHT,
    FEASIBILITY_TOL,
    ContactQPMatrices,
    absurd_size,
    contact_qp_matrices,
    scaled_contact_qp,
)
from wbc.control.optimality import DEFAULT_TOL, LazyProblem, UnstatedProblem
from wbc.control.qp_backends import (
    NATIVE_SOLVER,
    QPSOLVERS_DEFAULTS,
    import_proxsuite,
    import_qpsolvers,
)
from wbc.control.qp_common import (
    as_vector,
    check_positive,
    check_robot_task,
    checked_proxsuite_settings,
    limit_thresholds,
    non_finite_message,
    scale_into,
)
from wbc.control.qp_controller import QPController
from wbc.control.solution import ContactSolution, Solution  # noqa: F401  (ContactSolution re-exported)
from wbc.dynamics.contact_terms import (
    ContactTerms,
    RedundantContactsError,
    TaskBlockedError,
    build_contact_terms,
    contact_frame_ids,
)
from wbc.dynamics.terms import DEFAULT_RCOND
from wbc.exceptions import InvalidInputError, RankDeficientError
from wbc.model.contacts import as_contacts, cone_row_scale, stacked_cone
from wbc.model.robot import Robot, parse_torque_limits
from wbc.model.task import Task

__all__ = [
    "DEFAULT_MOTION_WEIGHT",
    "DEFAULT_SECONDARY_WEIGHT",
    "ContactQP",
    "ContactQPController",
    "ContactQPMatrices",
    "ContactSolution",
]

DEFAULT_DAMPING = 1e-3
"""Damping of the contact ideal torques used as warm start / fallback when X_c is rank deficient."""

SKIPPED = "skipped"
"""``Solution.solver_status`` when the contact ideal torques satisfy every constraint."""

ACTIVE_SET = "active_set"
"""``Solution.solver_status`` when the warm-started active-set method alone (DAQP's dual active
set when installed, else the primal rounds of the polish) found the verified optimum (ProxSuite not
run)."""

SHORTCUT_ROUNDS = 12
"""Most primal active-set rounds of the shortcut without DAQP from the previous step's working set
(each round one KKT solve): in a control loop that set is close to the optimum's and a few rounds
settle it; when they do not, the set was a wrong guess and ProxSuite and its polish are cheaper."""

COLD_ROUNDS = 30
"""Most primal active-set rounds of the shortcut without DAQP from the rows the ideal torques
violate (no previous working set)."""

HOLD_FLAG = 1e-6
"""``holding_residual`` above this fraction of the acceleration at zero torque is said in
``Solution.message`` (the robot cannot be held still by its contacts and actuators)."""

_NO_ACCELERATION: Any = object()  # (_finish: "compute q̈ from the terms"; None: not finite)

PROXSUITE_DEFAULTS: dict[str, Any] = {"eps_abs": 1e-9, "eps_rel": 0.0, "max_iter": 1000, "max_iter_in": 100}
"""ProxSuite's settings on the scaled (Q1): the caps bound a solve (its default of 1500 inner
iterations per outer one let a single hostile input run for seconds); a solve that reaches them is
a flagged ``max_iter`` fallback."""


class ContactQP(QPController, kind="contacts"):
    """The torque-limited QP with contact forces, friction cones and CoP limits (module doc), behind
    :class:`~wbc.control.qp.QPController`: ``QPController(robot, task, torque_limits, solver,
    contacts=contacts, ...)`` builds one and calls it. One persistent ProxSuite problem is kept
    between steps.

    Args:
        robot: the robot.
        task: the force task.
        contacts: the contacts held (a :class:`~wbc.model.contacts.Contact` or a sequence of them).
        torque_limits: None (the robot's limits, read at each step), a k-vector of symmetric
            limits or a ``(lower, upper)`` pair (N or N·m; ``lower ≤ 0 ≤ upper``; inf allowed).
        solver: ``"proxsuite"`` (default; persistent, warm-started) or any ``qpsolvers`` backend
            (``"daqp"``, ``"quadprog"``, ``"clarabel"``, ``"osqp"``, ``"proxqp"``, …; the cone
            rows as G Γ ≤ h, ``initvals`` the warm start).
        hold: add the holding torques Γ_h; the force asked for is then the force beyond holding.
        secondary_weight: ε of the internal-force term, relative to the primary's scale (> 0;
            default 1e-8; module doc).
        motion_weight: w, weight of the null-space acceleration energy relative to the task-force
            error (> 0; default 0.1; module doc).
        warm_start: ProxSuite: keep one QP alive, warm-started with the contact ideal torques
            clipped into the box (default); ``False`` builds a fresh QP with ProxSuite's default
            initial guess at every backend call.
        damping: damping of the ideal torques (warm start/fallback) when X_c is rank deficient.
        rcond: rank threshold of X_c.
        polish: refine the backend's answer on its active set (default True).
        shortcut: with ``polish``, try the active-set method alone first (DAQP's dual active set
            when installed, else the capped primal rounds), warm-started with the previous step's
            working set (default True); the backend runs only when it does not settle on a
            verified optimum (or a proof of infeasibility). ``False``: the backend at every step
            where something binds.
        exact_force: not available with contacts (the force error is a cost of (Q1)); True raises.
        **solver_settings: backend settings (on the scaled problem): ProxSuite ``QP.settings``
            attributes, e.g. ``eps_abs=1e-10, max_iter=200`` (defaults eps_abs=1e-9, eps_rel=0,
            max_iter=1000, max_iter_in=100), or the ``qpsolvers`` backend's keyword arguments.

    Raises:
        SolverError: the backend is not installed (the message gives the ``pip install``).
        InvalidInputError: bad robot, task, contacts, limits, weights or an unknown setting.
    """

    def __init__(
        self,
        robot: Robot,
        task: Task,
        torque_limits=None,
        solver: str = NATIVE_SOLVER,
        *,
        contacts=(),
        hold: bool | None = True,
        secondary_weight: float = DEFAULT_SECONDARY_WEIGHT,
        motion_weight: float = DEFAULT_MOTION_WEIGHT,
        warm_start: bool = True,
        damping: float = DEFAULT_DAMPING,
        rcond: float = DEFAULT_RCOND,
        polish: bool = True,
        shortcut: bool = True,
        exact_force: bool = False,
        **solver_settings,
    ):
        if exact_force:
            raise InvalidInputError(
                "exact_force is not available with contacts: the contact QP weighs the task-force "
                "error against the null-space motion (motion_weight); drop exact_force"
            )
        check_robot_task(robot, task)
        self.robot, self.task = robot, task
        self.contacts = as_contacts(contacts)
        contact_frame_ids(robot, self.contacts)  # unknown or world-fixed frames raise
        self._limits = None
        if torque_limits is not None:
            self._limits = parse_torque_limits(torque_limits, robot.num_actuated)
        check_positive(
            secondary_weight=secondary_weight, motion_weight=motion_weight, damping=damping, rcond=rcond
        )
        self.hold = True if hold is None else bool(hold)
        self.secondary_weight = float(secondary_weight)
        self.motion_weight = float(motion_weight)
        self.damping = float(damping)
        self.rcond = float(rcond)
        self.polish = bool(polish)
        self.shortcut = bool(shortcut)
        self.warm_start = bool(warm_start)
        self.exact_force = False
        if not isinstance(solver, str):
            raise InvalidInputError(f"solver must be a backend name, got {solver!r}")
        self.solver = solver
        if solver == NATIVE_SOLVER:
            self._proxqp = import_proxsuite()
            self._settings = checked_proxsuite_settings(self._proxqp, solver_settings, PROXSUITE_DEFAULTS)
            self._qpsolvers = None
        else:
            self._proxqp = None
            self._qpsolvers = import_qpsolvers(solver)
            self._settings = dict(QPSOLVERS_DEFAULTS.get(solver, {}))
            self._settings.update(solver_settings)
        cmat, lower = stacked_cone(self.contacts)
        scale = cone_row_scale(self.contacts)
        self._cone = (cmat * scale[:, None], lower * scale)
        self._nc = sum(c.dim for c in self.contacts)
        self._limit_hits = None  # (lower, upper, lo, hi): the thresholds of _at_limits, cached
        self._qp = None
        self._work = None  # (row key, working set) of the last polished or active-set step

    def set_torque_limits(self, limits) -> None:
        """Replace the torque limits (same forms as the constructor; None: follow the robot)."""
        self._limits = None if limits is None else parse_torque_limits(limits, self.robot.num_actuated)

    @property
    def limit_data(self) -> None:
        """None: the contact QP keeps no :class:`~wbc.control.active_set.TorqueLimits` (its
        active-set method works on the rows of (Q1))."""
        return None

    def reset(self) -> None:
        """Forget the persistent ProxSuite problem (re-initialised at the next solve)."""
        self._qp = None
        self._work = None

    # ------------------------------------------------------------------ the problem
    def matrices(self, ct: ContactTerms, force, tau0=None) -> ContactQPMatrices:
        """The unscaled QP (Q1) at the state of ``ct`` (for inspection and independent checks).

        Raises:
            TaskBlockedError: Λ_t does not exist; RankDeficientError is not raised (the damped
                ideal is used as Γ* when X_c is rank deficient).
        """
        force = np.asarray(force, dtype=float)
        ideal, _ = self._ideal(ct, force, tau0)
        return self._matrices(ct, force, ideal)

    def _ideal(self, ct: ContactTerms, force, tau0) -> tuple[np.ndarray, bool]:
        try:
            tau = force_torques(ct, force, tau0, rcond=self.rcond)
            damped = False
        except (TaskBlockedError, RedundantContactsError):
            raise
        except RankDeficientError:
            tau = force_torques(ct, force, tau0, damping=self.damping)
            damped = True
        if self.hold:
            tau = tau + ct._holding[0]
        return tau, damped

    def _matrices(self, ct: ContactTerms, force, ideal, lower=None, upper=None) -> ContactQPMatrices:
        """(Q1) at the state of ``ct`` with this controller's settings (the limits in use unless
        given; :func:`~wbc.control.contact_qp_problem.contact_qp_matrices`)."""
        return self._builder(ct, force, ideal, lower, upper)()

    def _later(self, ct: ContactTerms, force, ideal, limits) -> LazyProblem:
        """(Q1) of this step, built only if the result is checked (the settings taken now)."""
        return LazyProblem(*limits, self._builder(ct, force, ideal, *limits))

    def _builder(self, ct, force, ideal, lower, upper):
        return partial(
            contact_qp_matrices,
            ct,
            force,
            ideal,
            cone=self._cone,
            lower=self.torque_lower if lower is None else lower,
            upper=self.torque_upper if upper is None else upper,
            hold=self.hold,
            motion_weight=self.motion_weight,
            secondary_weight=self.secondary_weight,
        )

    # ------------------------------------------------------------------ the control step
    def solve(
        self,
        q: ArrayLike,
        v: ArrayLike | None,
        force_desired: ArrayLike,
        tau0: ArrayLike | None = None,
        *,
        terms: ContactTerms | None = None,
    ) -> Solution:
        """Actuated torques for one control step (module doc).

        Args:
            q: configuration (nq).
            v: velocity (nv; m/s, rad/s) or None for zero: enters λ₀ (Coriolis, J̇_c v) and Γ_h.
            force_desired: desired task force F_d (m; N or N·m) — beyond holding when
                ``hold=True``.
            tau0: secondary torque Γ₀ (k; N or N·m), e.g. a posture spring; default zero.
            terms: the :class:`~wbc.dynamics.contact_terms.ContactTerms` at (q, v) if already computed.

        Returns:
            A :class:`~wbc.control.solution.Solution` with the contact fields (always finite torques
            within the limits).

        Raises:
            InvalidInputError: wrong shapes or types, terms for another robot/task/contacts.
        """
        start = time.perf_counter()
        force = force_desired
        robot, task = self.robot, self.task
        k, m = robot.num_actuated, task.dim
        q, bad_q = as_vector(q, robot.nq, "q (configuration)")
        v, bad_v = (np.zeros(robot.nv), []) if v is None else as_vector(v, robot.nv, "v (velocity)")
        force, bad_f = as_vector(force, m, "force")
        tau0, bad_t = (None, []) if tau0 is None else as_vector(tau0, k, "tau0")
        if terms is not None and (
            not isinstance(terms, ContactTerms)
            or terms.robot is not robot
            or (terms.task is not task and terms.task != task)
            or (terms.contacts is not self.contacts and terms.contacts != self.contacts)
        ):
            raise InvalidInputError("terms were computed for another robot, task or contacts")
        lower, upper = self.torque_lower, self.torque_upper
        limits = (lower.copy(), upper.copy())  # the step's, for the result's check
        nc = self._nc
        if bad_q:
            tau = np.clip(np.zeros(k), lower, upper)
            what = non_finite_message([("q", bad_q), ("v", bad_v), ("force", bad_f), ("tau0", bad_t)])
            return self._done(
                start,
                tau=tau,
                contact_forces=np.full(nc, np.nan),
                _force=np.full(m, np.nan),
                force_desired=force.copy(),
                status=_st.INVALID_INPUT,
                fallback=True,
                message=what + "; fallback: zero torques",
                _problem=UnstatedProblem(*limits, what),
            )
        bad = [("v", bad_v), ("force", bad_f), ("tau0", bad_t)]
        if bad_v or bad_f or bad_t:
            v = np.where(np.isfinite(v), v, 0.0)
            force = np.where(np.isfinite(force), force, 0.0)
            tau0 = None if tau0 is None else np.where(np.isfinite(tau0), tau0, 0.0)
        force_in = force.copy()
        try:
            ct = terms if terms is not None else build_contact_terms(robot, q, task, self.contacts, v)
        except RedundantContactsError as exc:
            return self._degenerate(start, None, force_in, exc, limits)
        try:
            ideal, damped = self._ideal(ct, force, tau0)
        except (TaskBlockedError, RedundantContactsError) as exc:
            return self._degenerate(
                start, None if isinstance(exc, RedundantContactsError) else ct, force_in, exc, limits
            )
        if not np.isfinite(ideal).all():  # pragma: no cover - force_torques rescales
            ideal = np.zeros(k)
        if bad_v or bad_f or bad_t:
            tau = self._fallback_torques(ct, ideal, lower, upper)
            return self._finish(
                start,
                ct,
                tau,
                force_in,
                status=_st.INVALID_INPUT,
                fallback=True,
                damped=damped,
                message=non_finite_message(bad)
                + "; fallback torques (non-finite entries taken as 0; module doc)",
                _acceleration=None if bad_v else _NO_ACCELERATION,
                _problem=UnstatedProblem(*limits, non_finite_message(bad)),
            )
        lam = ct.contact_forces(ideal)
        cmat, lower_c = self._cone
        tol = FEASIBILITY_TOL * max(1.0, float(np.abs(lam).max(initial=0.0)))
        gap = cmat @ lam - lower_c if cmat.shape[0] else None
        cone_ok = gap is None or float(gap.min()) >= -tol
        if not damped and cone_ok and (ideal <= upper).all() and (ideal >= lower).all():
            return self._finish(
                start,
                ct,
                ideal,
                force_in,
                status=_st.SOLVED,
                solver_status=SKIPPED,
                lam=lam,
                gap=(gap, tol),
                message="the contact ideal torques satisfy the "
                "limits and the cones: they are the QP optimum (solver not run)",
                _problem=self._later(ct, force_in, ideal, limits),
            )
        absurd = absurd_size(ideal, tau0, lower, upper)
        if absurd is not None:
            # torques (or Γ₀) beyond 1e12 x the limits: the QP's terms overflow, a solver would
            # only run into its caps
            return self._finish(
                start,
                ct,
                self._fallback_torques(ct, ideal, lower, upper),
                force_in,
                status=_st.INVALID_INPUT,
                fallback=True,
                damped=damped,
                message=f"invalid input: {absurd}: the inputs are finite but too large for this "
                "configuration; fallback torques (module doc)",
                _problem=self._later(ct, force_in, ideal, limits),
            )
        mats = self._matrices(ct, force, ideal, *limits)
        if self.polish and self.shortcut and not damped:
            found = self._active_set(start, ct, mats, ideal, force_in)
            if found is not None:
                return found
        tau, status, solver_status, iters, elapsed, polished, message, raw = self._run(mats, ideal)
        if status != _st.SOLVED:
            tau = self._fallback_torques(ct, ideal, lower, upper)
            return self._finish(
                start,
                ct,
                tau,
                force_in,
                status=status,
                solver_status=solver_status,
                iterations=iters,
                solve_time=elapsed,
                fallback=True,
                damped=damped,
                message=message + "; fallback torques (module doc)",
                raw=raw,
                _problem=mats,
            )
        if damped:
            message = (message + "; " if message else "") + "X_c is rank deficient: best effort"
        return self._finish(
            start,
            ct,
            tau,
            force_in,
            status=_st.SOLVED,
            solver_status=solver_status,
            iterations=iters,
            solve_time=elapsed,
            damped=damped,
            polished=polished,
            message=message,
            raw=raw,
            _problem=mats,
        )

    # ------------------------------------------------------------------ the active-set methods
    def _active_set(self, start, ct, mats: ContactQPMatrices, ideal, force_in) -> Solution | None:
        """The shortcut (module doc, "Solver"): DAQP's dual active set when installed, else the
        primal active-set rounds (at most :data:`SHORTCUT_ROUNDS`, or :data:`COLD_ROUNDS` without a
        previous working set), both warm-started with the previous step's working set (or the rows
        the ideal torques violate), the answer kept when the KKT conditions hold on its working
        set. A :class:`Solution` (solved, or infeasible as DAQP proves it) or None (the backend is
        run)."""
        t_as = time.perf_counter()
        key = row_key(mats)
        prev = self._work[1] if self._work is not None and self._work[0] == key else None
        start_from = "the previous step's active set"
        warm = prev is not None
        if prev is None:
            prev = violated_rows(mats, ideal)
            start_from = "the rows the ideal torques violate"
        n_in = mats.G.shape[0]
        out = None
        if contact_daqp.available():
            sqp = scaled_contact_qp(mats, ideal)
            res = contact_daqp.solve_scaled(mats, sqp, prev)
            settled = (contact_daqp.DAQP_SOLVED, contact_daqp.DAQP_INFEASIBLE)
            if res is not None and res.flag not in settled:
                # not settled (DAQP can cycle on degenerate constraints with this H): can they hold
                # at all — the same method with H = I —, and if so a cold start on (Q1)
                feasible = contact_daqp.solve_scaled(mats, sqp, None, feasibility=True)
                if feasible is not None and feasible.flag == contact_daqp.DAQP_INFEASIBLE:
                    res = feasible
                else:
                    res = contact_daqp.solve_scaled(mats, sqp, None)
            if res is not None and res.flag == contact_daqp.DAQP_INFEASIBLE:
                self._work = None
                return self._finish(
                    start,
                    ct,
                    self._fallback_torques(ct, ideal, mats.lower, mats.upper),
                    force_in,
                    status=_st.INFEASIBLE,
                    solver_status=res.name,
                    iterations=res.iterations,
                    solve_time=time.perf_counter() - t_as,
                    fallback=True,
                    message="infeasible (DAQP's dual active set): the contact cones and the torque "
                    "limits cannot hold together (the robot would slip, tip or fall); fallback "
                    "torques (module doc)",
                    _problem=mats,
                )
            if res is not None and res.flag == contact_daqp.DAQP_SOLVED:
                out = polish_working_set(mats, res.tau, np.zeros(0), n_in, initial=res.work)
                if out is not None:
                    out = (out[0], out[1], res.iterations + out[2])
                    start_from += " (DAQP's dual active set)"
                else:
                    return None  # DAQP's optimum not verified: the backend decides
        if out is None:
            rounds = SHORTCUT_ROUNDS if warm else COLD_ROUNDS
            out = polish_working_set(mats, ideal, np.zeros(0), n_in, rounds, initial=prev)
        if out is None:
            return None
        self._work = (key, out[1])
        return self._finish(
            start,
            ct,
            out[0],
            force_in,
            status=_st.SOLVED,
            solver_status=ACTIVE_SET,
            iterations=out[2],
            solve_time=time.perf_counter() - t_as,
            polished=True,
            message=f"exact optimum of the active-set method warm-started with {start_from}, KKT "
            "verified (ProxSuite not run)",
            _problem=mats,
        )

    # ------------------------------------------------------------------ the backend
    def _run(self, mats: ContactQPMatrices, ideal: np.ndarray):
        """The backend on the Jacobi-scaled (Q1), then the polish: (Γ, status, solver status,
        iterations, seconds, polished, message, the backend's raw result); Γ is None when the
        backend did not solve it."""
        sqp = scaled_contact_qp(mats, ideal)
        if self._qpsolvers is None:
            out = run_proxsuite(self, mats, sqp)
        else:
            out = run_qpsolvers(self, mats, sqp)
        z, duals, status, name, iters, elapsed, message, raw = out
        if status != _st.SOLVED:
            return None, status, name, iters, elapsed, False, message, raw
        backend = "ProxSuite" if self._qpsolvers is None else self.solver
        if z is None or not np.isfinite(z).all():
            self.reset()
            return (
                None,
                _st.SOLVER_ERROR,
                name,
                iters,
                elapsed,
                False,
                f"{backend} reported success but no finite x",
                raw,
            )
        tau = np.minimum(np.maximum(z * sqp.sd, mats.lower), mats.upper)
        polished = False
        if self.polish:
            better = polish_working_set(mats, tau, duals, mats.G.shape[0])
            if better is not None:
                tau, polished = better[0], True
                self._work = (row_key(mats), better[1])
        if not polished:
            worst = mats.violation(tau)
            message = (
                f"{backend}'s answer (not polished: no verified active set); largest "
                f"constraint violation {worst:.3g} N"
            )
            if self.polish:
                # the polish asked for an exact optimum and found none: the backend's answer is
                # returned only when it passes the KKT check of (Q1), else the step is flagged
                kkt = mats.check(tau, DEFAULT_TOL)
                if not kkt.optimal:
                    return (
                        None,
                        _st.SOLVER_ERROR,
                        name,
                        iters,
                        elapsed,
                        False,
                        f"{backend}'s answer is not a verified optimum (no working set of the polish "
                        f"satisfies the KKT conditions; {kkt.reason}: primal {kkt.primal_residual:.2g}, "
                        f"dual {kkt.dual_residual:.2g}, gap {kkt.duality_gap:.2g})",
                        raw,
                    )
        return tau, status, name, iters, elapsed, polished, message, raw

    # ------------------------------------------------------------------ results and fallbacks
    def _fallback_torques(self, ct, ideal, lower, upper) -> np.ndarray:
        """Γ_h + α (Γ* − Γ_h), α ∈ [0, 1] largest within the box, when Γ_h is within it (the
        holding kept, the force part reduced), else Γ* scaled into the box (module doc)."""
        hold = ct._holding[0] if self.hold else np.zeros_like(ideal)
        return scale_into(ideal, lower, upper, origin=hold)

    def _degenerate(self, start, ct, force, exc, limits) -> Solution:
        k, m = self.robot.num_actuated, self.task.dim
        nc = sum(c.dim for c in self.contacts)
        lower, upper = self.torque_lower, self.torque_upper
        if ct is not None and self.hold:
            tau = np.minimum(np.maximum(ct._holding[0], lower), upper)
        else:
            tau = np.minimum(np.maximum(np.zeros(k), lower), upper)
        if ct is None:
            return self._done(
                start,
                tau=tau,
                contact_forces=np.full(nc, np.nan),
                _force=np.full(m, np.nan),
                force_desired=force,
                status=_st.SOLVER_ERROR,
                fallback=True,
                message=f"{exc}; fallback: zero torques",
                _problem=UnstatedProblem(*limits, str(exc)),
            )
        return self._finish(
            start,
            ct,
            tau,
            force,
            status=_st.SOLVER_ERROR,
            fallback=True,
            message=f"{exc}; fallback: the holding torques clipped into the limits",
            _problem=UnstatedProblem(*limits, str(exc)),
        )

    def _finish(self, start, ct: ContactTerms, tau, force_desired, *, lam=None, gap=None, **kw) -> Solution:
        acceleration = kw.pop("_acceleration", _NO_ACCELERATION)
        if acceleration is _NO_ACCELERATION:  # the constrained q̈ of tau, evaluated on first access
            acceleration = partial(ct.acceleration, tau)
        lam = ct.contact_forces(tau) if lam is None else lam
        lower, upper = self.torque_lower, self.torque_upper
        applied = tau - ct._holding[0] if self.hold else tau
        force = ct.produced_force(applied)
        cmat, lower_c = self._cone
        if cmat.shape[0]:
            if gap is None:  # (gap, tol) of these λ when the caller has them
                gap = (cmat @ lam - lower_c, FEASIBILITY_TOL * max(1.0, float(np.abs(lam).max(initial=0.0))))
            gap, tol = gap
            margin = float(gap.min())
            active_cones = (gap <= tol).nonzero()[0]
        else:
            margin, active_cones = float("inf"), np.zeros(0, dtype=int)
        hits = self._limit_hits
        if hits is None or hits[0] is not lower or hits[1] is not upper:
            hits = self._limit_hits = (lower, upper, *limit_thresholds(lower, upper))
        active = ((tau <= hits[2]) | (tau >= hits[3])).nonzero()[0]
        residual = float(ct.holding_residual)
        if self.hold and residual > HOLD_FLAG * max(ct.unheld_acceleration_norm, 1e-300):
            note = (
                f"the contacts and actuators cannot hold the robot still (holding_residual "
                f"{residual:.3g} of {ct.unheld_acceleration_norm:.3g} √kg·m/s² at zero torque)"
            )
            kw["message"] = f"{kw['message']}; {note}" if kw.get("message") else note
        return self._done(
            start,
            tau=tau,
            contact_forces=lam,
            _force=force,
            _acceleration=acceleration,
            force_desired=force_desired,
            cone_margin=margin,
            active_cones=active_cones,
            active_limits=active,
            holding_residual=residual,
            **kw,
        )

    def _done(self, start, **kw) -> Solution:
        return Solution(
            contacts=self.contacts, solver=self.solver, total_time=time.perf_counter() - start, **kw
        )


class ContactQPController(ContactQP):
    """A thin alias, contacts third: ``ContactQPController(robot, task, contacts, torque_limits=None,
    **options)`` is ``QPController(robot, task, torque_limits, contacts=contacts, **options)``
    (``contacts=None`` here: the contact problem with no contact, ``contacts=()``); ``solve`` also
    takes the desired force as ``force=``."""

    def __init__(self, robot: Robot, task: Task, contacts, torque_limits=None, **options):
        super().__init__(robot, task, torque_limits, contacts=() if contacts is None else contacts, **options)

    def solve(self, q, v, force_desired=None, tau0=None, *, terms=None, force=None) -> Solution:
        """:meth:`QPController.solve` (``force=`` is accepted for ``force_desired``)."""
        if force is not None:
            if force_desired is not None:
                raise InvalidInputError("give the desired force once (force_desired or force)")
            force_desired = force
        elif force_desired is None:
            raise InvalidInputError("solve needs the desired force: solve(q, v, force_desired)")
        return super().solve(q, v, force_desired, tau0, terms=terms)
