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

from math import isfinite

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg.lapack import dpotrs as _potrs

from wbc.dynamics.drift import compensation
from wbc.dynamics.terms import DEFAULT_RCOND, TaskTerms, compute_terms
from wbc.exceptions import InvalidInputError
from wbc.model.robot import Robot
from wbc.model.task import Task
from wbc.model.task_stack import TaskStack, as_task
from wbc.util import linalg
from wbc.util.validation import as_positive, as_vector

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
    return compute_terms(robot, q, task, v)


def generalized_jacobian(
    robot: Robot, q: ArrayLike, task: TaskLike, *, terms: TaskTerms | None = None
) -> np.ndarray:
    """J* (m × k), the generalized Jacobian: ẋ = J* q̇_a under zero passive momentum (Eq. 4–6).

    J* = J_a + J_b H with H = −A_bb⁻¹ A_ba (Eq. A.8).

    Args:
        robot: the robot; its passive joints must form the root of the kinematic tree.
        q: configuration (nq; Pinocchio convention, quaternion x, y, z, w).
        task: frame and axes.

    Raises:
        UndefinedMappingError: passive joints elsewhere than at the root.
    """
    return _terms(robot, q, task, terms).generalized_jacobian.copy()


def generalized_transpose_torques(
    robot: Robot, q: ArrayLike, task: TaskLike, force: ArrayLike, *, terms: TaskTerms | None = None
) -> np.ndarray:
    """Γ_a = (J*)ᵀ F (Eq. 8): the generalized-Jacobian transpose, the baseline mapping.

    Args:
        force: desired end-effector force F (m; N for linear rows, N·m for angular rows).

    Returns:
        Actuated torques Γ_a (k; N for prismatic, N·m for revolute joints), in the order of the
        actuated coordinates in the velocity vector.
    """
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
) -> np.ndarray:
    """Γ_a = (Jᵏ)ᵀ F + (Nᵏ)ᵀ Γ₀ (Eq. 24–25): the torques that produce F (see the module doc).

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
        v: velocity (nv; rad/s, m/s), used with ``compensate=True`` (default zero).

    Returns:
        Actuated torques Γ_a (k). With ``damping=0`` they satisfy X Γ_a = F exactly (compensated:
        Λ (J q̈ + J̇ v) = F).

    Raises:
        RankDeficientError: X has rank below the task dimension (too few actuators, or a
            singular configuration) and ``damping`` is 0; it carries the rank and condition number.
    """
    if v is not None and not compensate:
        raise InvalidInputError("v is used only with compensate=True (the paper's mapping does not use it)")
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


def ideal_from_terms(
    t: TaskTerms,
    force,
    tau0=None,
    damping: float = 0.0,
    rcond: float = DEFAULT_RCOND,
    *,
    check_tau0: bool = True,
) -> np.ndarray:
    """:func:`ideal_torques` on terms already computed (the controllers' per-step path).

    ``damping`` and ``rcond`` are taken as valid numbers; ``force`` and ``tau0`` are checked
    (shape, finite) as in :func:`ideal_torques` (``check_tau0=False``: Γ₀ is a float64 k-vector
    computed from validated terms; a non-finite one still raises, as an overflow).

    Raises:
        RankDeficientError: X is rank deficient and ``damping`` is 0.
        InvalidInputError: a bad force or Γ₀.
    """
    force = _finite(force, t.jacobian.shape[0], "force")
    if tau0 is not None and (check_tau0 or type(tau0) is not np.ndarray):
        tau0 = _finite(tau0, t.robot.num_actuated, "tau0")
    if damping == 0:
        lg, rc = t._gram
        if lg is None or rc < rcond:
            t.check_rank(rcond)  # raises, with the rank and condition number
        tau = ideal_from_gram(t, lg, force, tau0)
    else:
        tau = _ideal(t, force, tau0, damping)
    if not isfinite(float(tau.dot(tau))) and not np.isfinite(tau).all():
        # the inputs are finite but an intermediate overflowed: the mapping is linear in
        # (F, Γ₀), so solve at unit scale and scale back
        with np.errstate(over="ignore", invalid="ignore"):
            scale = max(
                float(np.abs(force).max(initial=0.0)),
                0.0 if tau0 is None else float(np.abs(tau0).max(initial=0.0)),
            )
            tau = _ideal(t, force / scale, None if tau0 is None else tau0 / scale, damping) * scale
        _check_overflow(tau, "the ideal torques", force=force, tau0=tau0)
    return tau


_F64 = np.dtype(np.float64)


def _finite(value, size: int, what: str) -> np.ndarray:
    """``as_vector`` with a fast path for a finite float64 vector of the right shape (not copied:
    the mappings do not modify their inputs)."""
    if (
        type(value) is np.ndarray
        and value.dtype == _F64
        and value.shape == (size,)
        and isfinite(value.dot(value))
    ):  # finite only when every entry is (else: the full check)
        return value
    return as_vector(value, size, what)


