"""The results of one control step of the QP controllers, one family in qpsolvers' style.

:class:`SolutionBase` holds what every QP controller reports — the torques, the force they
produce and the one asked for, the status, what the solver did, the limits that bind — and the
problem the step answered, so that :meth:`SolutionBase.check` and
:meth:`SolutionBase.is_optimal` verify the KKT conditions of that problem from the data alone
(:mod:`wbc.control.optimality`: primal residual, dual residual, duality gap, as qpsolvers'
``Solution`` reports them). :class:`Solution` is the one result of
:class:`wbc.control.qp.QPController`, with or without contacts: without, the lexicographic
problem (force error, then the null-space term); with ``contacts=``, the contact QP (Q1), and the
contact forces and cone margins are filled in. ``ContactSolution`` is a thin alias of it.

A result always carries finite torques: when the QP cannot be solved (NaN input, an infeasible
problem, a solver that did not converge or failed) it holds the fallback torques, says why in
``status`` and ``message``, keeps the backend's own status in ``solver_status`` and sets
``fallback``.

Status codes (``status``, plain strings so that they can be logged as they are):

================= ===========================================================================
``"solved"``      the QP was solved; ``tau`` is its optimum
``"infeasible"``  the backend proved the constraints cannot hold together (``QPController``: only
                  possible with ``exact_force=True``, the torque limits cannot produce the force
                  exactly; ``ContactQPController``: the cones and the torque limits)
``"max_iter"``    the backend stopped at its iteration limit without converging
``"invalid_input"`` q, v, the force or Γ₀ holds NaN or inf (``message`` names which and where),
                  or they are so large that the ideal torques overflow float64
``"solver_error"`` the backend raised, returned no solution or a non-finite one
================= ===========================================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from wbc.control.optimality import DEFAULT_TOL, CheckableProblem, OptimalityCheck, not_checkable
from wbc.model.contacts import split_forces

__all__ = [
    "INFEASIBLE",
    "INVALID_INPUT",
    "MAX_ITER",
    "SOLVED",
    "SOLVER_ERROR",
    "STATUSES",
    "ContactSolution",
    "Solution",
    "SolutionBase",
]

SOLVED = "solved"
INFEASIBLE = "infeasible"
MAX_ITER = "max_iter"
INVALID_INPUT = "invalid_input"
SOLVER_ERROR = "solver_error"

STATUSES = (SOLVED, INFEASIBLE, MAX_ITER, INVALID_INPUT, SOLVER_ERROR)
"""Every value ``status`` can take."""


_NO_INDICES = np.zeros(0, dtype=int)
_NO_INDICES.flags.writeable = False
_NO_FORCES = np.zeros(0)
_NO_FORCES.flags.writeable = False


def _no_limits() -> np.ndarray:
    """No index (a shared, read-only empty array: results are built at every control step)."""
    return _NO_INDICES


def _no_forces() -> np.ndarray:
    """No contact force (shared, read-only, empty)."""
    return _NO_FORCES


@dataclass(eq=False, repr=False, slots=True, kw_only=True)
class SolutionBase:
    """Actuated torques for one control step, what the solver did, and the problem answered.

    Attributes:
        tau: actuated torques Γ_a (k; N for prismatic, N·m for revolute joints), always finite and
            within the torque limits.
        force: the task force these torques produce (m; N or N·m; the subclasses say which);
            NaN when the configuration itself was not finite.
        force_desired: the force that was asked for (m; N or N·m), as given.
        status: one of :data:`STATUSES` (see the module docstring).
        solver_status: the backend's own status (e.g. ``"PROXQP_SOLVED"``); ``"skipped"`` when the
            ideal torques satisfied every constraint, ``"active_set"`` when the warm-started
            active-set method found the verified optimum (the backend was not called in either
            case); ``"not_run"`` when the input was rejected before the solve.
        iterations: iterations the backend reported (0 when it does not report them); for
            ``solver_status == "active_set"`` the number of active-set rounds.
        solve_time: wall time of the backend call or of the active-set method, s (0 when
            neither ran).
        fallback: True when ``tau`` is the fallback, not a QP optimum (the controllers' module
            docs say which torques).
        active_limits: indices (into the actuated coordinates) of the torque limits that bind:
            Γ_a,i is at its lower or upper limit (to 1e-9 relative).
        damped: True when the task map (X, X_c) was rank deficient: the warm start and the
            fallback use the damped ideal torques, and the QP returns the best effort.
        polished: True when ``tau`` is the exact optimum, verified by the KKT conditions of the
            controller's own method.
        message: one human-readable line on what happened (why a fallback was taken).
        total_time: wall time of the whole ``solve`` call (terms, QP, polish), s.

    ``force`` may be given as a zero-argument callable (``_force``): it is evaluated once, on
    first access. ``_problem`` is the step's problem (:class:`~wbc.control.optimality.CheckableProblem`)
    that :meth:`check` verifies ``tau`` against.
    """

    tau: np.ndarray
    force_desired: np.ndarray
    status: str
    solver_status: str = "not_run"
    iterations: int = 0
    solve_time: float = 0.0
    fallback: bool = False
    active_limits: np.ndarray = field(default_factory=_no_limits)
    damped: bool = False
    polished: bool = False
    message: str = ""
    total_time: float = 0.0
    _force: Any = None
    _problem: CheckableProblem | None = None

    _REPR: ClassVar[tuple[str, ...]] = ()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(f'{n}={getattr(self, n)!r}' for n in self._REPR)})"

    @property
    def force(self) -> np.ndarray:
        """The task force ``tau`` produces (m; N or N·m; see the class doc)."""
        if callable(self._force):
            self._force = self._force()
        return self._force

    @force.setter
    def force(self, value: np.ndarray) -> None:
        self._force = value

    @property
    def success(self) -> bool:
        """True when the QP was solved (``status == "solved"``) and ``tau`` is its optimum."""
        return self.status == SOLVED and not self.fallback

    @property
    def force_error(self) -> float:
        """Euclidean norm of ``force − force_desired`` (N or N·m)."""
        return float(np.linalg.norm(self.force - self.force_desired))

    @property
    def limit_violation(self) -> float:
        """Largest violation of the torque limits of the step (N or N·m, ≥ 0; 0 by construction,
        as every result is clipped into the limits); NaN when the limits are not known."""
        if self._problem is None:
            return float("nan")
        lower, upper = self._problem.lower, self._problem.upper
        return max(float((lower - self.tau).max(initial=0.0)), float((self.tau - upper).max(initial=0.0)))

    def check(self, tol: float = DEFAULT_TOL) -> OptimalityCheck:
        """The KKT conditions of the step's problem at ``tau``, from the stored data alone.

        The residuals are relative (:mod:`wbc.control.optimality`); ``optimal`` says whether all
        of them are at most ``tol``. A fallback is checked like any other answer (it is generally
        not optimal); a step without a well-defined problem (non-finite input, redundant contacts)
        gives NaN residuals and ``optimal=False``.
        """
        try:
            residual = self.force_error
        except (TypeError, ValueError, ArithmeticError):
            residual = float("nan")
        if self._problem is None:
            return not_checkable(
                "no problem was stated (the input was rejected)", tol, force_residual=residual
            )
        return self._problem.check(self.tau, tol, force_residual=residual)

    def is_optimal(self, tol: float = DEFAULT_TOL) -> bool:
        """True when ``tau`` satisfies the KKT conditions of the step's problem to ``tol``
        (relative; :meth:`check` gives the residuals)."""
        return self.check(tol).optimal


@dataclass(eq=False, repr=False, slots=True, kw_only=True)
class Solution(SolutionBase):
    """The result of :class:`wbc.control.qp.QPController` (attributes of :class:`SolutionBase`, and
    those below), with or without contacts.

    Without contacts ``force`` is F = J̄ᵀ Sᵀ Γ_a (Eq. 23), computed on first access (a control loop
    that does not read it does not pay for it); :meth:`check` verifies the lexicographic problem of
    :mod:`wbc.control.qp`: the force error in the Λ⁻¹ metric first (or the equality of
    ``exact_force``), then the null-space term among its minimisers. ``polished`` there means the
    lexicographic optimum verified by its KKT conditions (the ideal torques within the limits, the
    active-set method's answer, or the backend's answer refined by the polish).

    With contacts (``contacts`` not empty) ``force`` is the task force of the torques: X_c (Γ − Γ_h)
    with ``hold=True`` (the force beyond holding — what ``force_desired`` asks for), X_c Γ with
    ``hold=False``; :meth:`check` verifies the contact QP (Q1) of
    :mod:`wbc.control.contact_qp_problem`, torque limits and cone rows. ``fallback`` torques may
    violate the cones: ``cone_margin`` < 0 says by how much.

    Attributes:
        solver: name of the backend (``"proxsuite"``, ``"osqp"``, …).
        acceleration: q̈ (nv; m/s² or rad/s²) the torques cause: A⁻¹ (Sᵀ Γ_a − h(q, v)) without
            contacts, the constrained dynamics' q̈ with the contacts held; None when q or v was not
            finite. Computed on first access (``_acceleration`` may be a zero-argument callable).
        raw: the backend's result object (ProxSuite's live ``Results``, or the
            ``qpsolvers.Solution``), or None when the backend was not called.
        contacts: the contacts held (:class:`~wbc.model.contacts.Contact`), in stacking order;
            empty without contacts.
        contact_forces: stacked λ(Γ) = λ₀ − K Γ of these torques (n_c; N, N·m; contact frames);
            NaN when the configuration was not finite or the contacts redundant; empty without
            contacts.
        cone_margin: min over the cone rows of C λ − b (N; CoP rows scaled by 1/half-size): ≥ 0
            (to rounding) inside every cone, negative by how much the worst row is violated; +inf
            without any cone row.
        active_cones: indices of the cone rows that bind (C λ − b ≤ 1e-9 relative).
        holding_residual: ``ContactTerms.holding_residual`` (√kg·m/s²; > 0: cannot be held); 0
            without contacts.
    """

    solver: str = ""
    raw: Any = None
    _acceleration: Any = None
    contacts: tuple = ()
    contact_forces: np.ndarray = field(default_factory=_no_forces)
    cone_margin: float = float("inf")
    active_cones: np.ndarray = field(default_factory=_no_limits)
    holding_residual: float = 0.0

    _REPR: ClassVar[tuple[str, ...]] = (
        "tau",
        "force",
        "force_desired",
        "status",
        "solver_status",
        "iterations",
        "solve_time",
        "fallback",
        "active_limits",
        "damped",
        "solver",
        "message",
        "polished",
        "total_time",
    )
    _CONTACT_REPR: ClassVar[tuple[str, ...]] = (
        "tau",
        "contact_forces",
        "force",
        "force_desired",
        "status",
        "solver_status",
        "iterations",
        "fallback",
        "cone_margin",
        "message",
    )

    def __repr__(self) -> str:
        names = self._CONTACT_REPR if self.contacts else self._REPR
        return f"{type(self).__name__}({', '.join(f'{n}={getattr(self, n)!r}' for n in names)})"

    @property
    def acceleration(self) -> np.ndarray | None:
        """q̈ the torques cause (nv; m/s² or rad/s²), or None (see the class doc)."""
        if callable(self._acceleration):
            self._acceleration = self._acceleration()
        return self._acceleration

    def forces_by_contact(self) -> dict[str, np.ndarray]:
        """The contact forces per contact frame (3 or 6 components each); empty without contacts."""
        return {
            c.frame: f
            for c, f in zip(self.contacts, split_forces(self.contacts, self.contact_forces), strict=True)
        }


ContactSolution = Solution
"""A thin alias: the result of the QP controller with contacts is :class:`Solution` itself (its
contact fields filled in)."""
