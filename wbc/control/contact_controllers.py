"""The controllers of a robot in contact with its environment (feet on the ground, a braced hand).

``ideal`` becomes the contact-consistent ideal mapping
(:func:`wbc.control.contact_mappings.contact_ideal_torques`) and ``qp`` the QP with contact forces,
friction cones and centre-of-pressure limits (:class:`wbc.control.contact_qp.ContactQPController`);
both add the holding torques Γ_h that keep the robot still against gravity under its contacts, so
the force they are asked for is the force beyond holding. ``generalized_transpose`` is not defined
with contacts: the generalized Jacobian (Eq. 4–6) eliminates the passive velocities through
conservation of momentum, and contacts exchange momentum with the environment — asking for it raises
:class:`~wbc.exceptions.UndefinedMappingError`.

The null-space torque Γ₀ is a posture spring and damper on the whole configuration, base included,
as an acceleration: q̈_d = −k_s (q ⊖ q⁰) − d v (k_s in 1/s², d in 1/s), realised under the contacts
by the torques whose constrained acceleration q̈(Γ) = A_c⁻¹ Sᵀ Γ is closest to it in the kinetic-
energy metric, min ‖q̈(Γ) − q̈_d‖²_A, i.e. Φ_c Γ = S A_c⁻¹ A q̈_d with Φ_c = S A_c⁻¹ Sᵀ (the smallest
such Γ: the internal-force torques, which move nothing, are left to the holding torques). Every
coordinate then returns to its initial posture with the natural frequency √k_s whatever its
inertia. (The free-floating choice Γ₀ = −d M v_a, with M the inertia the actuators see when the
base floats, does not carry over: with the feet held, M is not the inertia the joints see, and a
posture spring built on it left the standing humanoid 0.1 rad off after 2.5 s and sinking.) Γ₀ acts
in the null space of the task force (Eq. 24–25), so it never changes the force produced.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from wbc.control.controllers import Command, Controller
from wbc.dynamics.terms import TaskTerms
from wbc.exceptions import InvalidInputError, RankDeficientError, UndefinedMappingError
from wbc.model.contacts import as_contacts, cone_row_scale, stacked_cone
from wbc.model.robot import Robot
from wbc.model.task import Task
from wbc.util import linalg
from wbc.util.validation import as_vector

FALLBACK_DAMPING = 1e-3
"""Relative damping of the contact-consistent ideal mapping at rank-deficient states."""

POSTURE_RIDGE = 1e-10
"""Ridge added to Φ_c (relative to its mean eigenvalue) in the posture torques' solve."""

CONTACT_CONTROLLERS = ("ideal", "qp")
"""Controllers defined for a robot with contacts."""


@dataclass
class ContactCommand(Command):
    """A :class:`~wbc.control.controllers.Command` with the contact forces its torques cause.

    Attributes:
        contact_forces: stacked contact force λ (force/moment of the environment on the robot in
            each contact frame, N and N·m) that the applied torques cause.
        cone_violation: how far λ is outside the linearised friction cones / CoP limits, N (0
            inside; the largest over the contacts).
        holding_residual: acceleration the contacts and actuators cannot cancel (A-norm); 0 when
            the robot can be held.
    """

    contact_forces: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cone_violation: float = 0.0
    holding_residual: float = 0.0


