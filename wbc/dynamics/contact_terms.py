"""Contact-consistent dynamics terms: what the torques do while some frames are held rigidly.

Dynamics with rigid contacts (:mod:`wbc.model.contacts` for the conventions)::

    A q̈ + h = Sᵀ Γ + J_cᵀ λ                                                    (C1)
    J_c q̈ + J̇_c v = 0                                                            (C2)

J_c (n_c × nv) stacks the ``LOCAL`` frame Jacobians of the contacts (3 linear rows for a point
contact, 6 rows otherwise), λ (n_c) the force/moment of the environment on the robot in the contact
frames, and J̇_c v (``contact_drift``) the contact acceleration at q̈ = 0: Pinocchio's
``getFrameAcceleration(LOCAL)`` (spatial) for 6-D contacts and ``getFrameClassicalAcceleration
(LOCAL)`` for 3-D point contacts — the constraints ``pin.constraintDynamics`` enforces for
``CONTACT_6D`` and ``CONTACT_3D`` (checked numerically: with v ≠ 0 the spatial acceleration of a
point contact differs from the classical one and only the classical one matches Pinocchio).

Eliminating q̈ from (C1) with (C2), for J_c of full row rank (else the contact forces are not unique:
:class:`RedundantContactsError`), with Λ_c = (J_c A⁻¹ J_cᵀ)⁻¹::

    λ(Γ) = λ₀ − K Γ,   K = Λ_c J_c A⁻¹ Sᵀ,   λ₀ = Λ_c (J_c A⁻¹ h − J̇_c v)          (C3)
    q̈ = A_c⁻¹ (Sᵀ Γ − h) − A⁻¹ J_cᵀ Λ_c J̇_c v                                    (C4)
    A_c⁻¹ = A⁻¹ − A⁻¹ J_cᵀ Λ_c J_c A⁻¹ = A⁻¹ N_cᵀ ⪰ 0                              (C5)

A_c⁻¹ is the constrained inverse inertia (N_cᵀ = I − J_cᵀ Λ_c J_c A⁻¹). The task acceleration is
ẍ = J q̈ + J̇ v, so the part due to the torques is J A_c⁻¹ Sᵀ Γ, and with the task inertia under
contacts Λ_t the force the torques produce at the task frame is (Eq. 23 with A⁻¹ → A_c⁻¹)::

    Λ_t = (J A_c⁻¹ Jᵀ)⁻¹,   F = X_c Γ,   X_c = Λ_t J A_c⁻¹ Sᵀ                      (C6)

Without contacts A_c⁻¹ = A⁻¹ and X_c = X of the paper.

Computation (no explicit inverse)
---------------------------------
With A = L Lᵀ, Ŝ = L⁻¹ Sᵀ, Ĵ = L⁻¹ Jᵀ, ĥ = L⁻¹ h and the QR L⁻¹ J_cᵀ = [Q₁ Q_⊥] [R₁; 0]
(R₁ n_c × n_c upper triangular, Q_⊥ an orthonormal basis of the complement of the range)::

    A_c⁻¹ = L⁻ᵀ Q_⊥ Q_⊥ᵀ L⁻¹,   B = Q_⊥ᵀ Ŝ,   C = Q_⊥ᵀ Ĵ,   r = Q_⊥ᵀ ĥ               (C7)
    Λ_c = R₁⁻¹ R₁⁻ᵀ,   K = R₁⁻¹ Q₁ᵀ Ŝ,   λ₀ = R₁⁻¹ (Q₁ᵀ ĥ − R₁⁻ᵀ J̇_c v)            (C8)
    Lᵀ q̈ = Q_⊥ (B Γ − r) − Q₁ R₁⁻ᵀ J̇_c v                                          (C9)
    Φ_c = S A_c⁻¹ Sᵀ = Bᵀ B,   Λ_t⁻¹ = Cᵀ C = R_Cᵀ R_C  (C = U_C R_C, thin QR),
    X_c = Λ_t Cᵀ B = R_C⁻¹ U_Cᵀ B                                                   (C10)

In the mass-normalised torque coordinates y = L_M⁻¹ Γ of :mod:`wbc.dynamics.terms` (M = Φ⁻¹ = L_M L_Mᵀ the
free-floating actuated inertia, ‖y‖² = Γᵀ Φ Γ): B̃ = B L_M and D_c = B̃ᵀ C (k × m), so that
X_c = Λ_t D_cᵀ L_M⁻¹ and the task acceleration of Γ is D_cᵀ y. Without contacts D_c = D.

What a control step evaluates (the matrices above are what it means; B, C, Q_⊥ and A_c⁻¹ are
built only when asked for): only the thin Q₁ (n_c columns), the projector P_⊥ = I − Q₁ Q₁ᵀ = Q_⊥Q_⊥ᵀ
applied to Ĵ and ĥ (Ĵ_⊥ = Q_⊥ C, ĥ_⊥ = Q_⊥ r: QR of Ĵ_⊥ gives R_C, Cᵀ C = Ĵ_⊥ᵀ Ĵ_⊥), Ĵ from
``TaskTerms`` (its Cholesky factor L and L⁻¹Jᵀ reused), and — with the passive coordinates first,
A's factor L = [[L_b, 0], [·, L_M]] — Ŝ = [0; L_M⁻¹] never formed: D_c = the actuated rows of Ĵ_⊥,
B̃ = Q_⊥,aᵀ, Q₁ᵀ Ŝ = (L_M⁻ᵀ Q₁,a)ᵀ, X_c = R_C⁻¹ P with P = U_Cᵀ B = R_C⁻ᵀ (L_M⁻ᵀ D_c)ᵀ, and
Φ_c = Φ − (Q₁ᵀŜ)ᵀ(Q₁ᵀŜ). Other robots (passive joints not first) form Ŝ and use the same formulas.

The terms are computed in layers, one module each: the contacts' projection and forces (C1–C5,
C7–C9; :mod:`wbc.dynamics.contact_projection`), the task under contacts (C6, C10;
:mod:`wbc.dynamics.contact_task`), the holding and task torques (the solves with B̃⁺;
:mod:`wbc.dynamics.contact_holding`). This module puts them together as :class:`ContactTerms`, fills
them from the compiled contact core when there is one, and keeps the last ones per robot
(:func:`compute_contact_terms`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from wbc._native import _fused
from wbc.dynamics.contact_holding import HOLD_RCOND, ContactHoldingTerms
from wbc.dynamics.contact_projection import CONTACT_RCOND, RedundantContactsError, contact_frame_ids
from wbc.dynamics.contact_task import TaskBlockedError
from wbc.dynamics.task_terms import TaskTerms, compute_task_terms
from wbc.exceptions import InvalidInputError
from wbc.model.contacts import as_contacts
from wbc.model.robot import Robot
from wbc.model.task import Task

__all__ = [
    "CONTACT_RCOND",
    "HOLD_RCOND",
    "ContactTerms",
    "RedundantContactsError",
    "TaskBlockedError",
    "build_contact_terms",
    "compute_contact_terms",
    "contact_frame_ids",
]

_COMPILED_CONTACT_RCOND = 1e-5
"""The compiled contact core (:func:`wbc._fused.contact_core`) defers to the pure-Python code when
the rcond estimate of the factor of Λ_c⁻¹ (Jacobi-scaled, or of R₁) is below this: far above
CONTACT_RCOND, so the decision on redundant contacts, and every ill-conditioned state, stay with the
QR of :mod:`wbc.dynamics.contact_projection` (the compiled core works on the normal matrix
J_c A⁻¹ J_cᵀ, whose condition number is squared)."""

_COMPILED_HOLD_RCOND = 1e-3
"""... below this rcond of the factor of G_b (10× the Woodbury threshold
``_HOLD_FAST_RCOND`` of :mod:`wbc.dynamics.contact_holding`)."""

_COMPILED_TASK_RCOND = 1e-4
"""... below this scale-free singular value of the task (of R_C, of D_c R_C⁻¹) or rcond of the factor
of D_cᵀ D_c (1000× DEFAULT_RCOND: the rank decisions of ``check_rank`` and ``_check_task``)."""


class ContactTerms(ContactHoldingTerms):
    """Contact-consistent dynamics terms at one state (see the module doc for the equations).

    Build with :func:`compute_contact_terms`. Every matrix is evaluated lazily and cached.

    Attributes:
        terms: the free-floating :class:`~wbc.dynamics.terms.TaskTerms` at the same state.
        contacts: the contacts, in the order of the stacked λ.
        robot, task: as in ``terms``.
    """

    def __getstate__(self) -> dict:
        """Pickling and copies: the compiled contact core (raw buffers) is left out; what it
        computed stays in the cache, and the rest comes from the pure-Python code on demand."""
        state = self.__dict__.copy()
        state.pop("_cfused", None)
        return state

    def _compiled_core(self) -> bool:
        """Fill the cache from the compiled contact core (:func:`wbc._fused.contact_core`): the
        contact forces' map and bias, Λ_c, the holding torques, Λ_t⁻¹, R_C, X_c, the rank data and
        the pieces of the contact ideal torques, from the tree-sparse factor of A (no dense factor,
        no QR). False (nothing stored) where there is no compiled core or the state is near one of
        the rank decisions, which this module's QR-based code then takes."""
        t = self.terms
        if not t._compiled or not self.contacts or _CONTACT_CORE is None:
            return False
        cache = t.__dict__
        if "_gram" not in cache:
            t._core()
        fc = cache.get("_fused")
        if fc is None:
            return False
        jc, drift = self._kinematics()
        return (
            _CONTACT_CORE(
                fc,
                t.jacobian,
                jc,
                t.nonlinear_effects,
                drift,
                self.__dict__,
                _COMPILED_CONTACT_RCOND,
                _COMPILED_HOLD_RCOND,
                _COMPILED_TASK_RCOND,
            )
            == 0
        )


