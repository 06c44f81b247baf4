"""The ``qp`` controller: actuated torques under the underactuated dynamics and torque limits.

:class:`QPController` is the one QP controller: ``QPController(robot, task, ..., contacts=None)``
solves the problem below (:class:`FreeQP`) and, with ``contacts=``, the contact QP of
:mod:`wbc.control.contact_qp` (:class:`~wbc.control.contact_qp.ContactQP`: torque limits, friction
cones and centre-of-pressure limits on the contact forces); both return a
:class:`~wbc.control.solution.Solution` from ``solve(q, v, force_desired, tau0=None)``.
:class:`ContactQPController` is a thin alias with the contacts as third argument.

The problem
-----------
Decision variables: joint accelerations q̈ (nv) and actuated torques Γ_a (k)::

    minimise    ‖F(Γ_a) − F_d‖²_{Λ⁻¹}   then, among the minimisers,   ‖(I − E Eᵀ) R (Γ_a − Γ₀)‖²
    subject to  A q̈ + h(q, v) = Sᵀ Γ_a          (rigid-body dynamics; passive joints unactuated)
                τ_min ≤ Γ_a ≤ τ_max              (torque limits, a box)

F(Γ_a) = J̄ᵀ Sᵀ Γ_a = X Γ_a is the end-effector force the torques produce (Eq. 23, with S of
Eq. 21–22) and Λ⁻¹ = J A⁻¹ Jᵀ (Eq. 19) is the dynamically consistent metric:
‖F − F_d‖²_{Λ⁻¹} = ‖ẍ − ẍ_d‖²_Λ, the task-acceleration error weighted by the task inertia. The
secondary objective chooses among the torques that give the optimal force the one closest to a
posture/damping torque Γ₀ in the acceleration-energy metric — the null-space choice of the
``ideal`` mapping (Eq. 24–25, :mod:`wbc.control.mappings`); Γ₀ = 0 by default.

Elimination of q̈ (what is solved)
---------------------------------
The dynamics equality gives q̈ = A⁻¹ (Sᵀ Γ_a − h) for every Γ_a, and the task acceleration
ẍ = J q̈ + J̇ v = J A⁻¹ Sᵀ Γ_a + (J̇ v − J A⁻¹ h). The bracket is the drift (the task acceleration
at zero torque); the force of the torques is Λ times the rest, Λ J A⁻¹ Sᵀ Γ_a = X Γ_a. So h(q, v)
— velocity and gravity — drops out of the objective and q̈ is eliminated exactly: the QP is solved
in Γ_a alone (k variables, box constraints only, no equality rows) and q̈ is recovered afterwards
(``Solution.acceleration``, evaluated on first access). The answer is that of the dense (q̈, Γ_a)
problem. (Gravity compensation, if wanted, goes into Γ₀ or is added by the caller.)

Matrices (from :mod:`wbc.dynamics.terms`)
-----------------------------------------
Y = A⁻¹ Jᵀ and Y_a its actuated rows (k × m): X = Λ Y_aᵀ. M = Φ⁻¹ (the Schur complement of the
passive block) = L_M L_Mᵀ, R = L_M⁻¹ (Rᵀ R = Φ = S A⁻¹ Sᵀ, ‖R Γ‖² = Γᵀ Φ Γ is the acceleration
energy, Gauss's principle), D = L_Mᵀ Y_a (X = Λ Dᵀ R), G = Dᵀ D = L_G L_Gᵀ, E = D L_G⁻ᵀ an
orthonormal basis of the range of D, Λ⁻¹ = L_c L_cᵀ. In ½ Γᵀ H Γ + gᵀ Γ form:

* primary ½ ‖P Γ − p‖², P = L_c⁻¹ Y_aᵀ (m × k), p = L_cᵀ F_d: ‖P Γ − p‖ = ‖X Γ − F_d‖_{Λ⁻¹},
  Pᵀ P = Xᵀ Λ⁻¹ X;
* secondary ½ (Γ − Γ₀)ᵀ H₂ (Γ − Γ₀), H₂ = Φ − W_E W_Eᵀ = Rᵀ (I − E Eᵀ) R with W_E = Rᵀ E = Y_a L_G⁻ᵀ,
  the Φ-metric projector onto the force null space (positive definite on the null space of X);
* the QP the backend solves: H = Pᵀ P + ε H₂, g = −Pᵀ p − ε H₂ Γ₀ (positive definite for ε > 0).

When X is rank deficient (rank < m: too few actuators, or a singular configuration) E comes from an
SVD of D (its rank columns); when J A⁻¹ Jᵀ itself is singular a pseudo-inverse square root of Λ⁻¹
replaces L_c. Both set ``Solution.damped``.

ε, and the exact (lexicographic) answer
---------------------------------------
Both terms vanish at the ideal torques Γ* = R⁻¹ [(Dᵀ)⁺ Λ⁻¹ F_d + (I − E Eᵀ) R Γ₀] (X Γ* = F_d and
the null-space part of R Γ* is that of R Γ₀), so for every ε > 0 the unconstrained minimiser is
*exactly* ``ideal_torques(…, force, tau0)``: when no torque limit binds the QP returns the ideal
torques. When limits bind, the ε-QP trades a little force error against the secondary term: its
primary optimum is perturbed by at most ε · f₂. ε is given relative to the primary's scale in the
mass-normalised coordinates y = R Γ, where the primary Hessian D Λ Dᵀ has eigenvalues in (0, 1]
(all 1 on a fully actuated robot): ε_abs = ``secondary_weight`` · trace(D Λ Dᵀ). The default is
1e-8. The backend's answer is also limited by its own tolerance (``docs/qp.md`` has the
measured force errors with ProxSuite's default and tighter tolerances), which is why the polish is
on by default.

The polish (``polish=True``, default) then removes ε altogether: starting from the backend's active
set it solves the lexicographic problem — primary exactly, secondary among the primary's minimisers,
i.e. the limit ε → 0 — by the active-set method of :class:`~wbc.control.active_set.ActiveSet` and
accepts the result only when its KKT conditions hold. The force error then matches an independent
bounded least-squares solve (``scipy.optimize.lsq_linear``; ``docs/qp.md``), and the torques do not
depend on ε or on the backend's tolerance: every backend returns the same ones. If that finds no
verified active set (or X is rank deficient), the scaled lexicographic polish
(:func:`~wbc.control.polish.polish_lexicographic`), then the exact optimum of the ε-QP
(:func:`~wbc.control.polish.polish_weighted`), else the backend's answer clipped into the limits, is
used.

Speed: shortcut, active set, scaling, warm start
------------------------------------------------
With ``shortcut=True`` (default) the backend is called only when no verified optimum is found
without it:

* if the ideal torques are within the limits they are the optimum (the unconstrained minimiser is
  feasible) and are returned as they are (``solver_status="skipped"``);
* else (with ``polish=True`` and X of full rank) the lexicographic problem is solved directly by a
  primal–dual active-set method warm-started with the previous step's active set (limits tend to
  stay active from one 1 ms step to the next: one linear solve in most steps), with a primal
  active-set phase when the primal–dual rounds do not settle, verified by the KKT conditions
  (``solver_status="active_set"``, ``iterations`` = the number of linear solves). For a working
  set that leaves the force reachable, the optimum is the ideal torques plus the least
  acceleration-energy correction that keeps the force: Γ = Γ* + N_{:,a} N_aa⁻¹ (x_a − Γ*_a) with
  N = L_M (I − E Eᵀ) L_Mᵀ the inertia of the force null space (E an orthonormal basis of the
  range of D) — one Cholesky factorisation of the small N_aa, whose solution is the multiplier of
  the held torques; otherwise a least-squares solve of the primary on the few free torques (see
  :class:`~wbc.control.active_set.ActiveSet`). Where the compiled core is built (not with
  ``exact_force``) this runs in it first (:func:`~wbc.control.active_set.first_solve`): the exact
  optimum on the first working set, else on the working set of the ε-QP found by a compiled
  box-QP active-set method — for a new state, unrelated to the previous step, the previous active
  set is no guess, and this costs a few µs where the Python rounds cost tens each; the Python
  method finishes from that working set when the compiled KKT test does not verify it. Only if
  this fails is the backend called (its answer is then polished).

For the backend the QP is Jacobi-scaled (Γ = c · d ∘ z with d_i = H_ii^{-1/2} and c the magnitude
of the warm start), so that every backend sees a unit-diagonal Hessian, O(1) variables and
tolerances relative to the problem. The default backend is one ProxSuite dense QP with box
constraints kept alive across steps (``init`` once, ``update`` each step), warm-started with the
ideal torques clipped into the limits (``InitialGuess.WARM_START``, not
``WARM_START_WITH_PREVIOUS_RESULT``: see ``docs/qp.md``; with box constraints the duals cannot be
passed to ``solve(x, y, z)``, so z = None). Other
backends go through ``qpsolvers`` (``initvals`` = the same warm start). ``shortcut=False`` calls the
backend at every step (for comparison, or to use a particular backend's answer).

Bounded solve time (``docs/reliability.md``, "The free QP, bounded")
--------------------------------------------------------------------
A 1 kHz loop needs every step within ~2 ms, whatever the input. With ``shortcut`` and ``polish``
on, the default backend and DAQP installed (a dependency; not with ``exact_force``):

* the Python active-set method after the compiled first solve has :data:`SHORTCUT_STEPS` primal
  steps (was 3 k + 10: up to 6 ms on the humanoid when it then failed);
* where it gives up (out of steps, or a working set it cannot solve) or X is rank deficient, the
  ε-QP goes to DAQP's dual active set (:mod:`wbc.control.qp_daqp`: the exact ε-QP optimum and its
  active set in O(k²) per limit change) instead of ProxSuite, then DAQP again with ε =
  :data:`CONTINUATION_EPS` (the ε-QP tends to the lexicographic problem as ε → 0) from that set;
  from its answer the exact method — :class:`~wbc.control.active_set.ActiveSet` (X of full rank,
  :data:`POLISH_STEPS` steps, its answer certified) or
  :func:`~wbc.control.polish.polish_lexicographic` (:data:`POLISH_ROUNDS` rounds and
  :data:`POLISH_STEPS` steps; was 8 and 3 k + 10: up to 11 ms) — and no second run of the
  shortcut's method on the same problem;
* an answer no exact method settled on (the ε-QP's exact optimum by
  :func:`~wbc.control.polish.polish_weighted`, or the backend's own) is ``solved`` only when
  :func:`~wbc.control.polish.lexicographic_certificate` certifies it (KKT multipliers at
  :data:`VERIFY_TOL`, the force error within 1e-8 of the optimum's by a Frank–Wolfe gap), else it
  is a flagged fallback: ``status="max_iter"``, ``fallback=True``, the ε-QP's optimum (within the
  limits) as torques and the reason in ``message`` — never an unflagged non-optimum. The ProxSuite
  path (``shortcut=False``, or DAQP missing) applies the same certificate (not ``exact_force``,
  where the ε-QP's optimum on P Γ = p is the problem's).

Failures never give NaN torques
-------------------------------
Shape errors (a programming error) raise :class:`~wbc.exceptions.InvalidInputError`, as does a
non-unit quaternion. Non-finite values in q, v, the force or Γ₀ (a sensor glitch at run time), an
infeasible problem, a backend that did not converge or failed: ``solve`` returns a
:class:`~wbc.control.solution.Solution` with ``fallback=True``, the reason in ``status``/``message`` and the
backend's own status in ``solver_status``; its torques are the ideal torques scaled uniformly into
the limits (the force direction is kept, its magnitude reduced). With a non-finite configuration no
torque can be computed and the fallback is zero torque; non-finite entries of the force or Γ₀
count as zero in the fallback. Finite inputs so large that the ideal torques overflow float64 give
``status="invalid_input"`` with the ideal torques (computed at unit scale) scaled into the limits;
integers too large for a float raise :class:`~wbc.exceptions.InvalidInputError` (a programming
error, like a wrong shape). When X is rank deficient the warm start and the fallback use the
damped ideal torques (``damping``, as ``ideal_torques(..., damping=...)``); the QP itself stays
well posed and returns the constrained best effort.

``exact_force=True`` turns the force into a hard equality X Γ_a = F_d (P Γ = p): the QP then
minimises the secondary term only. When the limits cannot hold that equality the backend reports
the problem infeasible and the solution is the scaled ideal torques with ``status="infeasible"``."""