class ContactController(Controller):
    """Base of the contact-aware controllers: shared contact terms, posture, contact forces."""

    def __init__(
        self,
        robot: Robot,
        task: Task,
        contacts,
        null_damping: float = 0.0,
        *,
        null_stiffness: float = 0.0,
        posture: np.ndarray | None = None,
    ):
        super().__init__(robot, task, null_damping)
        self.contacts = as_contacts(contacts)
        if not self.contacts:
            raise InvalidInputError("a contact controller needs at least one contact")
        from wbc.dynamics.contact_terms import contact_frame_ids

        contact_frame_ids(robot, self.contacts)  # unknown or world-fixed frames raise now
        self.null_stiffness = float(null_stiffness)
        if not np.isfinite(self.null_stiffness) or self.null_stiffness < 0:
            raise InvalidInputError(f"null_stiffness must be >= 0 (1/s²), got {null_stiffness!r}")
        self.posture = None if posture is None else robot.check_configuration(posture)
        if self.null_stiffness > 0 and self.posture is None:
            raise InvalidInputError("null_stiffness > 0 needs the posture (configuration) to return to")
        cmat, lower = stacked_cone(self.contacts)
        scale = cone_row_scale(self.contacts)
        # rows in N: violation = max(0, max((b − C λ) · scale))
        self._cone = (cmat * scale[:, None], lower * scale) if cmat.shape[0] else None

    def shared(self, terms: TaskTerms):
        """The contact terms at the state of ``terms``:
        :func:`wbc.dynamics.contact_terms.compute_contact_terms` keeps the last ones in the robot's
        state cache, so every controller of a step gets the same object."""
        from wbc.dynamics.contact_terms import build_contact_terms

        return build_contact_terms(self.robot, terms.q, self.task, self.contacts, terms.v, terms=terms)

    def tau0(self, terms: TaskTerms, v: np.ndarray) -> np.ndarray | None:
        """Γ₀: the posture torques of the module doc (N, N·m), None when both gains are zero."""
        if self.null_damping == 0.0 and self.null_stiffness == 0.0:
            return None
        return self._tau0(self.shared(terms), terms, v)

    def _tau0(self, ct, terms: TaskTerms, v: np.ndarray) -> np.ndarray | None:
        """:meth:`tau0` with the contact terms ``ct`` of this state (q, v) given."""
        if self.null_damping == 0.0 and self.null_stiffness == 0.0:
            return None
        # controllers with the same gains and posture share the posture torques of a state
        posture = None if self.posture is None else self.posture.tobytes()
        key = (self.null_damping, self.null_stiffness, posture)
        cached = ct.__dict__.get("_tau0")
        if cached is not None and cached[1] == key and np.array_equal(cached[0], v):
            return cached[2].copy()
        qdd = -self.null_damping * v
        if self.null_stiffness > 0.0:
            qdd = qdd - self.null_stiffness * pin.difference(self.robot.model, self.posture, terms.q)
        tau0 = self._posture_torques(ct, terms, qdd)
        if tau0 is not None:
            ct.__dict__["_tau0"] = (np.array(v, dtype=float), key, tau0.copy())
        return tau0

    def _posture_torques(self, ct, terms: TaskTerms, qdd: np.ndarray) -> np.ndarray | None:
        compiled = ct.__dict__.get("_cfused")
        if compiled is not None:  # the same solve in the compiled contact core
            return compiled.posture(np.ascontiguousarray(qdd, dtype=float), POSTURE_RIDGE)
        a = self.robot.actuated_dofs
        rhs = ct.constrained_inverse_inertia_times(terms.mass_matrix @ qdd)[a]  # S A_c⁻¹ A q̈_d
        phi_c = ct.constrained_actuated_inverse_inertia
        # Φ_c is singular on the internal-force torques (they move nothing) and rhs is in its
        # range: a tiny ridge gives the least-norm solution (to 3e-6 relative on the standing
        # humanoid) with one Cholesky instead of an eigensolver
        ridge = POSTURE_RIDGE * float(np.trace(phi_c)) / phi_c.shape[0]
        try:
            factor = linalg.cholesky_lower(phi_c + ridge * np.eye(phi_c.shape[0]))
        except linalg.NotPositiveDefinite:  # pragma: no cover - PSD plus a ridge is PD
            return None
        return linalg.cho_solve(factor, rhs)

    def command(self, terms: TaskTerms, v: np.ndarray, force_desired: np.ndarray) -> ContactCommand:
        ct = self.shared(terms)
        start = time.perf_counter()
        tau, extra = self._contact_torques(ct, terms, v, force_desired)
        elapsed = time.perf_counter() - start
        applied = np.minimum(np.maximum(tau, self.lower), self.upper)
        hit = np.flatnonzero((tau >= self._upper_hit) | (tau <= self._lower_hit))
        lam = ct.contact_forces(applied)
        force = ct.produced_force(applied - ct.holding_torques)
        violation = 0.0
        if self._cone is not None:
            gap = float((self._cone[1] - self._cone[0] @ lam).max())
            violation = max(0.0, gap) if gap == gap else float("nan")  # NaN λ: unknown
        return ContactCommand(
            self.name,
            tau,
            applied,
            force,
            hit,
            solve_time=elapsed,
            contact_forces=lam,
            cone_violation=violation,
            holding_residual=float(ct.holding_residual),
            **extra,
        )

    def _contact_torques(
        self, ct, terms: TaskTerms, v: np.ndarray, force: np.ndarray
    ) -> tuple[np.ndarray, dict]:
        raise NotImplementedError