_CONTACT_CORE = getattr(_fused, "contact_core", None)
"""The compiled contact core, or None (no compiled core, or an extension built before it existed:
an editable install whose ``wbc._fused`` was not rebuilt — then the pure-Python path)."""


def _same_objects(a: list, b: tuple) -> bool:
    """The same objects in the same order (identity, not equality: cheap, and never wrong)."""
    return len(a) == len(b) and all(x is y for x, y in zip(a, b, strict=True))


def build_contact_terms(
    robot: Robot,
    q: ArrayLike,
    task: Task,
    contacts,
    v: ArrayLike | None = None,
    *,
    terms: TaskTerms | None = None,
) -> ContactTerms:
    """The contact-consistent terms of ``robot`` at (q, v) for ``task`` with ``contacts`` held.

    Args:
        robot: the robot.
        q: configuration (nq).
        task: the force task.
        contacts: a :class:`~wbc.model.contacts.Contact`, a sequence of them, or None (no contact: the
            terms reduce to the free-floating ones).
        v: velocity (nv; m/s, rad/s), or None for zero (then J̇_c v = 0 and h = g).
        terms: the :class:`~wbc.dynamics.terms.TaskTerms` at the same (q, v) if already computed.

    Returns:
        The terms; the last ones are kept in ``robot.state_cache`` (same q, v, task and contacts → the same
        object).

    Raises:
        InvalidInputError: bad q, v, contacts, or ``terms`` for another robot, task or state.
        UnknownFrameError: a contact frame or the task frame is not in the model.
        InvalidInputError: (also) a contact frame fixed to the world.
        RedundantContactsError: J_c is not of full row rank (a RankDeficientError).
    """
    if not isinstance(robot, Robot):
        raise InvalidInputError(f"robot must be a wbc.Robot, got {type(robot).__name__}")
    if not isinstance(task, Task):
        raise InvalidInputError(
            f"with contacts the task is one wbc.Task, got {type(task).__name__} (the contact terms "
            "are those of a single task; several force tasks under contacts: WholeBodyController)"
        )
    if terms is not None and not isinstance(terms, TaskTerms):
        raise InvalidInputError(
            f"terms must be the wbc.TaskTerms at the same state (compute_terms without contacts), "
            f"got {type(terms).__name__}"
        )
    cache = robot.state_cache
    ids = cache.contact_frames
    hit = ids is not None and (
        (type(contacts) is tuple and ids[0] is contacts)  # (a tuple cannot change)
        or (type(contacts) is list and _same_objects(contacts, ids[1]))  # the same Contact objects
    )
    if not hit:
        given = contacts
        contacts = as_contacts(contacts)
        cache.store_contact_frames(given, contacts, contact_frame_ids(robot, contacts))  # UnknownFrameError
        ids = cache.contact_frames
    contacts, frame_ids = ids[1], ids[2]
    if terms is None:
        terms = compute_task_terms(robot, q, task, v)
    elif not (q is terms.q and (v is terms.v or (v is None and terms.v is None))):
        if not isinstance(terms, TaskTerms) or terms.robot is not robot or terms.task != task:
            raise InvalidInputError("terms were computed for another robot or task")
        qv = robot.check_configuration(q)
        vv = None if v is None else robot.check_velocity(v)
        same_v = (
            (terms.v is None and (vv is None or not vv.any()))
            or (terms.v is not None and vv is not None and np.array_equal(terms.v, vv))
            or (terms.v is not None and vv is None and not terms.v.any())
        )
        if not np.array_equal(terms.q, qv) or not same_v:
            raise InvalidInputError("terms were computed at another configuration or velocity")
    elif not isinstance(terms, TaskTerms) or terms.robot is not robot or terms.task != task:
        raise InvalidInputError("terms were computed for another robot or task")
    key = (id(terms), contacts)
    cached = cache.contact_terms
    if cached is not None and cached[0] == key and cached[1].terms is terms:
        return cached[1]
    out = ContactTerms(terms, contacts, frame_ids)
    if not out._compiled_core():
        out._qr  # noqa: B018  (RedundantContactsError now, not at the first use)
    cache.store_contact_terms(key, out)
    return out


def compute_contact_terms(
    robot: Robot,
    q: ArrayLike,
    task: Task,
    contacts,
    v: ArrayLike | None = None,
    *,
    terms: TaskTerms | None = None,
) -> ContactTerms:
    """A thin alias (contacts fourth) of ``compute_terms(robot, q, task, v, contacts=contacts,
    terms=terms)`` (:func:`wbc.dynamics.terms.compute_terms`), which calls
    :func:`build_contact_terms`."""
    return build_contact_terms(robot, q, task, contacts, v, terms=terms)