def ideal_from_gram(t: TaskTerms, lg: np.ndarray, force: np.ndarray, tau0: np.ndarray | None) -> np.ndarray:
    """The ideal torques Γ_a = (Jᵏ)ᵀ F + (Nᵏ)ᵀ Γ₀ (Eq. 24–25) of X of full rank, without checks.

    Γ = Γ₀ + Ĵᵀ G⁻¹ (Λ⁻¹ F − Y_aᵀ Γ₀), G = Dᵀ D = Ĵ Y_a with ``lg`` its lower Cholesky factor L_G
    (``t._gram[0]``). The same torques as the form of the module doc: L_M D = M Y_a = Ĵᵀ and
    Dᵀ L_M⁻¹ = Y_aᵀ, so L_M [D G⁻¹ Λ⁻¹ F + (I − D G⁻¹ Dᵀ) L_M⁻¹ Γ₀] = Ĵᵀ G⁻¹ Λ⁻¹ F + Γ₀ − Ĵᵀ G⁻¹ Y_aᵀ Γ₀.

    The per-step path of the controllers and of :func:`ideal_from_terms`: ``force`` (m; N or N·m)
    and ``tau0`` (k; N or N·m, or None for zero) are float64 vectors of the right shape, taken as
    they are (a non-finite result is the caller's to check). One compiled call
    (:meth:`wbc._fused.FusedCore.ideal`) when the terms come from the compiled core and ``lg`` is
    its factor of G. Returns Γ_a (k; N or N·m).
    """
    if tau0 is not None and tau0.shape[0] == force.shape[0]:
        # k = m and X has full rank (the exact path): its null space is {0}, so (Nᵏ)ᵀ Γ₀ = 0
        # exactly; the formula would leave rounding of order ε‖Γ₀‖ instead
        tau0 = None
    fused = t.__dict__.get("_fused")
    if fused is not None and lg is not None and lg is fused.gram_factor:
        return fused.ideal(force, tau0)
    # (ndarray.dot: the same products as @, bit for bit, without the matmul dispatch)
    xdd = t.inverse_task_inertia.dot(force)  # desired task acceleration Λ⁻¹ F
    if tau0 is not None:
        xdd -= t._ya.T.dot(tau0)
    w, _ = _potrs(lg, xdd, 1)  # lower=1 (positional: keywords cost ~0.2 µs a call)
    tau = t._jhat_t.dot(w)
    if tau0 is not None:
        tau += tau0
    return tau


def _ideal(t: TaskTerms, force: np.ndarray, tau0: np.ndarray | None, damping: float) -> np.ndarray:
    """Γ_a = L_M [ D (DᵀD)⁻¹ Λ⁻¹ F + (I − P_D) L_M⁻¹ Γ₀ ] (damped when ``damping > 0``)."""
    d = t.actuated_task_map  # k × m
    xdd = t.inverse_task_inertia @ force  # desired task acceleration Λ⁻¹ F
    if damping == 0:
        lg = t.gram_cholesky[0]
        y = d @ linalg.cho_solve(lg, xdd)  # (Dᵀ)⁺ ẍ = D (DᵀD)⁻¹ ẍ
    else:
        g = d.T @ d
        lam2 = damping * damping * max(float(np.trace(g)), 1e-300)
        y = d @ np.linalg.solve(g + lam2 * np.eye(g.shape[0]), xdd)
    lm = t.actuated_inertia_cholesky  # R = L_M⁻¹
    if tau0 is not None and damping == 0 and d.shape[0] == d.shape[1]:
        tau0 = None  # D square and invertible: I − P_D = 0, Γ₀ contributes nothing (as ideal_from_gram)
    if tau0 is not None:
        r_tau0 = linalg.tri_solve(lm, tau0, lower=True)
        if damping == 0:
            y += r_tau0 - d @ linalg.cho_solve(t.gram_cholesky[0], d.T @ r_tau0)
        else:
            g = d.T @ d
            y += r_tau0 - d @ np.linalg.lstsq(g, d.T @ r_tau0, rcond=None)[0]
    return lm @ y  # Γ = R⁻¹ y


def _check_overflow(value: np.ndarray, what: str, **inputs) -> None:
    """Raise InvalidInputError when finite inputs gave a non-finite result (float64 overflow)."""
    if np.isfinite(value).all():
        return
    sizes = ", ".join(
        f"max |{name}| = {float(np.abs(x).max(initial=0.0)):.3g}"
        for name, x in inputs.items()
        if x is not None
    )
    raise InvalidInputError(
        f"{what} overflow float64 ({sizes}): the inputs are finite but too large for this "
        "configuration; scale them down (forces in N or N·m, torques in N or N·m)"
    )


def achieved_force(
    robot: Robot,
    q: ArrayLike,
    task: TaskLike,
    tau: ArrayLike,
    *,
    damping: float = 0.0,
    terms: TaskTerms | None = None,
) -> np.ndarray:
    """F = J̄ᵀ Sᵀ Γ_a (Eq. 23): the end-effector force produced by actuated torques.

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
    """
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
