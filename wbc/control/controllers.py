"""The three controllers behind one interface, as used in closed-loop runs.

``generalized_transpose`` (Eq. 8), ``ideal`` (Eq. 24–25) and ``qp`` (the torque-limited QP) each
turn a desired end-effector force into actuated torques at the current state. The actuators
saturate: torques beyond a limit are applied at the limit, and the step records which limits were
hit. The force recorded is the one the *applied* torques produce (Eq. 23).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from math import isfinite

import numpy as np
from scipy.linalg.lapack import dpotrs as _potrs

from wbc._native import _fused
from wbc.control.mappings import generalized_transpose_torques, ideal_from_gram, ideal_from_terms
from wbc.dynamics.terms import DEFAULT_RCOND, TaskTerms
from wbc.exceptions import InvalidInputError, RankDeficientError, UndefinedMappingError
from wbc.model.robot import Robot
from wbc.model.task import Task
from wbc.util.linalg import count_nonzero

_clock = time.perf_counter
_count = count_nonzero  # the C function (np.count_nonzero's wrapper costs ~0.5 µs)
_NO_HIT = np.zeros(0, dtype=np.intp)
_F64 = np.dtype(np.float64)


def _clean(x, shape: tuple[int, ...]) -> bool:
    """x is a finite float64 array of this shape (x·x is finite only when every entry is)."""
    return type(x) is np.ndarray and x.dtype == _F64 and x.shape == shape and isfinite(x.dot(x))


FALLBACK_DAMPING = 1e-3
"""Relative damping of the ideal mapping where X is rank deficient (singular configuration)."""


@dataclass
class Command:
    """What one controller commands at one step.

    Attributes:
        controller: controller name.
        tau: actuated torques the controller asked for, N or N·m (k).
        tau_applied: after actuator saturation (what the plant receives).
        force: force the applied torques produce, Eq. 23 (m; N or N·m).
        limits_hit: indices of the actuated joints at or beyond their limit.
        status: "ok", or why not (e.g. "damped: rank 2 < 3", the QP's status).
        iterations: solver iterations (0 for the closed-form mappings).
        solve_time: seconds spent computing the torques (excluding the shared terms).
        fallback: the QP fell back to scaled ideal torques.
        damped: a damped mapping was used at a rank-deficient state.
        solver_status: the QP's ``Solution.solver_status`` (``"skipped"``: the ideal torques
            were within the limits, ``"active_set"``: the warm-started active-set method, else
            the backend's own status); empty for the closed-form mappings.
    """

    controller: str
    tau: np.ndarray
    tau_applied: np.ndarray
    force: np.ndarray
    limits_hit: np.ndarray
    status: str = "ok"
    iterations: int = 0
    solve_time: float = 0.0
    fallback: bool = False
    damped: bool = False
    solver_status: str = ""


class Controller:
    """Base: saturation and bookkeeping; subclasses implement :meth:`_torques`."""

    name = ""

    def __init__(self, robot: Robot, task: Task, null_damping: float = 0.0):
        self.robot = robot
        self.task = task
        self.null_damping = float(null_damping)
        self._lower = robot.torque_lower.copy()
        self._upper = robot.torque_upper.copy()
        self._lower.flags.writeable = self._upper.flags.writeable = False
        # a limit counts as hit within 1e-9 relative; infinite limits are never hit
        with np.errstate(invalid="ignore"):
            tol_u = 1e-9 * np.maximum(1.0, np.abs(self.upper))
            tol_l = 1e-9 * np.maximum(1.0, np.abs(self.lower))
            self._upper_hit = np.where(np.isfinite(self.upper), self.upper - tol_u, np.inf)
            self._lower_hit = np.where(np.isfinite(self.lower), self.lower + tol_l, -np.inf)
        # the saturation of the compiled fast path (wbc._fused), None on the pure-Python path
        self._limits = (
            None
            if _fused is None or self.lower.size != robot.num_actuated
            else _fused.Limits(self.lower, self.upper, self._lower_hit, self._upper_hit)
        )

    @property
    def lower(self) -> np.ndarray:
        """Lower torque limits (k; N or N·m), read-only: the saturation and the hit thresholds
        are derived from them once (build a new controller for other limits)."""
        return self._lower

    @property
    def upper(self) -> np.ndarray:
        """Upper torque limits (k; N or N·m), read-only (see ``lower``)."""
        return self._upper

    def _velocity(self, terms: TaskTerms, v) -> np.ndarray:
        """v validated (nv, finite; None: zero), unless it is the terms' own (already checked)."""
        if v is terms.v and v is not None:
            return v
        if v is None:
            return np.zeros(self.robot.nv)
        if _clean(v, self.robot._v_shape):
            return v
        return self.robot.check_velocity(v)  # raises InvalidInputError with the reason

    def tau0(self, terms: TaskTerms, v: np.ndarray) -> np.ndarray | None:
        """Null-space torque Γ₀ = −d · M v_a, None when d = 0.

        A damping of rate d (1/s) weighted by the actuated inertia M = Φ⁻¹: every joint's
        velocity decays with the time constant 1/d whatever its inertia, so the damping stays
        stable for light links (a plain −d·v_a with d in N·m·s/rad is stiff on a 0.1 kg wrist).
        """
        if self.null_damping == 0.0:
            return None
        if terms.v is v:  # the state's own velocity: M v_a is computed once for all controllers
            return -self.null_damping * terms.actuated_momentum
        v = self._velocity(terms, v)
        return -self.null_damping * terms.inertia_times(v[self.robot._index_a])

    def command(self, terms: TaskTerms, v: np.ndarray, force_desired: np.ndarray) -> Command:
        start = _clock()
        tau, extra = self._torques(terms, v, force_desired)
        return self._command_from(terms, tau, _clock() - start, extra)

    def _command_from(self, terms: TaskTerms, tau: np.ndarray, elapsed: float, extra: dict) -> Command:
        """Saturation, the force of the applied torques, the :class:`Command`."""
        over = tau >= self._upper_hit
        over |= tau <= self._lower_hit
        if _count(over):
            hit = over.nonzero()[0]
            applied = np.minimum(np.maximum(tau, self.lower), self.upper)
        else:  # within [lower + tol, upper − tol]: saturation changes nothing
            hit = _NO_HIT.copy()
            applied = tau.copy()
        force = terms.produced_force(applied)
        return Command(self.name, tau, applied, force, hit, solve_time=elapsed, **extra)

    def _fast_inputs(self, terms: TaskTerms, v, force) -> tuple | None:
        """(L_G, Γ₀) for the per-step fast path of :meth:`command` (the same torques, fewer Python
        calls): terms of this robot and task read off one Cholesky factor, X of full rank, a
        finite float64 force of the task's size; None otherwise (the general path decides)."""
        if not terms._fast or terms.robot is not self.robot or terms.task is not self.task:
            return None
        cache = terms.__dict__
        gram = cache.get("_gram")
        if gram is None:
            terms._core()
            gram = cache["_gram"]
        lg = gram[0]
        if lg is None or gram[1] < DEFAULT_RCOND or not _clean(force, (lg.shape[0],)):
            return None
        nd = self.null_damping
        if nd == 0.0:
            return lg, None
        if terms.v is v:  # the state's own velocity: M v_a shared by the controllers at this state
            mva = cache.get("actuated_momentum")
            if mva is None:
                mva = terms.actuated_momentum  # (zero without a velocity)
        elif _clean(v, self.robot._v_shape):
            mva = terms.inertia_times(v[self.robot._index_a])
        else:
            return None  # the general path validates v (and raises with the reason)
        return lg, -nd * mva

    def _finish(
        self,
        terms: TaskTerms,
        tau: np.ndarray,
        elapsed: float,
        status: str,
        solver_status: str,
        saturation: bool = True,
    ) -> Command:
        """The end of :meth:`command` for the fast paths: saturation, the produced force (as
        ``terms.produced_force``), the :class:`Command`."""
        fused = terms.__dict__.get("_fused")
        if fused is not None and self._limits is not None:  # one compiled call
            applied, force, hit = fused.finish(tau, self._limits, saturation)
            if force is None:
                force = terms.produced_force(applied)
            return Command(
                self.name, tau, applied, force, hit, status, 0, elapsed, False, False, solver_status
            )
        if saturation:
            over = tau >= self._upper_hit
            over |= tau <= self._lower_hit
            saturation = _count(over)
        if saturation:
            hit = over.nonzero()[0]
            applied = np.minimum(np.maximum(tau, self.lower), self.upper)
        else:
            hit = _NO_HIT.copy()
            applied = tau.copy()
        factor = terms.__dict__.get("_lambda_inv_factor")  # set by the fused terms
        if factor is not None:  # terms.produced_force(applied), inlined
            force, _ = _potrs(factor, terms._ya.T.dot(applied), 1)
        else:
            force = terms.produced_force(applied)
        return Command(self.name, tau, applied, force, hit, status, 0, elapsed, False, False, solver_status)

    def _torques(self, terms: TaskTerms, v: np.ndarray, force: np.ndarray) -> tuple[np.ndarray, dict]:
        raise NotImplementedError


class GeneralizedTransposeController(Controller):
    """Γ_a = (J*)ᵀ F (Eq. 8), the baseline.

    With ``null_damping`` > 0 the same null-space torque as the other controllers is added,
    (Nᵏ)ᵀ Γ₀, which by construction produces no end-effector force (X (Nᵏ)ᵀ = 0): the force this
    controller produces stays exactly that of Eq. 8, and redundant arms do not drift in their
    null space in long runs.
    """

    name = "generalized_transpose"

    def __init__(self, robot: Robot, task: Task, null_damping: float = 0.0):
        super().__init__(robot, task, null_damping)
        if robot.passive_joints and not robot.passive_is_root:
            raise UndefinedMappingError(
                "controller 'generalized_transpose' needs the passive joints at the root of the "
                f"tree; passive joints {list(robot.passive_joints)} are not. Remove it from the "
                "scenario's controllers."
            )
        self._zero_force = np.zeros(task.dim)

    def command(self, terms: TaskTerms, v: np.ndarray, force_desired: np.ndarray) -> Command:
        start = _clock()
        fast = self._fast_inputs(terms, v, force_desired)
        if fast is not None:  # as _torques: (J*)ᵀ F, plus (Nᵏ)ᵀ Γ₀ = the ideal torques of F = 0
            tau = terms._jhat_t @ force_desired
            if isfinite(tau.dot(tau)):
                tau0 = fast[1]
                if tau0 is not None:
                    null = ideal_from_gram(terms, fast[0], self._zero_force, tau0)
                    tau = tau + null if isfinite(null.dot(null)) else None
                if tau is not None:
                    return self._finish(terms, tau, _clock() - start, "ok", "")
        return Controller.command(self, terms, v, force_desired)

    def _torques(self, terms, v, force):
        tau = generalized_transpose_torques(self.robot, terms.q, self.task, force, terms=terms)
        tau0 = self.tau0(terms, v)
        if tau0 is not None:
            try:  # (Nᵏ)ᵀ Γ₀ is ideal_torques with zero force
                tau = tau + ideal_from_terms(terms, self._zero_force, tau0, check_tau0=False)
            except RankDeficientError:
                pass
        return tau, {}


class IdealController(Controller):
    """Γ_a = (Jᵏ)ᵀ F + (Nᵏ)ᵀ Γ₀ (Eq. 24–25); damped at rank-deficient states (flagged)."""

    name = "ideal"

    def command(self, terms: TaskTerms, v: np.ndarray, force_desired: np.ndarray) -> Command:
        start = _clock()
        fast = self._fast_inputs(terms, v, force_desired)
        if fast is not None:
            tau = ideal_from_gram(terms, fast[0], force_desired, fast[1])  # as ideal_from_terms
            if isfinite(tau.dot(tau)):
                return self._finish(terms, tau, _clock() - start, "ok", "")
        return Controller.command(self, terms, v, force_desired)

    def _torques(self, terms, v, force):
        if terms.robot is not self.robot or (terms.task is not self.task and terms.task != self.task):
            raise InvalidInputError("terms were computed for another robot or task")
        tau0 = self.tau0(terms, v)
        try:
            return ideal_from_terms(terms, force, tau0, check_tau0=False), {}
        except RankDeficientError as exc:
            tau = ideal_from_terms(terms, force, tau0, FALLBACK_DAMPING)
            return tau, {"damped": True, "status": f"damped: rank {exc.rank} < {exc.required}"}


class QPControllerAdapter(Controller):
    """The torque-limited QP (:class:`wbc.control.qp.QPController`), which never exceeds the limits."""

    name = "qp"

    def __init__(self, robot: Robot, task: Task, null_damping: float = 0.0, **settings):
        super().__init__(robot, task, null_damping)
        from wbc.control.qp import QPController

        self.qp = QPController(robot, task, torque_limits=(self.lower, self.upper), **settings)
        self._checked_limits = None  # the QP's limit data whose thresholds were compared

    def command(self, terms: TaskTerms, v: np.ndarray, force_desired: np.ndarray) -> Command:
        start = _clock()
        qp = self.qp
        if terms._fast and terms.robot is self.robot and terms.task is self.task:
            tau0 = self.tau0(terms, v)
            tau = qp.shortcut_torques(terms, force_desired, tau0)
            if tau is not None:  # strictly within the QP's limits: what solve() returns here
                elapsed = _clock() - start
                lim = qp.limit_data
                if lim is not self._checked_limits:  # the same thresholds as the saturation's?
                    self._checked_limits = lim
                    self._same_thresholds = bool(
                        np.array_equal(lim.hi_at, self._upper_hit)
                        and np.array_equal(lim.lo_at, self._lower_hit)
                    )
                return self._finish(terms, tau, elapsed, "solved", "skipped", not self._same_thresholds)
            tau, extra = self._solve(terms, v, force_desired, tau0)  # the same Γ₀
            return self._command_from(terms, tau, _clock() - start, extra)
        return Controller.command(self, terms, v, force_desired)

    def _torques(self, terms, v, force):
        tau0 = self.tau0(terms, v)
        tau = self.qp.shortcut_torques(terms, force, tau0)
        if tau is not None:  # what solve() returns here, without building its Solution
            return tau, {
                "status": "solved",
                "iterations": 0,
                "fallback": False,
                "damped": False,
                "solver_status": "skipped",
            }
        return self._solve(terms, v, force, tau0)

    def _solve(self, terms, v, force, tau0):
        sol = self.qp.solve(terms.q, v, force, tau0, terms=terms)
        extra = {
            "status": str(sol.status),
            "iterations": int(sol.iterations),
            "fallback": bool(sol.fallback),
            "damped": bool(getattr(sol, "damped", False)),
            "solver_status": str(sol.solver_status),
        }
        return np.asarray(sol.tau, dtype=float), extra


CONTROLLER_CLASSES = {
    "generalized_transpose": GeneralizedTransposeController,
    "ideal": IdealController,
    "qp": QPControllerAdapter,
}


def make_controller(name: str, robot: Robot, task: Task, null_damping: float = 0.0) -> Controller:
    """Build a controller by name (``generalized_transpose``, ``ideal``, ``qp``)."""
    try:
        cls = CONTROLLER_CLASSES[name]
    except KeyError:
        raise InvalidInputError(
            f"unknown controller {name!r}; valid: {', '.join(CONTROLLER_CLASSES)}"
        ) from None
    return cls(robot, task, null_damping)
