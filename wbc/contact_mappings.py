"""The contact-consistent ``ideal`` mapping: torques that produce a task force while contacts hold.

With the contacts held rigidly (:mod:`wbc.contact_terms`), actuated torques Γ produce the task force
F = X_c Γ with X_c = Λ_t J A_c⁻¹ Sᵀ (C6), and the holding torques Γ_h cancel the acceleration of
the constrained dynamics due to h (gravity, Coriolis). The contact-consistent ideal mapping is::

    Γ = Γ_h + Γ₀ + M X_cᵀ (X_c M X_cᵀ)⁻¹ (F − X_c Γ₀)        (hold=True)            (C11)
    Γ =       Γ₀ + M X_cᵀ (X_c M X_cᵀ)⁻¹ (F − X_c Γ₀)        (hold=False)

with M = Φ⁻¹ the actuated inertia of the free-floating robot (``TaskTerms.actuated_inertia``): the
torques Γ − Γ_h are the least Φ-norm ((Γ − Γ_h − Γ₀)ᵀ Φ (Γ − Γ_h − Γ₀), the paper's weight of
:mod:`wbc.mappings`) among those with X_c (Γ − Γ_h) = F. Without contacts (and ``hold=False``) it is
exactly :func:`wbc.mappings.ideal_torques`.

Why Φ and not Φ_c = S A_c⁻¹ Sᵀ: the internal-force torques (the null space of B) cause no
acceleration at all under the contacts, so Φ_c gives them zero weight and does not pick one
answer; Φ weighs every torque and gives the unique minimiser, which is also the unconstrained
optimum of the contact QP (:mod:`wbc.contact_qp`).

What the torques do: with ``hold=True`` the joint accelerations are those of the force alone,
q̈ = A_c⁻¹ Sᵀ (Γ − Γ_h) + (velocity/contact-drift terms), so the task acceleration is
ẍ = Λ_t⁻¹ F + (drift): F is the force beyond what holds the robot still (at v = 0 and F = 0 the
robot does not move when it can be held, i.e. ``holding_residual`` = 0). With ``hold=False``
ẍ = Λ_t⁻¹ F + J A_c⁻¹(−h) + drift: the force the torques add to whatever gravity does.

Computation (as :mod:`wbc.mappings`, with D → D_c and Λ⁻¹ → Λ_t⁻¹): in y = L_M⁻¹ Γ,
X_c = Λ_t D_cᵀ L_M⁻¹ and

    Γ − Γ_h = L_M [ D_c (D_cᵀ D_c)⁻¹ Λ_t⁻¹ F + (I − P_Dc) L_M⁻¹ Γ₀ ],   P_Dc = D_c (D_cᵀ D_c)⁻¹ D_cᵀ,

(M X_cᵀ (X_c M X_cᵀ)⁻¹ = L_M D_c Λ_t Λ_t⁻¹ (D_cᵀ D_c)⁻¹ Λ_t⁻¹ = L_M D_c G_c⁻¹ Λ_t⁻¹); the damped
variant replaces G_c⁻¹ by (G_c + μ² I)⁻¹, μ² = λ² trace(G_c).
"""

from __future__ import annotations

import numpy as np

from . import linalg, mappings
from .contact_terms import ContactTerms, compute_contact_terms
from .contacts import as_contacts
from .exceptions import InvalidInputError, RankDeficientError, UndefinedMappingError
from .robot import Robot
from .task import Task
from .terms import DEFAULT_RCOND
from .validation import as_positive, as_vector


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
            "ideal mapping (wbc.contact_mappings.contact_ideal_torques) or the contact QP "
            "(wbc.contact_qp.ContactQPController) instead"
        )


def _contact_terms(robot, q, task, contacts, v, terms) -> ContactTerms:
    if terms is not None:
        if not isinstance(terms, ContactTerms):
            raise InvalidInputError(f"terms must be wbc.contact_terms.ContactTerms, got "
                                    f"{type(terms).__name__}")
        if terms.robot is not robot or terms.task != task or terms.contacts != as_contacts(contacts):
            raise InvalidInputError("terms were computed for another robot, task or contacts")
        return terms
    return compute_contact_terms(robot, q, task, contacts, v)