from __future__ import annotations

import time
import warnings
from math import isfinite

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import LinAlgError

from wbc.control import qp_daqp
from wbc.control import solution as _st
from wbc.control.active_set import ActiveSet, TorqueLimits, first_solve
from wbc.control.contact_qp import ContactQP, ContactQPController  # noqa: F401  (re-exported)
from wbc.control.mappings import ideal_from_gram
from wbc.control.optimality import UnstatedProblem
from wbc.control.polish import lexicographic_certificate, polish_lexicographic, polish_weighted
from wbc.control.qp_backends import (
    BIG,
    NATIVE_SOLVER,
    PROXSUITE_DEFAULTS,
    QPSOLVERS_DEFAULTS,
    BackendResult,
    import_proxsuite,
    import_qpsolvers,
    proxsuite_status,
    qpsolvers_status,
)
from wbc.control.qp_common import (
    ABSURD_RATIO,
    BACKEND_RATIO,
    NO_LIMITS,
    LazyAcceleration,
    LazyForce,
    as_vector,
    check_positive,
    check_robot_task,
    checked_proxsuite_settings,
    non_finite_message,
    scale_into,
)
from wbc.control.qp_controller import QPController
from wbc.control.qp_problem import LexicographicProblem, ReducedProblem, ScaledQP, scaled_qp
from wbc.control.solution import Solution
from wbc.dynamics.task_terms import DEFAULT_RCOND, TaskTerms, compute_task_terms
from wbc.exceptions import InvalidInputError
from wbc.model.robot import Robot, parse_torque_limits
from wbc.model.task import Task
from wbc.util.linalg import count_nonzero as _count_nonzero

