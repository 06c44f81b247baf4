"""The paper's torque–force mappings.

* :func:`generalized_jacobian` and :func:`generalized_transpose_torques` — the common mapping
  Γ_a = (J*)ᵀ F of space robotics (Eq. 4–8), kept as a baseline: it does not produce F.
* :func:`ideal_torques` — the dynamically consistent mapping Γ_a = (Jᵏ)ᵀ F + (Nᵏ)ᵀ Γ₀
  (Eq. 24–25), which does.
* :func:`achieved_force` — the force F = J̄ᵀ Sᵀ Γ_a that actuated torques produce (Eq. 23).

Each accepts a list of tasks as well: the stacked task J = [J₁; J₂; …] with the force
F = [F₁; F₂; …] in list order (:mod:`wbc.model.task_stack`; every equation holds with the stacked
J). ``ideal_torques(..., compensate=True, v=v)`` applies F on top of gravity and velocity terms,
Λ (J q̈ + J̇ v) = F for the actual q̈ (:mod:`wbc.dynamics.drift`).

Weight of the inverse (Eq. 25)
------------------------------
The paper writes the inverse of X = J̄ᵀ Sᵀ (m × k) with a bar and leaves its weight implicit. When
k > m many torque vectors give the same force; we return the one that minimises the acceleration
energy the torques cause (Gauss's principle). Torques Γ_a cause q̈ = A⁻¹ Sᵀ Γ_a, so

    q̈ᵀ A q̈ = Γ_aᵀ S A⁻¹ Sᵀ Γ_a = Γ_aᵀ Φ Γ_a,

and  min ½ Γ_aᵀ Φ Γ_a  subject to  X Γ_a = F  gives

    (Jᵏ)ᵀ = Φ⁻¹ Xᵀ (X Φ⁻¹ Xᵀ)⁻¹,    (Nᵏ)ᵀ = I − (Jᵏ)ᵀ X.

For a fixed base (S = I, Φ = A⁻¹, X = Λ J A⁻¹) this is (Jᵏ)ᵀ = A A⁻¹ Jᵀ Λ (Λ Λ⁻¹ Λ)⁻¹ = Jᵀ and
(Nᵏ)ᵀ = I − Jᵀ J̄ᵀ = Nᵀ: Eq. 24 reduces to Eq. 18/26, Γ = Jᵀ F + Nᵀ Γ₀.

Computation (see :mod:`wbc.dynamics.terms`): with M = Φ⁻¹ = A_aa − A_ab A_bb⁻¹ A_ba = L_M L_Mᵀ, R = L_M⁻¹
(so Rᵀ R = Φ) and D = L_Mᵀ (A⁻¹Jᵀ)_a, one has X = Λ Dᵀ R. Writing y = R Γ_a (so that ‖y‖² is the
acceleration energy and the task acceleration is ẍ = Dᵀ y), the mapping is the minimum-norm y with
Dᵀ y = Λ⁻¹ F plus the Φ-orthogonal null-space part of Γ₀:

    Γ_a = L_M [ D (DᵀD)⁻¹ Λ⁻¹ F + (I − P_D) L_M⁻¹ Γ₀ ],   P_D = D (Dᵀ D)⁻¹ Dᵀ.

With ``damping = λ > 0`` the inverse becomes the damped least-squares inverse D (DᵀD + μ² I)⁻¹,
μ² = λ² trace(DᵀD) (λ relative to the Frobenius norm of D): a best effort at or near singularities.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from wbc.control.contact_mappings import (
    check_no_contacts_for_generalized_jacobian,
    contact_force,
    contact_ideal,
)
from wbc.control.ideal_core import _check_overflow, _finite, ideal_from_gram, ideal_from_terms
from wbc.dynamics.drift import compensation
from wbc.dynamics.task_terms import DEFAULT_RCOND, TaskTerms, compute_task_terms
from wbc.exceptions import InvalidInputError
from wbc.model.robot import Robot
from wbc.model.task import Task
from wbc.model.task_stack import TaskStack, as_task
from wbc.util.validation import as_positive, as_vector

__all__ = [
    "achieved_force",
    "generalized_jacobian",
    "generalized_transpose_torques",
    "ideal_from_gram",
    "ideal_from_terms",
    "ideal_torques",
]

TaskLike = Task | TaskStack | list[Task]
"""A task, or several (a list: the stacked task J = [J₁; J₂; …], force [F₁; F₂; …] in list order)."""


def _terms(robot: Robot, q, task: TaskLike, terms: TaskTerms | None, v=None) -> TaskTerms:
    if not isinstance(robot, Robot):
        raise InvalidInputError(f"robot must be a wbc.Robot, got {type(robot).__name__}")
    if terms is not None:
        if type(task) is not Task:
            task = as_task(task)
        if terms.robot is not robot or (terms.task is not task and terms.task != task):
            raise InvalidInputError("terms were computed for another robot or task")
        return terms
    return compute_task_terms(robot, q, task, v)


def generalized_jacobian(
    robot: Robot, q: ArrayLike, task: TaskLike, *, terms: TaskTerms | None = None, contacts=None
) -> np.ndarray:
    """J* (m × k), the generalized Jacobian: ẋ = J* q̇_a under zero passive momentum (Eq. 4–6).

    J* = J_a + J_b H with H = −A_bb⁻¹ A_ba (Eq. A.8).

    Args:
        robot: the robot; its passive joints must form the root of the kinematic tree.
        q: configuration (nq; Pinocchio convention, quaternion x, y, z, w).
        task: frame and axes.
        contacts: accepted for symmetry with the other mappings; any contact raises (J* is not
            defined under external contact forces).

    Raises:
        UndefinedMappingError: passive joints elsewhere than at the root, or contacts given.
    """
    if contacts is not None:
        check_no_contacts_for_generalized_jacobian(contacts)
    return _terms(robot, q, task, terms).generalized_jacobian.copy()


def generalized_transpose_torques(
    robot: Robot,
    q: ArrayLike,
    task: TaskLike,
    force: ArrayLike,
    *,
    terms: TaskTerms | None = None,
    contacts=None,
) -> np.ndarray:
    """Γ_a = (J*)ᵀ F (Eq. 8): the generalized-Jacobian transpose, the baseline mapping.

    Args:
        force: desired end-effector force F (m; N for linear rows, N·m for angular rows).
        contacts: as :func:`generalized_jacobian` (any contact raises UndefinedMappingError).

    Returns:
        Actuated torques Γ_a (k; N for prismatic, N·m for revolute joints), in the order of the
        actuated coordinates in the velocity vector.
    """
    if contacts is not None:
        check_no_contacts_for_generalized_jacobian(contacts)
    t = _terms(robot, q, task, terms)
    force = _finite(force, t.jacobian.shape[0], "force")
    t.generalized_jacobian  # noqa: B018  (raises where J* is undefined)
    tau = t._jhat_t @ force
    if not np.isfinite(tau).all():  # finite input: an overflow; retry at unit scale
        with np.errstate(over="ignore", invalid="ignore"):
            scale = float(np.abs(force).max())
            tau = (t.generalized_jacobian.T @ (force / scale)) * scale
        _check_overflow(tau, "(J*)ᵀ F", force=force)
    return tau


def ideal_torques(
    robot: Robot,
    q: ArrayLike,
    task: TaskLike,
    force: ArrayLike,
    tau0: ArrayLike | None = None,
    *,
    damping: float = 0.0,
    rcond: float = DEFAULT_RCOND,
    terms: TaskTerms | None = None,
    compensate: bool = False,
    v: ArrayLike | None = None,
    contacts=None,
    hold: bool | None = None,
) -> np.ndarray:
    """Γ_a = (Jᵏ)ᵀ F + (Nᵏ)ᵀ Γ₀ (Eq. 24–25): the torques that produce F (see the module doc).

    With ``contacts`` the contact-consistent mapping (C11–C13 of
    :mod:`wbc.control.contact_mappings`): the torques that produce F with the contacts held.

    Args:
        robot: the robot (any set of passive joints).
        q: configuration (nq).
        task: frame and axes; or a list of tasks (the stacked J = [J₁; J₂; …]).
        force: desired end-effector force F (m; N or N·m; for a list, the tasks' forces
            concatenated in list order).
        tau0: secondary actuated torque Γ₀ (k; N or N·m), projected into the force null space;
            default zero.
        damping: 0 for the exact mapping (raises when X is rank deficient); λ > 0 for the damped
            least-squares best effort, λ relative to the largest singular value of D.
        rcond: relative singular-value threshold of the rank test.
        compensate: False (default): the paper's mapping, X Γ_a = F (the force of the torques
            alone). True: F acts on top of gravity and velocity terms — the accelerations the
            torques cause at (q, v), q̈ = A⁻¹ (Sᵀ Γ_a − h), satisfy Λ (J q̈ + J̇ v) = F, and the
            null-space part holds the actuated joints against h (:mod:`wbc.dynamics.drift`).
        v: velocity (nv; rad/s, m/s), used with ``compensate=True`` or with contacts (default
            zero).
        contacts: the :class:`~wbc.model.contacts.Contact` (s) held, or None (default): no
            contact. With contacts ``task`` is one task, ``terms`` the
            :class:`~wbc.dynamics.contact_terms.ContactTerms` if already computed, and
            ``compensate`` is not used: ``hold`` is its contact form.
        hold: with contacts: add the holding torques Γ_h (default True), which hold the robot
            still against gravity and velocity terms; F is then the force beyond holding,
            X_c (Γ − Γ_h) = F. Not used without contacts.

    Returns:
        Actuated torques Γ_a (k). With ``damping=0`` they satisfy X Γ_a = F exactly (compensated:
        Λ (J q̈ + J̇ v) = F; with contacts X_c (Γ − Γ_h) = F, or X_c Γ = F with ``hold=False``).

    Raises:
        RankDeficientError: X has rank below the task dimension (too few actuators, or a
            singular configuration) and ``damping`` is 0; it carries the rank and condition number.
        InvalidInputError: bad shapes or values; ``v`` without ``compensate`` or contacts;
            ``hold`` without contacts; ``compensate`` with them.
    """
    if contacts is not None:
        if compensate:
            raise InvalidInputError(
                "compensate applies without contacts; with contacts hold=True (the default) adds the "
                "holding torques, which compensate gravity and velocity terms with the contacts held"
            )
        return contact_ideal(
            robot,
            q,
            task,
            contacts,
            force,
            tau0,
            v=v,
            hold=True if hold is None else hold,
            damping=damping,
            rcond=rcond,
            terms=terms,
        )
    if hold is not None:
        raise InvalidInputError(
            "hold applies only with contacts (ideal_torques(..., contacts=[...], hold=...))"
        )
    if v is not None and not compensate:
        raise InvalidInputError(
            "v is used only with compensate=True or with contacts (the paper's mapping does not use it)"
        )
    t = _terms(robot, q, task, terms, None)
    damping = as_positive(damping, "damping", allow_zero=True)
    rcond = as_positive(rcond, "rcond")
    if rcond >= 1:
        raise InvalidInputError(f"rcond must be a relative threshold in (0, 1), got {rcond!r}")
    if not compensate:
        return ideal_from_terms(t, force, tau0, damping, rcond)
    v = np.zeros(robot.nv) if v is None else robot.check_velocity(v)
    force = _finite(force, t.jacobian.shape[0], "force")
    tau0 = np.zeros(robot.num_actuated) if tau0 is None else _finite(tau0, robot.num_actuated, "tau0")
    dforce, dtau0 = compensation(t, v)
    return ideal_from_terms(t, force + dforce, tau0 + dtau0, damping, rcond)


def achieved_force(
    robot: Robot,
    q: ArrayLike,
    task: TaskLike,
    tau: ArrayLike,
    *,
    damping: float = 0.0,
    terms: TaskTerms | None = None,
    contacts=None,
    hold: bool | None = None,
    v: ArrayLike | None = None,
) -> np.ndarray:
    """F = J̄ᵀ Sᵀ Γ_a (Eq. 23): the end-effector force produced by actuated torques.

    With ``contacts`` the force of the torques with the contacts held, F = X_c (Γ − Γ_h) (C6;
    ``hold=True``, the default: the force beyond holding, what :func:`ideal_torques` with the
    same contacts asks for) or X_c Γ (``hold=False``); ``v`` enters Γ_h.

    Physically: applied to the robot at rest with gravity off, the torques cause the task
    acceleration ẍ = (J A⁻¹ Sᵀ) Γ_a, and F = Λ ẍ with Λ = (J A⁻¹ Jᵀ)⁻¹ (Eq. 19).

    Args:
        tau: actuated torques Γ_a (k; N or N·m).
        damping: 0 for the exact force (raises where J itself is singular: Λ does not exist);
            λ > 0 for the damped force F = (J A⁻¹ Jᵀ + λ² tr(J A⁻¹ Jᵀ) I)⁻¹ ẍ, finite at a
            singular configuration and → F as λ → 0 elsewhere (λ relative, as in
            :func:`ideal_torques`).

    Returns:
        F (m; N or N·m).

    Raises:
        RankDeficientError: J A⁻¹ Jᵀ is singular (a kinematic singularity of the task frame)
            and ``damping`` is 0.
        InvalidInputError: bad shapes or values; ``hold`` or ``v`` without contacts, ``damping``
            with them.
    """
    if contacts is not None:
        if as_positive(damping, "damping", allow_zero=True) > 0:
            raise InvalidInputError("damping applies without contacts (Λ_t of the contacts is exact)")
        return contact_force(
            robot, q, task, contacts, tau, v=v, hold=True if hold is None else hold, terms=terms
        )
    if hold is not None or v is not None:
        raise InvalidInputError("hold and v apply only with contacts (achieved_force(..., contacts=[...]))")
    t = _terms(robot, q, task, terms)
    tau = as_vector(tau, robot.num_actuated, "tau")
    damping = as_positive(damping, "damping", allow_zero=True)
    if damping > 0:
        return _damped_force(t, tau, damping)
    force = t.torque_to_force @ tau
    if not np.isfinite(force).all():  # finite input: an overflow; retry at unit scale
        with np.errstate(over="ignore", invalid="ignore"):
            scale = float(np.abs(tau).max())
            force = (t.torque_to_force @ (tau / scale)) * scale
        _check_overflow(force, "the achieved force", tau=tau)
    return force


def _damped_force(t: TaskTerms, tau: np.ndarray, damping: float) -> np.ndarray:
    """F = (Λ⁻¹ + λ² tr(Λ⁻¹) I)⁻¹ ẍ with ẍ = (A⁻¹Jᵀ)_aᵀ Γ_a: the damped form of Eq. 23."""
    lam_inv = t.inverse_task_inertia
    scale = float(np.abs(tau).max()) if tau.size else 0.0
    if scale == 0.0 or not np.isfinite(scale):
        return np.zeros(lam_inv.shape[0])
    xdd = t._ya.T @ (tau / scale)  # at unit scale: no overflow for large finite torques
    mu = damping * damping * max(float(np.trace(lam_inv)), 1e-300)
    force = np.linalg.solve(lam_inv + mu * np.eye(lam_inv.shape[0]), xdd)
    with np.errstate(over="ignore", invalid="ignore"):
        force = force * scale
    _check_overflow(force, "the achieved force", tau=tau)
    return force