class ContactIdealController(ContactController):
    """Γ_a = Γ_h + (Jᵏ_c)ᵀ F + (Nᵏ_c)ᵀ Γ₀: the contact-consistent ideal mapping, damped (and
    flagged) at rank-deficient states. It ignores torque limits and friction cones (the actuators
    saturate; the recorded cone violation shows what a real contact would have done)."""

    name = "ideal"

    def _contact_torques(self, ct, terms, v, force):
        from wbc.control.contact_mappings import contact_ideal, force_torques
        from wbc.dynamics.contact_terms import TaskBlockedError

        tau0 = self._tau0(ct, terms, v)
        try:
            # contact_ideal(..., terms=ct) without re-checking the terms this controller built
            f = as_vector(force, self.task.dim, "force")
            t0 = None if tau0 is None else as_vector(tau0, self.robot.num_actuated, "tau0")
            return force_torques(ct, f, t0) + ct._holding[0], {}
        except RankDeficientError as exc:
            try:
                tau = contact_ideal(
                    self.robot,
                    terms.q,
                    self.task,
                    self.contacts,
                    force,
                    tau0,
                    v=v,
                    damping=FALLBACK_DAMPING,
                    terms=ct,
                )
            except TaskBlockedError:
                # the contacts hold the task frame still: no torque produces a task force; hold
                return np.array(ct.holding_torques, dtype=float), {
                    "damped": True,
                    "status": "task blocked by the contacts: holding torques only",
                }
            return tau, {"damped": True, "status": f"damped: rank {exc.rank} < {exc.required}"}


class ContactQPControllerAdapter(ContactController):
    """The QP with contact forces (:class:`wbc.control.contact_qp.ContactQPController`): torque limits,
    unilateral normal forces, friction pyramids and CoP limits hold."""

    name = "qp"

    def __init__(
        self,
        robot: Robot,
        task: Task,
        contacts,
        null_damping: float = 0.0,
        *,
        qp_settings: dict | None = None,
        **kwargs,
    ):
        super().__init__(robot, task, contacts, null_damping, **kwargs)
        from wbc.control.qp import QPController

        self.qp = QPController(
            robot, task, (self.lower, self.upper), contacts=self.contacts, **(qp_settings or {})
        )

    def _contact_torques(self, ct, terms, v, force):
        sol = self.qp.solve(terms.q, v, force, self._tau0(ct, terms, v), terms=ct)
        extra = {
            "status": str(sol.status),
            "iterations": int(sol.iterations),
            "fallback": bool(sol.fallback),
            "damped": bool(getattr(sol, "damped", False)),
            "solver_status": str(sol.solver_status),
        }
        return np.asarray(sol.tau, dtype=float), extra


CONTACT_CONTROLLER_CLASSES = {"ideal": ContactIdealController, "qp": ContactQPControllerAdapter}


def generalized_transpose_with_contacts_error(contacts) -> UndefinedMappingError:
    """The error raised when the generalized-Jacobian baseline is asked for with contacts."""
    frames = [c.frame for c in as_contacts(contacts)]
    return UndefinedMappingError(
        "controller 'generalized_transpose' is not defined for a robot in contact (contacts at "
        f"{frames}): the generalized Jacobian (Eq. 4-6) assumes the momentum of the free-floating "
        "system is conserved, and contacts exchange momentum with the environment. Use 'ideal' "
        "(contact-consistent) or 'qp'."
    )


def make_contact_controllers(
    names,
    robot: Robot,
    task: Task,
    contacts,
    *,
    null_damping: float = 0.0,
    null_stiffness: float = 0.0,
    posture: np.ndarray | None = None,
) -> dict[str, ContactController]:
    """Build the named contact-aware controllers (they share the contact terms of each step).

    Raises:
        UndefinedMappingError: ``generalized_transpose`` was asked for.
        InvalidInputError: an unknown controller name.
    """
    contacts = as_contacts(contacts)
    out: dict[str, ContactController] = {}
    for name in names:
        if name == "generalized_transpose":
            raise generalized_transpose_with_contacts_error(contacts)
        try:
            cls = CONTACT_CONTROLLER_CLASSES[name]
        except KeyError:
            raise InvalidInputError(
                f"unknown controller {name!r}; valid with contacts: {', '.join(CONTACT_CONTROLLERS)}"
            ) from None
        out[name] = cls(robot, task, contacts, null_damping, null_stiffness=null_stiffness, posture=posture)
    return out