_F64 = np.dtype(np.float64)

DEFAULT_SECONDARY_WEIGHT = 1e-8
"""ε of the null-space secondary term, relative to the primary's scale (see the module doc)."""

DEFAULT_DAMPING = 1e-3
"""Damping of the ideal torques used as warm start / fallback when X is rank deficient."""

SKIPPED = "skipped"
"""``Solution.solver_status`` of a step solved without calling the backend (``shortcut``)."""

ACTIVE_SET = "active_set"
"""``Solution.solver_status`` of a step solved by the warm-started active-set method alone."""

_MSG_SKIPPED = "the ideal torques are within the limits: they are the QP optimum (backend not called)"
TINY_INPUT = 1e-100
"""Desired forces and Γ₀ all below this (N, N·m) give zero torques without a solver: the optimum
is below 1e-100 N·m, a scale at which float64 cannot solve the problem (subnormal numbers), and
the solver would only run into its iteration caps."""
_MSG_TINY = (
    f"force_desired and tau0 below {TINY_INPUT:g}: zero torques (the exact optimum is smaller; "
    "backend not called)"
)
_MSG_ACTIVE_SET = "exact optimum of the warm-started active-set method, KKT verified (backend not called)"

SHORTCUT_STEPS = 30
"""Primal steps of the shortcut's active-set method after the compiled first solve (one linear
solve each, 50–100 µs on the 31-torque humanoid): past them the step goes to the backend (DAQP
where installed) instead of running up to 3 k + 10 steps (103 on the humanoid; a failed run cost
up to 6 ms). On the fuzz the method settles within 37 rounds when it settles at all (p90 28), so
30 keeps those steps exact and on this path (8 sent another 0.6 % of the humanoid's steps to the
slower bounded path: ``docs/reliability.md``, "The free QP, bounded"). The pure-Python path and
``exact_force`` keep 3 k + 10."""

POLISH_ROUNDS = 3
"""Primal–dual rounds of :func:`~wbc.control.polish.polish_lexicographic` with the shortcut on
(after DAQP or ProxSuite; 8 with ``shortcut=False``): from the ε-QP's exact active set it settles
in one or two, or not at all."""

POLISH_STEPS = 6
"""Primal steps of :func:`~wbc.control.polish.polish_lexicographic` with the shortcut on (3 k + 10
with ``shortcut=False``; an SVD or KKT solve each, ~100 µs on the humanoid), and of the second
run of :class:`~wbc.control.active_set.ActiveSet` from DAQP's small-ε working set; past them the
ε-QP's exact optimum is solved only if certified (:data:`VERIFY_TOL`), else flagged."""

CONTINUATION_EPS = 1e-12
"""ε of the second DAQP solve where the exact polish did not settle from the ε-QP's answer,
relative to the scaled primary's largest diagonal entry."""

VERIFY_TOL = 1e-6
"""Relative tolerance of the KKT certificate (:func:`~wbc.control.polish.lexicographic_certificate`)
an answer must pass to be reported solved when no exact lexicographic method settled on it (the
ε-QP's optimum, or the backend's answer); else it is a flagged fallback."""