def contact_ideal_torques(
    robot: Robot,
    q,
    task: Task,
    contacts,
    force,
    tau0=None,
    *,
    v=None,
    hold: bool = True,
    damping: float = 0.0,
    rcond: float = DEFAULT_RCOND,
    terms: ContactTerms | None = None,
) -> np.ndarray:
    """The contact-consistent ideal torques (C11): produce the task force F with the contacts held.

    Args:
        robot: the robot.
        q: configuration (nq).
        task: frame and axes of the force.
        contacts: the :class:`~wbc.contacts.Contact` (s) held, or None.
        force: desired task force F (m; N or N·m): with ``hold=True`` the force beyond what
            holds the robot still; X_c (Γ − Γ_h) = F.
        tau0: secondary actuated torque Γ₀ (k; N or N·m), projected (Φ-orthogonally) into the null
            space of X_c; default zero.
        v: velocity (nv; m/s, rad/s), or None for zero (enters Γ_h through h(q, v) and J̇_c v).
        hold: add the holding torques Γ_h (default True).
        damping: 0 for the exact mapping (raises when X_c is rank deficient); > 0 for the damped
            least-squares best effort (λ relative to the Frobenius norm of D_c).
        rcond: relative singular-value threshold of the rank test.
        terms: the :class:`~wbc.contact_terms.ContactTerms` at this state, if already computed.

    Returns:
        Actuated torques Γ (k; N or N·m). With ``damping=0``: X_c (Γ − Γ_h) = F (hold) or
        X_c Γ = F (no hold).

    Raises:
        RankDeficientError: X_c has rank below m (``damping=0``); TaskBlockedError when the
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


def force_torques(ct: ContactTerms, force: np.ndarray, tau0: np.ndarray | None = None, *,
                  damping: float = 0.0, rcond: float = DEFAULT_RCOND) -> np.ndarray:
    """Γ₀ + M X_cᵀ (X_c M X_cᵀ)⁻¹ (F − X_c Γ₀) (C11 without Γ_h) from validated inputs.

    Without contacts this is :func:`wbc.mappings.ideal_torques` itself (same code path, so the
    same numbers to the last bit).
    """
    if not ct.contacts:
        return mappings.ideal_torques(ct.robot, ct.terms.q, ct.task, force, tau0, damping=damping,
                                      rcond=rcond, terms=ct.terms)
    if damping == 0:
        ct.check_rank(rcond)
        ln, rc, n = ct._consistent_gram
        if ln is None or rc < rcond:
            m = ct.task.dim
            s = np.sqrt(np.maximum(np.linalg.eigvalsh(n)[::-1], 0.0))  # cosines, descending
            rank = int((s >= rcond * max(float(s[0]), 1e-300)).sum())
            cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
            raise RankDeficientError(min(rank, m - 1), m, cond, what="D_cᵀ E = Cᵀ P_B̃ C (the task "
                                     "accelerations the torques can cause through the contacts)")
    else:
        ct._check_task()
    tau = _ideal(ct, force, tau0, damping)
    if not np.isfinite(tau).all():
        with np.errstate(over="ignore", invalid="ignore"):
            scale = max(float(np.abs(force).max(initial=0.0)),
                        0.0 if tau0 is None else float(np.abs(tau0).max(initial=0.0)))
            tau = _ideal(ct, force / scale, None if tau0 is None else tau0 / scale, damping) * scale
        if not np.isfinite(tau).all():
            raise InvalidInputError(
                "the contact ideal torques overflow float64: the force or tau0 is finite but too "
                "large for this configuration; scale it down (N or N·m)")
    return tau


def _ideal(ct: ContactTerms, force, tau0, damping: float) -> np.ndarray:
    """y = E (D_cᵀE)⁻¹ (Λ_t⁻¹ F − D_cᵀ y₀) + y₀ and Γ = L_M y (C13); damped: (D_cᵀE + μ² I)⁻¹."""
    d = ct.actuated_task_map  # D_c, k × m
    e = ct.consistent_task_map  # E = B̃⁺ C, k × m
    lm = ct.terms.actuated_inertia_cholesky
    xdd = ct.inverse_task_inertia @ force  # Λ_t⁻¹ F, the task acceleration of the force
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
