"""The contact-consistent ``ideal`` mapping: torques that produce a task force while contacts hold.

With the contacts held rigidly (:mod:`wbc.dynamics.contact_terms`), actuated torques Γ produce the task force
F = X_c Γ with X_c = Λ_t J A_c⁻¹ Sᵀ (C6), and the holding torques Γ_h cancel the acceleration of
the constrained dynamics due to h (gravity, Coriolis). The contact-consistent ideal mapping is::

    Γ = Γ_h + Γ₀ + W⁻¹ X_cᵀ (X_c W⁻¹ X_cᵀ)⁻¹ (F − X_c Γ₀)     (hold=True)            (C11)
    Γ =       Γ₀ + W⁻¹ X_cᵀ (X_c W⁻¹ X_cᵀ)⁻¹ (F − X_c Γ₀)     (hold=False)
    W = Φ_c + δ Φ,   δ → 0⁺                                                           (C12)

with Φ_c = S A_c⁻¹ Sᵀ (C10) and Φ = S A⁻¹ Sᵀ: Γ − Γ_h − Γ₀ is the torque of least
(Γ − Γ_h − Γ₀)ᵀ W (Γ − Γ_h − Γ₀) with X_c (Γ − Γ_h) = F.

The weight
----------
Γᵀ Φ_c Γ = q̈ᵀ A q̈ of q̈ = A_c⁻¹ Sᵀ Γ is the acceleration energy the torques cause **under the
contacts** (Gauss): the task torques then cause the least motion that produces the task force — the
dynamically consistent choice (Sentis & Khatib, with Φ_c in place of the paper's Φ), and
null-space torques do not disturb the task dynamically. Φ_c is singular along the internal-force
torques (the null space of B: they change λ and move nothing); δ Φ breaks that tie — among the
torques of least acceleration energy, the least Γᵀ Φ Γ, i.e. (Φ = Φ_c + Kᵀ Λ_c⁻¹ K) the least
change of the contact forces — in the metric of Γ_h, and the weight stays Φ without contacts
(Φ_c = Φ). The code takes the exact limit δ → 0⁺ (no δ to choose; it is the lexicographic
solution: least Γᵀ Φ_c Γ first, then least Γᵀ Φ Γ).

In y = L_M⁻¹ Γ (ΓᵀΦΓ = ‖y‖², Γᵀ Φ_c Γ = ‖B̃ y‖², X_c = Λ_t D_cᵀ L_M⁻¹, D_c = B̃ᵀ C) split
y = y_r + y_n, y_r ∈ range(B̃ᵀ), y_n ∈ null(B̃) (the internal-force torques, orthogonal to y_r).
W_y = B̃ᵀ B̃ + δ I is block-diagonal in that split and D_c ∈ range(B̃ᵀ), so the constraint
D_cᵀ (y − y₀) = t, t = Λ_t⁻¹ (F − X_c Γ₀) = Λ_t⁻¹ F − D_cᵀ y₀, involves y_r only: for every δ > 0
the internal-force part of y − y₀ is zero and its range part is
(B̃ᵀB̃ + δ)⁻¹ D_c (D_cᵀ (B̃ᵀB̃ + δ)⁻¹ D_c)⁻¹ t, which tends (error O(δ/σ_min(B̃)²)) to::

    y − y₀ = E (D_cᵀ E)⁻¹ t,   E = (B̃ᵀ B̃)⁺ D_c = B̃⁺ C   (k × m)
    Γ = Γ_h + Γ₀ + L_M E (D_cᵀ E)⁻¹ (Λ_t⁻¹ F − D_cᵀ L_M⁻¹ Γ₀)                         (C13)

E = ``ContactTerms.consistent_task_map`` comes from the same B̃⁺ solve as the holding torques
(y_h = B̃⁺ r: one 6 × 6 Woodbury solve for 1 + m columns on a floating base) and D_cᵀE is m × m:
no k × k matrix is formed.

What the torques do. B̃ E = P_B̃ C. When B̃ has full row rank (the contacts and the actuators can
hold the robot, ``holding_residual`` = 0: the standing humanoid) B̃ E = C, D_cᵀ E = Cᵀ C = Λ_t⁻¹,
and (C13) reads Γ − Γ_h = L_M E F + (I − L_M E Λ_t D_cᵀ L_M⁻¹) Γ₀ with

    q̈(L_M E F) = L⁻ᵀ Q_⊥ B̃ E F = L⁻ᵀ Q_⊥ C F = A_c⁻¹ Jᵀ F:

the robot moves exactly as if the environment pushed the task frame with F, contacts held, and
among the torques that cause that motion Γ − Γ_h − Γ₀ has the least Γᵀ Φ Γ, as Γ_h. The null-space
part of Γ₀ causes q̈(Γ₀) − A_c⁻¹ Jᵀ Λ_t J q̈(Γ₀) = (I − J̄_c J) q̈(Γ₀), J̄_c = A_c⁻¹ Jᵀ Λ_t: the
dynamically consistent null-space projection of the acceleration Γ₀ asks for (the closest
acceleration in the A-metric that leaves the task alone). With ``hold=True`` the task acceleration
is ẍ = Λ_t⁻¹ F + (velocity and contact-drift terms): F is the force beyond what holds the robot
still (at v = 0 and F = 0 a robot that can be held does not move). With ``hold=False``
ẍ = Λ_t⁻¹ F + J A_c⁻¹ (−h) + drift. When B̃ lacks full row rank (one point contact under a floating
base) (C13) still gives X_c (Γ − Γ_h) = F exactly; its motion is the least-energy one the torques
can cause.

Why Φ_c and not the free-floating Φ of :mod:`wbc.control.mappings`: with Φ the task torques also
accelerate the rest of the body and the projection of Γ₀ is not the dynamically consistent one;
the closed-loop comparison on the standing humanoid, and the price of (C12) (whole-body motion whose
momentum the contacts must supply), are in ``docs/contacts.md``.

Without contacts Φ_c = Φ, B̃⁺ C = D and (C13) is the paper's mapping (the code calls
:func:`wbc.control.mappings.ideal_torques` itself then: bit-identical). ``damping > 0``: damped least
squares on the task acceleration, y − y₀ = E (D_cᵀE + μ² I)⁻¹ Λ_t⁻¹ F − E (D_cᵀE)⁺ D_cᵀ y₀ with
μ² = λ² trace(D_cᵀ E) (D_cᵀ D_c without contacts, as :mod:`wbc.control.mappings`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from wbc.control.ideal_core import ideal_from_terms
from wbc.dynamics.contact_terms import ContactTerms, build_contact_terms
from wbc.dynamics.terms import DEFAULT_RCOND
from wbc.exceptions import InvalidInputError, RankDeficientError, UndefinedMappingError
from wbc.model.contacts import as_contacts
from wbc.model.robot import Robot
from wbc.model.task import Task
from wbc.util import linalg
from wbc.util.validation import as_positive, as_vector


def check_no_contacts_for_generalized_jacobian(contacts) -> None:
    """Raise UndefinedMappingError when ``contacts`` is not empty.

    The generalized Jacobian J* (Eq. 4–6, A.8) eliminates the passive velocities through the
    conservation of their momentum, which holds only for a robot floating freely: a contact
    exerts external forces on the robot, the passive momentum is no longer conserved, and J* (and
    the baseline Γ = (J*)ᵀ F) is meaningless. The controllers call this before computing it.
    """
    contacts = as_contacts(contacts)
    if contacts:
        raise UndefinedMappingError(
            "the generalized Jacobian is not defined with contacts: it assumes the momentum of "
            "the passive coordinates is conserved (Eq. 4, A.3), which external contact forces "
            f"break (contacts on {[c.frame for c in contacts]}). Use the contact-consistent "
            "ideal mapping (ideal_torques(..., contacts=...)) or the contact QP "
            "(QPController(..., contacts=...)) instead"
        )


def _contact_terms(robot, q, task, contacts, v, terms) -> ContactTerms:
    if terms is not None:
        if not isinstance(terms, ContactTerms):
            raise InvalidInputError(
                f"terms must be wbc.dynamics.contact_terms.ContactTerms, got {type(terms).__name__}"
            )
        if terms.robot is not robot or terms.task != task or terms.contacts != as_contacts(contacts):
            raise InvalidInputError("terms were computed for another robot, task or contacts")
        return terms
    return build_contact_terms(robot, q, task, contacts, v)


def contact_ideal(
    robot: Robot,
    q: ArrayLike,
    task: Task,
    contacts,
    force: ArrayLike,
    tau0: ArrayLike | None = None,
    *,
    v: ArrayLike | None = None,
    hold: bool = True,
    damping: float = 0.0,
    rcond: float = DEFAULT_RCOND,
    terms: ContactTerms | None = None,
) -> np.ndarray:
    """The contact-consistent ideal torques (C11): produce the task force F with the contacts held
    (``ideal_torques(..., contacts=...)``; this is its implementation).

    Args:
        robot: the robot.
        q: configuration (nq).
        task: frame and axes of the force.
        contacts: the :class:`~wbc.model.contacts.Contact` (s) held, or None.
        force: desired task force F (m; N or N·m): with ``hold=True`` the force beyond what
            holds the robot still; X_c (Γ − Γ_h) = F.
        tau0: secondary actuated torque Γ₀ (k; N or N·m), projected (W-orthogonally, C12) into the null
            space of X_c; default zero.
        v: velocity (nv; m/s, rad/s), or None for zero (enters Γ_h through h(q, v) and J̇_c v).
        hold: add the holding torques Γ_h (default True).
        damping: 0 for the exact mapping (raises when X_c is rank deficient); > 0 for the damped
            least-squares best effort (λ relative to √trace(D_cᵀ E), module doc).
        rcond: relative singular-value threshold of the rank test.
        terms: the :class:`~wbc.dynamics.contact_terms.ContactTerms` at this state, if already computed.

    Returns:
        Actuated torques Γ (k; N or N·m). With ``damping=0``: X_c (Γ − Γ_h) = F (hold) or
        X_c Γ = F (no hold).

    Raises:
        RankDeficientError: X_c (or D_cᵀ E) has rank below m (``damping=0``); TaskBlockedError when the
            contacts hold a task direction; RedundantContactsError when J_c is rank deficient.
        InvalidInputError: bad shapes or values.
    """
    if not isinstance(robot, Robot):
        raise InvalidInputError(f"robot must be a wbc.Robot, got {type(robot).__name__}")
    ct = _contact_terms(robot, q, task, contacts, v, terms)
    force = as_vector(force, task.dim, "force")
    damping = as_positive(damping, "damping", allow_zero=True)
    rcond = as_positive(rcond, "rcond")
    if rcond >= 1:
        raise InvalidInputError(f"rcond must be a relative threshold in (0, 1), got {rcond!r}")
    if tau0 is not None:
        tau0 = as_vector(tau0, robot.num_actuated, "tau0")
    tau = force_torques(ct, force, tau0, damping=damping, rcond=rcond)
    if hold:
        tau = tau + ct._holding[0]
    return tau


def contact_ideal_torques(
    robot: Robot,
    q: ArrayLike,
    task: Task,
    contacts,
    force: ArrayLike,
    tau0: ArrayLike | None = None,
    *,
    v: ArrayLike | None = None,
    hold: bool = True,
    damping: float = 0.0,
    rcond: float = DEFAULT_RCOND,
    terms: ContactTerms | None = None,
) -> np.ndarray:
    """A thin alias (contacts fourth): ``ideal_torques(robot, q, task, force, tau0,
    contacts=contacts, v=v, hold=hold, damping=damping, rcond=rcond, terms=terms)``
    (:func:`wbc.control.mappings.ideal_torques`)."""
    return contact_ideal(
        robot, q, task, contacts, force, tau0, v=v, hold=hold, damping=damping, rcond=rcond, terms=terms
    )


def contact_force(
    robot: Robot,
    q: ArrayLike,
    task: Task,
    contacts,
    tau: ArrayLike,
    *,
    v: ArrayLike | None = None,
    hold: bool = True,
    terms: ContactTerms | None = None,
) -> np.ndarray:
    """The task force of actuated torques Γ with the contacts held: X_c (Γ − Γ_h) (``hold=True``:
    the force beyond holding) or X_c Γ (C6; ``achieved_force(..., contacts=...)``).

    Returns:
        F (m; N or N·m).

    Raises:
        TaskBlockedError: the contacts hold a task direction (Λ_t does not exist).
        InvalidInputError: bad shapes or values.
    """
    if not isinstance(robot, Robot):
        raise InvalidInputError(f"robot must be a wbc.Robot, got {type(robot).__name__}")
    ct = _contact_terms(robot, q, task, contacts, v, terms)
    tau = as_vector(tau, robot.num_actuated, "tau")
    if hold:
        tau = tau - ct._holding[0]
    return ct.produced_force(tau)


def force_torques(
    ct: ContactTerms,
    force: np.ndarray,
    tau0: np.ndarray | None = None,
    *,
    damping: float = 0.0,
    rcond: float = DEFAULT_RCOND,
) -> np.ndarray:
    """Γ₀ + W⁻¹ X_cᵀ (X_c W⁻¹ X_cᵀ)⁻¹ (F − X_c Γ₀) (C11 without Γ_h, computed as C13) from validated inputs.

    Without contacts this is the paper's mapping of :func:`wbc.control.mappings.ideal_torques` itself
    (:func:`~wbc.control.ideal_core.ideal_from_terms`, its code path: the same numbers to the last bit).
    """
    if not ct.contacts:
        return ideal_from_terms(ct.terms, force, tau0, damping, rcond)
    if damping == 0:
        ct.check_rank(rcond)
        ln, rc, n = ct._consistent_gram
        if ln is None or rc < rcond:
            m = ct.task.dim
            s = np.sqrt(np.maximum(np.linalg.eigvalsh(n)[::-1], 0.0))  # cosines, descending
            rank = int((s >= rcond * max(float(s[0]), 1e-300)).sum())
            cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
            raise RankDeficientError(
                min(rank, m - 1),
                m,
                cond,
                what="D_cᵀ E = Cᵀ P_B̃ C (the task accelerations the torques can cause through the contacts)",
            )
    else:
        ct._check_task()
    cf = ct.__dict__.get("_cfused") if damping == 0 else None
    tau = cf.ideal(force, tau0) if cf is not None else _ideal(ct, force, tau0, damping)
    if not np.isfinite(tau).all():
        with np.errstate(over="ignore", invalid="ignore"):
            scale = max(
                float(np.abs(force).max(initial=0.0)),
                0.0 if tau0 is None else float(np.abs(tau0).max(initial=0.0)),
            )
            tau = _ideal(ct, force / scale, None if tau0 is None else tau0 / scale, damping) * scale
        if not np.isfinite(tau).all():
            raise InvalidInputError(
                "the contact ideal torques overflow float64: the force or tau0 is finite but too "
                "large for this configuration; scale it down (N or N·m)"
            )
    return tau


def _ideal(ct: ContactTerms, force, tau0, damping: float) -> np.ndarray:
    """y = E (D_cᵀE)⁻¹ (Λ_t⁻¹ F − D_cᵀ y₀) + y₀ and Γ = L_M y (C13); damped: (D_cᵀE + μ² I)⁻¹."""
    d = ct.actuated_task_map  # D_c, k × m
    e = ct.consistent_task_map  # E = B̃⁺ C, k × m
    lm = ct.terms.actuated_inertia_cholesky
    xdd = ct.inverse_task_inertia @ force  # Λ_t⁻¹ F, the task acceleration of the force
    if damping == 0 and d.shape[0] == d.shape[1]:
        tau0 = None  # D_c square (its Gram factor exists: full rank): Γ₀ contributes nothing, exactly
    y0 = None if tau0 is None else linalg.tri_solve(lm, tau0, lower=True)
    if damping == 0:
        rhs = xdd if y0 is None else xdd - d.T @ y0
        y = e @ linalg.cho_solve(ct._consistent_gram[0], rhs)  # (D_cᵀE)⁻¹ by its Cholesky factor
        if y0 is not None:
            y += y0
    else:
        me = d.T @ e
        me = 0.5 * (me + me.T)
        lam2 = damping * damping * max(float(np.trace(me)), 1e-300)
        y = e @ np.linalg.solve(me + lam2 * np.eye(me.shape[0]), xdd)
        if y0 is not None:
            y += y0 - e @ np.linalg.lstsq(me, d.T @ y0, rcond=None)[0]
    return lm @ y