class FreeQP(QPController, kind="free"):
    """The QP of this module (no contacts), behind :class:`QPController` (``QPController(robot,
    task, ...)`` builds one and calls it); its arguments are :class:`QPController`'s that apply
    without contacts. The formulation, its equation mapping and the failure behaviour are in the
    module docstring.
    """

    def __init__(
        self,
        robot: Robot,
        task: Task,
        torque_limits=None,
        solver: str = NATIVE_SOLVER,
        *,
        exact_force: bool = False,
        secondary_weight: float = DEFAULT_SECONDARY_WEIGHT,
        warm_start: bool = True,
        polish: bool = True,
        shortcut: bool = True,
        damping: float = DEFAULT_DAMPING,
        rcond: float = DEFAULT_RCOND,
        contacts=None,
        **solver_settings,
    ):
        if contacts is not None:
            raise InvalidInputError(
                "FreeQP has no contacts; build QPController(robot, task, ..., contacts=...) "
                "for the contact QP"
            )
        for option in ("hold", "motion_weight"):
            if option in solver_settings:
                raise InvalidInputError(
                    f"{option} applies only with contacts (QPController(..., contacts=[...], {option}=...))"
                )
        check_robot_task(robot, task)
        self.robot = robot
        self.task = task
        self._km = (robot.num_actuated, task.dim)
        self._limits: tuple[np.ndarray, np.ndarray] | None = None
        if torque_limits is not None:
            self.set_torque_limits(torque_limits)
        check_positive(secondary_weight=secondary_weight, damping=damping, rcond=rcond)
        self.exact_force = bool(exact_force)
        self.secondary_weight = float(secondary_weight)
        self.warm_start = bool(warm_start)
        self.polish = bool(polish)
        self.shortcut = bool(shortcut)
        self.damping = float(damping)
        self.rcond = float(rcond)
        if not isinstance(solver, str):
            raise InvalidInputError(f"solver must be a backend name, got {solver!r}")
        self.solver = solver
        self._qp = None  # the persistent ProxSuite QP
        self._qp_dims: tuple[int, int] | None = None
        self._side: np.ndarray | None = None  # last step's active set (+1 upper, −1 lower)
        self._as: ActiveSet | None = None  # this step's active-set solver, if built
        self._lim: TorqueLimits | None = None
        self._snapshot: tuple | None = None  # (limit data, copies of its limits) for the results
        if solver == NATIVE_SOLVER:
            self._proxqp = import_proxsuite()
            self._settings = checked_proxsuite_settings(
                self._proxqp,
                solver_settings,
                PROXSUITE_DEFAULTS,
                managed_hint="pass warm_start=True (ideal torques clipped into the limits) "
                "or warm_start=False (cold)",
            )
            self._qpsolvers = None
        else:
            self._qpsolvers = import_qpsolvers(solver)
            self._settings = dict(QPSOLVERS_DEFAULTS.get(solver, {}))
            self._settings.update(solver_settings)
        errors: tuple[type[BaseException], ...] = (ValueError, RuntimeError, ArithmeticError, TypeError)
        if self._qpsolvers is not None:
            errors += (self._qpsolvers.QPError,) if hasattr(self._qpsolvers, "QPError") else ()
        self._backend_errors = errors
        if self.shortcut and self.polish and self._qpsolvers is None:
            qp_daqp.available()  # import DAQP now, not in the first step that needs it

    # ------------------------------------------------------------------ limits
    def set_torque_limits(self, limits) -> None:
        """Replace the torque limits (same forms as the constructor; None: follow the robot)."""
        if limits is None:
            self._limits = None
            return
        self._limits = parse_torque_limits(limits, self.robot.num_actuated)

    @property
    def limit_data(self) -> TorqueLimits | None:
        """The tolerances of the limits of the last step (``active_limits`` thresholds, the
        active-set method's), None before the first step."""
        return self._lim

    def _limit_data(self, lower, upper) -> TorqueLimits:
        """Tolerances derived from the limits, recomputed when they change (even in place)."""
        lim = self._lim
        if (
            lim is None
            or lim.lower is not lower
            or lim.upper is not upper
            or lim.key != lower.tobytes() + upper.tobytes()
        ):
            lim = self._lim = TorqueLimits(lower, upper)
        return lim

    def reset(self) -> None:
        """Forget the persistent backend problem (the next step re-initialises it)."""
        self._qp = None
        self._qp_dims = None
        self._side = None

    # ------------------------------------------------------------------ the control step
    def solve(
        self,
        q: ArrayLike,
        v: ArrayLike | None,
        force_desired: ArrayLike,
        tau0: ArrayLike | None = None,
        *,
        terms: TaskTerms | None = None,
    ) -> Solution:
        """Actuated torques for one control step.

        Args:
            q: configuration (nq; Pinocchio convention, quaternion x, y, z, w).
            v: velocity (nv; m/s or rad/s), or None for zero; used only for the accelerations
                ``Solution.acceleration`` (the torques do not depend on it, see the module doc).
            force_desired: desired end-effector force F_d (m; N for linear rows, N·m for angular).
            tau0: secondary actuated torque Γ₀ (k; N or N·m), e.g. a posture or damping torque;
                only its force-null-space part acts. Default zero.
            terms: the :class:`~wbc.dynamics.terms.TaskTerms` at q if already computed (they are reused
                from the robot's cache anyway when the state is the same).

        Returns:
            A :class:`~wbc.control.solution.Solution`: always finite torques within the limits.

        Raises:
            InvalidInputError: an argument of the wrong shape or type, or a non-unit quaternion
                (non-finite values do not raise: they give a fallback solution).
        """
        start = time.perf_counter()
        self._as = None
        self._capped = False
        q, v, force, tau0, bad = self._inputs(q, v, force_desired, tau0, terms)
        if bad is not None and bad[0][1]:  # no configuration: nothing can be computed
            return self._invalid(start, force, np.zeros(self._km[0]), None, bad, q_ok=False)
        if terms is not None:
            if terms.robot is not self.robot or (terms.task is not self.task and terms.task != self.task):
                raise InvalidInputError("terms were computed for another robot or task")
            t = terms
        else:
            t = compute_task_terms(self.robot, q, self.task)
        pb = ReducedProblem(t, self.secondary_weight, self.rcond)
        if bad is not None:
            f_safe = np.where(np.isfinite(force), force, 0.0)
            t_safe = None if tau0 is None else np.where(np.isfinite(tau0), tau0, 0.0)
            return self._invalid(start, force, pb.ideal(f_safe, t_safe, self.damping), pb, bad, q_ok=True)

        if not force.dot(force) > TINY_INPUT**2 and (tau0 is None or not tau0.dot(tau0) > TINY_INPUT**2):
            return self._zero(start, pb, t, q, v, force, tau0)
        ideal = pb.ideal(force, tau0, self.damping)
        lim = self._limit_data(self.torque_lower, self.torque_upper)
        if pb.overflow is None and tau0 is not None and not tau0.dot(tau0) <= lim.absurd2:
            big = float(np.abs(tau0).max(initial=0.0))
            if big > lim.absurd:
                top = float(np.abs(ideal).max(initial=0.0)) or 1.0
                pb.overflow = (ideal / top, top)  # an absurd Γ₀: no solver can do better
        if pb.overflow is not None:
            return self._too_large(start, force, tau0, pb, t, q, v)
        if self.shortcut and not pb.damped:
            sol = self._without_backend(start, pb, t, q, v, force, tau0, ideal, lim)
            if sol is not None:
                return sol
        bound = lim.absurd * (BACKEND_RATIO / ABSURD_RATIO)
        if not ideal.dot(ideal) <= bound * bound:
            top = float(np.abs(ideal).max(initial=0.0))
            if top > bound:  # far beyond the limits: the backend would only run into its caps
                pb.overflow = (ideal / top, top)
                return self._too_large(start, force, tau0, pb, t, q, v)
        return self._with_backend(start, pb, t, q, v, force, tau0, ideal)

    def _bounded(self, pb) -> bool:
        """Whether this step's ε-QP goes to DAQP (:mod:`wbc.control.qp_daqp`): with the
        shortcut, the polish and the default backend, not ``exact_force``, DAQP installed, and
        either X rank deficient (no shortcut: ProxSuite and the polish were the slow path) or the
        shortcut's active-set method out of steps (:data:`SHORTCUT_STEPS`)."""
        return (
            self.shortcut
            and self.polish
            and self._qpsolvers is None
            and not self.exact_force
            and (pb.damped or self._capped)
            and qp_daqp.available()
        )

    def _stated(self, pb: ReducedProblem, force: np.ndarray, tau0) -> LexicographicProblem:
        """The step's problem, kept by its result for :meth:`Solution.check` (``force`` is the
        result's own copy; Γ₀ and the limits are copied, the limits once per change of them: the
        caller may reuse its arrays)."""
        lim = self._lim  # this step's (``_limit_data`` renews it when the limits change)
        snap = self._snapshot
        if snap is None or snap[0] is not lim:
            snap = self._snapshot = (lim, lim.lower.copy(), lim.upper.copy())
        return LexicographicProblem(
            pb, force, None if tau0 is None else tau0.copy(), snap[1], snap[2], self.exact_force
        )

    def _zero(self, start, pb, t, q, v, force, tau0) -> Solution:
        """Zero torques for inputs below :data:`TINY_INPUT` (no backend call)."""
        zero = np.zeros(self._km[0])
        fd = force.copy()
        return Solution(
            tau=zero,
            _force=LazyForce(pb, zero),
            force_desired=fd,
            status=_st.SOLVED,
            solver_status=SKIPPED,
            solver=self.solver,
            active_limits=self._limit_data(self.torque_lower, self.torque_upper).at_limits(zero),
            damped=pb.damped,
            _acceleration=LazyAcceleration(t, q.copy(), v.copy(), zero),
            message=_MSG_TINY,
            polished=True,
            total_time=time.perf_counter() - start,
            _problem=self._stated(pb, fd, tau0),
        )

    def _inputs(self, q, v, force_desired, tau0, terms):
        """(q, v, force, tau0, bad) checked: shapes raise InvalidInputError; ``bad`` lists the
        non-finite entries per argument (q first), None when every entry is finite."""
        robot = self.robot
        k, m = self._km
        if terms is not None and type(terms) is not TaskTerms and not isinstance(terms, TaskTerms):
            raise InvalidInputError(
                f"terms must be the wbc.TaskTerms of this state (compute_terms without contacts), "
                f"got {type(terms).__name__}"
            )
        if terms is not None and q is terms.q:  # validated by compute_terms
            bad_q = []
        else:
            q, bad_q = as_vector(q, robot.nq, "q (configuration)")
        if v is None:
            v, bad_v = np.zeros(robot.nv), []
        elif terms is not None and v is terms.v:
            bad_v = []
        else:
            v, bad_v = as_vector(v, robot.nv, "v (velocity)")
        force, bad_f = as_vector(force_desired, m, "force_desired")
        tau0, bad_t = (None, []) if tau0 is None else as_vector(tau0, k, "tau0")
        if bad_q or bad_v or bad_f or bad_t:
            return q, v, force, tau0, [("q", bad_q), ("v", bad_v), ("force_desired", bad_f), ("tau0", bad_t)]
        return q, v, force, tau0, None

    def _without_backend(self, start, pb, t, q, v, force, tau0, ideal, lim) -> Solution | None:
        """The step's solution when no backend call is needed, else None: the ideal torques when
        they are within the limits (they are the optimum), else (with ``polish``) the verified
        optimum of the warm-started active-set method."""
        near = ideal >= lim.hi_at
        near |= ideal <= lim.lo_at
        if not _count_nonzero(near):  # strictly within the limits (the common case)
            inside, active = True, NO_LIMITS
        else:
            out = ideal > lim.upper
            out |= ideal < lim.lower
            inside, active = not out.any(), near.nonzero()[0]
        if inside:
            # the unconstrained optimum is feasible, hence the QP's optimum: no backend call
            self._side = None
            fd = force.copy()
            return Solution(
                tau=ideal,
                _force=LazyForce(pb, ideal),
                force_desired=fd,
                status=_st.SOLVED,
                solver_status=SKIPPED,
                solver=self.solver,
                active_limits=active.copy(),
                _acceleration=LazyAcceleration(t, q.copy(), v.copy(), ideal),
                message=_MSG_SKIPPED,
                polished=True,
                total_time=time.perf_counter() - start,
                _problem=self._stated(pb, fd, tau0),
            )
        if not self.polish:
            return None
        t_as = time.perf_counter()
        out = self._active_set(pb, force, tau0, ideal, lim)
        if out is None:
            return None
        tau, rounds = out
        now = time.perf_counter()
        fd = force.copy()
        return Solution(
            tau=tau,
            _force=LazyForce(pb, tau),
            force_desired=fd,
            status=_st.SOLVED,
            solver_status=ACTIVE_SET,
            iterations=rounds,
            solve_time=now - t_as,
            solver=self.solver,
            active_limits=lim.at_limits(tau),
            _acceleration=LazyAcceleration(t, q.copy(), v.copy(), tau),
            message=_MSG_ACTIVE_SET,
            polished=True,
            total_time=now - start,
            _problem=self._stated(pb, fd, tau0),
        )

    def _with_backend(self, start, pb, t, q, v, force, tau0, ideal) -> Solution:
        """The step's solution from the backend (polished when ``polish``), or the fallback: the
        ideal torques scaled into the limits, when it fails."""
        k, m = self._km
        lower, upper = self.torque_lower, self.torque_upper
        sqp = scaled_qp(pb, force, tau0, ideal, lower, upper, self.exact_force)
        bounded = self._bounded(pb)
        res = None
        if bounded:
            res = qp_daqp.solve_box(sqp, self._side)
            if res is not None and res.status != _st.SOLVED:
                res = None  # ProxSuite instead
        if res is None:
            bounded = False
            res = self._call_backend(sqp)
        status = res.status
        message = res.message
        polished = exact = False
        fallback = False
        if status == _st.SOLVED and (res.x is None or not np.all(np.isfinite(res.x))):
            status, message = _st.SOLVER_ERROR, "the backend reported success but no finite x"
        if status == _st.SOLVED:
            z = res.x
            if self.polish:
                try:
                    out, exact, why = self._polish(pb, force, tau0, ideal, sqp, z, res.z, self.shortcut)
                except (LinAlgError, ValueError) as exc:
                    out, exact, why = None, False, f"the polish failed ({type(exc).__name__})"
                if out is not None:
                    z = out
                    polished = True
                if not exact and not self.exact_force:
                    # no exact lexicographic method settled: the answer (the ε-QP's exact optimum
                    # or the backend's own) is solved only if multipliers certify its KKT
                    # conditions (``polish.lexicographic_certificate``), else a flagged fallback
                    what = "the exact optimum of the ε-QP" if polished else "the backend's answer"
                    if not why:
                        message = (
                            f"{what}: KKT conditions of the lexicographic problem certified to "
                            f"{VERIFY_TOL:g} (the exact polish found no working set within its steps)"
                        )
                    else:
                        status, fallback = _st.MAX_ITER, True
                        message = (
                            f"the exact lexicographic polish did not settle within its steps and "
                            f"{what} is not certified optimal ({why}); fallback: {what}, within "
                            "the limits"
                        )
            tau = np.minimum(np.maximum(z * sqp.sd, lower), upper)
            active = self._limit_data(lower, upper).at_limits(tau)
            side = np.zeros(k, dtype=np.int8)
            ta = tau.take(active)
            side[active] = np.where(upper.take(active) - ta <= ta - lower.take(active), 1, -1)
            self._side = side if active.size else None
            self._side_ideal = ideal
        else:
            tau = scale_into(ideal, lower, upper)
            fallback = True
            active = self._limit_data(lower, upper).at_limits(tau)
            message = (
                message or f"backend status {res.solver_status}"
            ) + "; fallback: the ideal torques scaled into the limits"
        if pb.damped and not message:
            message = (
                f"X = J̄ᵀSᵀ has rank {pb.rank} < {m}: warm start from the damped ideal torques; best effort"
            )
        fd = force.copy()
        return Solution(
            tau=tau,
            _force=LazyForce(pb, tau),
            force_desired=fd,
            status=status,
            solver_status=res.solver_status,
            iterations=res.iterations,
            solve_time=res.solve_time,
            fallback=fallback,
            active_limits=active,
            damped=pb.damped,
            solver=self.solver,
            _acceleration=LazyAcceleration(t, q.copy(), v.copy(), tau),
            message=message,
            polished=polished,
            total_time=time.perf_counter() - start,
            raw=res.raw,
            _problem=self._stated(pb, fd, tau0),
        )

    def _call_backend(self, sqp: ScaledQP) -> BackendResult:
        """One backend solve of the scaled problem; an exception of the backend is a result with
        status ``solver_error`` (and the persistent problem is forgotten)."""
        try:
            if self._qpsolvers is None:
                return self._solve_proxsuite(sqp)
            return self._solve_qpsolvers(sqp)
        except self._backend_errors as exc:
            self.reset()
            return BackendResult(
                None,
                None,
                _st.SOLVER_ERROR,
                f"raised {type(exc).__name__}",
                0,
                0.0,
                None,
                f"the backend raised {type(exc).__name__}: {exc}",
            )

    def shortcut_torques(self, terms: TaskTerms, force, tau0=None) -> np.ndarray | None:
        """The step's torques when :meth:`solve` would return the ideal torques untouched
        (``solver_status="skipped"``: ``shortcut`` on, X of full rank, finite inputs, the ideal
        torques strictly within the limits — then they are the QP optimum), computed without
        the :class:`~wbc.control.solution.Solution`; None in every other case (call :meth:`solve`).

        The controllers' per-step path (``Controller.command`` records the rest); the state is
        kept as :meth:`solve` keeps it (the next step's active-set warm start is reset).
        """
        if not self.shortcut or terms.robot is not self.robot or terms.task is not self.task:
            return None
        lg, rc = terms._gram
        if lg is None or rc < self.rcond:
            return None
        k, m = self._km
        if (
            type(force) is not np.ndarray
            or force.dtype != _F64
            or force.shape != (m,)
            or not isfinite(force.dot(force))
        ):
            return None
        lim = self._limit_data(self.torque_lower, self.torque_upper)
        if tau0 is not None and (
            type(tau0) is not np.ndarray
            or tau0.dtype != _F64
            or tau0.shape != (k,)
            or not tau0.dot(tau0) <= lim.absurd2
        ):
            return None  # (also a non-finite Γ₀: the comparison is False)
        tau = ideal_from_gram(terms, lg, force, tau0)
        fused = terms.__dict__.get("_fused")
        if fused is not None and lim.fused is not None:  # finite and strictly within, compiled
            if not fused.within(tau, lim.fused):
                return None
        else:
            if not isfinite(tau.dot(tau)):
                return None
            near = tau >= lim.hi_at
            near |= tau <= lim.lo_at
            if _count_nonzero(near):  # at or beyond a limit: solve() decides
                return None
        self._side = None
        self._as = None
        return tau

    def _first_working_set(self, ideal, lim) -> np.ndarray:
        """The previous step's active set (a copy), else the limits the ideal torques exceed."""
        side = self._side
        if side is None:
            side = np.zeros(ideal.size, dtype=np.int8)
            side[ideal > lim.upper] = 1
            side[ideal < lim.lower] = -1
        else:
            side = side.copy()
            if not lim.finite:  # a torque cannot be held at an infinite limit
                side[(side > 0) & (lim.upper == np.inf)] = 0
                side[(side < 0) & (lim.lower == -np.inf)] = 0
        return side

    def _active_set(self, pb, force, tau0, ideal, lim):
        """(Γ, rounds) from the warm-started active-set method
        (:class:`~wbc.control.active_set.ActiveSet`), or None.

        The first working set is the previous step's active set when there was one (limits tend
        to stay active from one control step to the next), else the limits the ideal torques
        exceed. Where the compiled core is built (and not ``exact_force``) the compiled solve
        (:func:`~wbc.control.active_set.first_solve`) comes first: the previous active set only
        for a nearby state, the ε-QP's working set where that is not the optimum, the Python
        method from there only where the compiled KKT test does not verify the answer.
        """
        solves = 0
        try:
            if self.exact_force or not pb.t.robot.uses_compiled_core:
                side = self._first_working_set(ideal, lim)
                solver = self._as = ActiveSet(pb, force, tau0, ideal, lim, self.exact_force)
                out = solver.run(side, 3 * side.size + 10)
            else:
                # compiled: the exact optimum on the first working set — the previous step's
                # active set if the state is nearby (one solve in most closed-loop steps), else
                # the limits the ideal torques exceed — then from the ε-QP's working set
                prev = getattr(self, "_side_ideal", None) if self._side is not None else None
                tau, found, solves = first_solve(
                    pb,
                    np.ascontiguousarray(force),  # (a column of a trajectory array is a strided view)
                    None if tau0 is None else np.ascontiguousarray(tau0),
                    ideal,
                    lim,
                    self._side,
                    prev,
                )
                if tau is not None:
                    out = (tau, found, 0)
                else:  # the exact method from the ε-QP's working set (else the first one)
                    if found is None:
                        found = self._first_working_set(ideal, lim)
                    solver = self._as = ActiveSet(pb, force, tau0, ideal, lim, False)
                    out = solver.run(found, SHORTCUT_STEPS)
                    self._capped = solver.capped
        except (LinAlgError, ValueError):
            out = None
        if out is None:
            return None
        tau, side, rounds = out
        rounds += solves
        self._side = side
        self._side_ideal = ideal
        return tau, rounds

    def _polish(self, pb, force, tau0, ideal, sqp: ScaledQP, z, zdual, bounded=False):
        """(z, exact, why): the backend's answer refined to the exact lexicographic optimum
        (module docstring), ``exact`` True; or the exact optimum of the ε-QP, ``exact`` False; or
        None (the backend's answer is used as it is), ``exact`` False. ``why`` is "" when the
        answer is exact or certified by :func:`~wbc.control.polish.lexicographic_certificate`
        (:data:`VERIFY_TOL`), else why it is not (the caller flags it).

        First the active-set method of :class:`~wbc.control.active_set.ActiveSet` from the
        backend's active set (the primary force error minimised exactly, then the secondary term
        among the torques of that optimal force) — not when the shortcut's run of it used up its
        steps on this problem; then, if it has not converged or X is rank deficient, the scaled
        lexicographic active-set polish (:func:`~wbc.control.polish.polish_lexicographic`,
        :data:`POLISH_ROUNDS` and :data:`POLISH_STEPS` with the shortcut on, ``bounded``); if it finds no
        verified active set, the exact optimum of the ε-QP itself
        (:func:`~wbc.control.polish.polish_weighted`).
        """
        if not pb.damped and not self._capped:
            # the active-set method (:class:`~wbc.control.active_set.ActiveSet`) from the backend's active set
            try:
                lim = self._limit_data(self.torque_lower, self.torque_upper)
                tau = np.minimum(np.maximum(z * sqp.sd, lim.lower), lim.upper)
                side = np.zeros(tau.size, dtype=np.int8)
                near = 1e-6 * max(float(abs(tau).max()), lim.xtol)
                side[tau >= lim.upper - near] = 1
                side[tau <= lim.lower + near] = -1
                if zdual is not None:  # box multipliers of the scaled problem
                    ztol = 1e-6 * max(float(abs(zdual).max()), 1e-300)
                    side[(zdual > ztol) & (lim.upper < np.inf)] = 1
                    side[(zdual < -ztol) & (lim.lower > -np.inf)] = -1
                if not side.any() and not (ideal > lim.ubt).any() and not (ideal < lim.lbt).any():
                    # no limit held and the ideal torques within the limits: they are the
                    # optimum (what the active-set method returns from an empty working set)
                    return np.minimum(np.maximum(ideal, lim.lower), lim.upper) / sqp.sd, True, ""
                solver = self._as
                if solver is None:
                    solver = self._as = ActiveSet(pb, force, tau0, ideal, lim, self.exact_force)
                out = solver.run(side, 3 * side.size + 10)
            except (LinAlgError, ValueError):
                out = None
            if out is not None:
                return out[0] / sqp.sd, True, ""
        ideal_z = None if pb.damped else ideal / sqp.sd
        try:
            P, p = pb.P, pb.p(force)
        except LinAlgError:
            return None, False, "the primary's matrices could not be formed"
        d, c = sqp.d, sqp.c
        H2, g2 = pb.secondary(tau0)
        H2 = H2 * d
        H2 *= d[:, None]
        g2 = g2 * (d / c)
        top = float(H2.diagonal().max()) if H2.size else 0.0
        if top > 0.0:
            H2 /= top
            g2 /= top
        Ps, ps = P * d, p / c
        out = None
        z_eps, zdual_eps = z, zdual  # the backend's answer (of the ε-QP)
        if bounded and qp_daqp.available() and not self.exact_force:
            # DAQP again with a far smaller ε (CONTINUATION_EPS of the primary's scale; the ε-QP
            # tends to the lexicographic problem as ε → 0, and its active set with it),
            # warm-started with the backend's active set, then the exact polish from its answer
            side = np.zeros(z.size, dtype=np.int8)
            if zdual is not None:
                side[zdual > 0.0] = 1
                side[zdual < 0.0] = -1
            Hc = Ps.T @ Ps
            e = CONTINUATION_EPS * max(float(Hc.diagonal().max()), 1e-300)
            Hc += e * H2
            gc = -(Ps.T @ ps)
            gc += e * g2
            res = qp_daqp.solve_box(sqp, side, Hc, gc)
            if res is not None and res.x is not None:
                z, zdual = res.x, res.z
                solver = self._as
                if not pb.damped and solver is not None:
                    # the shortcut gave up on this problem from the ε-QP's working set: its method
                    # again (a round costs half a polish step) from this one, a few steps
                    side[:] = 0
                    side[(zdual > 0.0) & (sqp.ub < np.inf)] = 1
                    side[(zdual < 0.0) & (sqp.lb > -np.inf)] = -1
                    try:
                        done = solver.run(side, POLISH_STEPS)
                    except (LinAlgError, ValueError):
                        done = None
                    if done is not None and not self._certify(pb, force, tau0, done[0]):
                        return done[0] / sqp.sd, True, ""
                    out = None
        if out is None and (pb.damped or self._as is None or not bounded):
            out = polish_lexicographic(
                Ps,
                ps,
                H2,
                g2,
                sqp.lb,
                sqp.ub,
                z,
                zdual,
                ideal_z,
                exact=self.exact_force,
                max_steps=POLISH_STEPS if bounded else None,
                pd_rounds=POLISH_ROUNDS if bounded else 8,
            )
        if out is not None:
            return out, True, ""
        z, zdual = z_eps, zdual_eps
        out = polish_weighted(sqp.H, sqp.g, sqp.lb, sqp.ub, sqp.Aeq, sqp.beq, z, zdual, ideal_z)
        if self.exact_force:
            # (on P Γ = p the ε-QP's primary is constant: its optimum is the problem's; the
            # certificate is of the least-squares problem, so the answer stays as before)
            why = ""
        else:
            why = self._certify(pb, force, tau0, (z if out is None else out[0]) * sqp.sd)
        return (None if out is None else out[0]), False, why

    def _certify(self, pb, force, tau0, tau) -> str:
        """ "" when :func:`~wbc.control.polish.lexicographic_certificate` certifies Γ (clipped into
        the limits) at :data:`VERIFY_TOL`, else why not."""
        lim = self._limit_data(self.torque_lower, self.torque_upper)
        tau = np.minimum(np.maximum(tau, lim.lower), lim.upper)
        H2, g2 = pb.secondary(tau0)
        return lexicographic_certificate(pb.P, pb.p(force), H2, g2, lim.lower, lim.upper, tau, VERIFY_TOL)

    # ------------------------------------------------------------------ backends
    def _solve_proxsuite(self, sqp: ScaledQP) -> BackendResult:
        proxqp = self._proxqp
        Hs, gs, Aeq, beq, lb, ub, z0 = sqp.H, sqp.g, sqp.Aeq, sqp.beq, sqp.lb, sqp.ub, sqp.z0
        n = gs.size
        meq = 0 if Aeq is None else Aeq.shape[0]
        if not self.warm_start or self._qp is None or self._qp_dims != (n, meq):
            qp = proxqp.dense.QP(n, meq, 0, True)
            for key, value in self._settings.items():
                setattr(qp.settings, key, value)
            if self.warm_start:
                qp.settings.initial_guess = proxqp.InitialGuess.WARM_START
            qp.init(Hs, gs, Aeq, beq, None, None, None, lb, ub)
            if self.warm_start:
                self._qp, self._qp_dims = qp, (n, meq)
        else:
            qp = self._qp
            qp.update(Hs, gs, Aeq, beq, None, None, None, lb, ub)
        t0 = time.perf_counter()
        if self.warm_start:
            # WARM_START with an explicit x; z must be None with box constraints (proxsuite 0.8)
            qp.solve(z0, None, None)
        else:
            qp.solve()
        elapsed = time.perf_counter() - t0
        results = qp.results
        info = results.info
        status, name, message = proxsuite_status(
            proxqp,
            qp,
            info.status,
            "ProxSuite: the torque limits cannot hold the constraints (primal infeasible)",
        )
        if status != _st.SOLVED and self.warm_start:
            self.reset()  # do not warm-start the next step from a failed solve
        x = np.array(results.x)
        z = np.array(results.z)[-n:] if results.z is not None and len(results.z) >= n else None
        return BackendResult(x, z, status, name, int(info.iter), elapsed, results, message)

    def _solve_qpsolvers(self, sqp: ScaledQP) -> BackendResult:
        qpsolvers = self._qpsolvers
        Hs, gs, Aeq, beq, lb, ub, z0 = sqp.H, sqp.g, sqp.Aeq, sqp.beq, sqp.lb, sqp.ub, sqp.z0
        lbf = np.where(np.isfinite(lb), lb, -BIG)
        ubf = np.where(np.isfinite(ub), ub, BIG)
        problem = qpsolvers.Problem(Hs, gs, None, None, Aeq, beq, lbf, ubf)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # status is reported in the Solution instead
            sol = qpsolvers.solve_problem(problem, solver=self.solver, initvals=z0, **self._settings)
        elapsed = time.perf_counter() - t0
        status, solver_status, iterations = qpsolvers_status(self.solver, sol)
        message = "" if status == _st.SOLVED else f"{self.solver} returned {solver_status}"
        x = None if sol.x is None else np.asarray(sol.x, dtype=float)
        zb = getattr(sol, "z_box", None)
        zb = None if zb is None or np.size(zb) != gs.size else np.asarray(zb, dtype=float)
        return BackendResult(x, zb, status, solver_status, iterations, elapsed, sol, message)

    # ------------------------------------------------------------------ fallbacks
    def _too_large(self, start, force, tau0, pb, t, q, v) -> Solution:
        """Finite inputs too large for float64 (the ideal torques overflow): the ideal torques,
        at unit scale, scaled into the limits (their direction kept), as a fallback."""
        unit, scale = pb.overflow
        lower, upper = self.torque_lower, self.torque_upper
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(unit > 0, upper / unit, np.where(unit < 0, lower / unit, np.inf))
        tau = min(scale, float(ratio.min(initial=np.inf))) * unit
        tau = np.minimum(np.maximum(tau, lower), upper)
        sizes = f"max |force_desired| = {float(abs(force).max()):.3g}" + (
            "" if tau0 is None else f", max |tau0| = {float(abs(tau0).max()):.3g}"
        )
        fd = force.copy()
        return Solution(
            tau=tau,
            _force=LazyForce(pb, tau),
            force_desired=fd,
            status=_st.INVALID_INPUT,
            solver_status="not_run",
            fallback=True,
            active_limits=self._limit_data(lower, upper).at_limits(tau),
            damped=pb.damped,
            solver=self.solver,
            _acceleration=LazyAcceleration(t, q.copy(), v.copy(), tau),
            message=f"invalid input: the ideal torques overflow float64 or exceed {BACKEND_RATIO:g} "
            f"x the torque limits, or tau0 exceeds {ABSURD_RATIO:g} x the torque limits ({sizes}): "
            "the inputs are finite but "
            "too large for this configuration; fallback: the ideal torques scaled into "
            "the limits",
            total_time=time.perf_counter() - start,
            _problem=self._stated(pb, fd, tau0),
        )

    def _invalid(self, start, force, ideal, pb, bad, q_ok: bool) -> Solution:
        what = non_finite_message(bad)
        lower, upper = self.torque_lower, self.torque_upper
        tau = scale_into(ideal, lower, upper)
        if q_ok:
            message = (
                f"{what}; fallback: the ideal torques scaled into the limits "
                "(non-finite force or tau0 entries taken as 0)"
            )
            produced = pb.force(tau)
        else:
            message = f"{what}; fallback: zero torques (no configuration)"
            produced = np.full(self.task.dim, np.nan)
        active = self._limit_data(lower, upper).at_limits(tau)
        return Solution(
            tau=tau,
            _force=produced,
            force_desired=force.copy(),
            status=_st.INVALID_INPUT,
            solver_status="not_run",
            fallback=True,
            active_limits=active,
            damped=bool(pb.damped) if pb is not None else False,
            solver=self.solver,
            message=message,
            total_time=time.perf_counter() - start,
            _problem=UnstatedProblem(lower.copy(), upper.copy(), what),
        )
