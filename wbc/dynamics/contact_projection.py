"""The contacts' projection and forces: what holding some frames rigidly leaves of the dynamics.

Part of the contact-consistent terms (:mod:`wbc.dynamics.contact_terms` has the equations and the
entry point :func:`~wbc.dynamics.contact_terms.compute_contact_terms`): the contact kinematics J_c
and J̇_c v (C1, C2), the QR of the whitened contact Jacobian L⁻¹ J_cᵀ = Q₁ R₁ that every other term
is read off, the projector P_⊥ = I − Q₁ Q₁ᵀ onto the motions the contacts leave free (C7), the
contact forces λ(Γ) = λ₀ − K Γ with Λ_c = R₁⁻¹ R₁⁻ᵀ (C3, C8), the constrained acceleration (C4, as
C9) and the constrained inverse inertia A_c⁻¹ = L⁻ᵀ Q_⊥ Q_⊥ᵀ L⁻¹ (C5, C7), with B = Q_⊥ᵀ Ŝ and
Φ_c = Bᵀ B. Units: SI (N, N·m; m/s², rad/s²).

The full-rank test of J_c (:class:`RedundantContactsError`) is made here, on the QR: the forces
are not unique for redundant contacts.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dgeqrf, dorgqr

from wbc.dynamics.task_terms import TaskTerms, cached_property
from wbc.exceptions import InvalidInputError, RankDeficientError
from wbc.model.contacts import Contact
from wbc.model.robot import Robot
from wbc.model.task import Task
from wbc.util import linalg

CONTACT_RCOND = 1e-9
"""Reciprocal condition number of L⁻¹ J_cᵀ (i.e. of R₁) below which the contacts count as redundant
(Λ_c = R₁⁻¹ R₁⁻ᵀ would lose every significant digit in λ)."""


class RedundantContactsError(RankDeficientError):
    """J_c (the stacked contact Jacobians) is not of full row rank: the contacts are redundant.

    The contact forces are then not unique (a statically indeterminate support, e.g. two 6-D
    contacts on one rigid body, or a 6-D contact on a body that a single joint links to another
    contact). Attributes as :class:`~wbc.exceptions.RankDeficientError` (``required`` = n_c).
    """

    def __init__(self, rank: int, required: int, condition_number: float, frames: Iterable[str]):
        self.rank = rank
        self.required = required
        self.condition_number = condition_number
        Exception.__init__(
            self,
            f"contacts are redundant: the stacked contact Jacobian J_c of {list(frames)} has rank "
            f"{rank} < {required} rows (condition number {condition_number:.3g}), so the contact "
            "forces are not unique; use fewer contacts, point contacts instead of surfaces, or "
            "contacts on bodies that can move relative to each other",
        )


def contact_frame_ids(robot: Robot, contacts: Iterable[Contact]) -> tuple[int, ...]:
    """Frame ids of the contact frames of ``robot``.

    Raises:
        UnknownFrameError: a contact frame that is not in the model.
        InvalidInputError: a frame fixed to the world (its parent joint is the universe: the
            ``universe`` frame, or the base link of a fixed-base robot), which no force can act on.
    """
    model = robot.model
    out = []
    for c in contacts:
        fid = robot.frame_id(c.frame)
        if model.frames[fid].parentJoint == 0:
            raise InvalidInputError(
                f"contact frame {c.frame!r} is fixed to the world (its parent "
                "joint is the universe): it cannot be held by the environment"
            )
        out.append(fid)
    return tuple(out)


class ContactProjection:
    """The contacts' projection and the contact forces at one state (the module doc; the base of
    :class:`~wbc.dynamics.contact_terms.ContactTerms`, which is what to build and use).

    Attributes:
        terms: the free-floating :class:`~wbc.dynamics.terms.TaskTerms` at the same state.
        contacts: the contacts, in the order of the stacked λ.
        robot, task: as in ``terms``.
    """

    def __init__(self, terms: TaskTerms, contacts: tuple[Contact, ...], frame_ids=None):
        self.terms = terms
        self.contacts = contacts
        self.robot: Robot = terms.robot
        self.task: Task = terms.task
        self.dims = tuple(c.dim for c in contacts)
        """Rows of each contact in the stacked λ."""
        self.num_rows = int(sum(self.dims))
        """n_c, the size of the stacked contact force."""
        robot = self.robot
        self._frame_ids = frame_ids if frame_ids is not None else contact_frame_ids(robot, contacts)
        # passive coordinates first (a floating base) or none (a fixed base): L⁻¹Sᵀ = [0; L_M⁻¹]
        self._fast = bool(robot._contiguous or robot.passive_dofs.size == 0)
        self._nb = int(robot.passive_dofs.size)

    def _kinematics(self) -> tuple[np.ndarray, np.ndarray]:
        """(J_c, J̇_c v), as ``contact_jacobian`` and ``contact_drift`` (and stored as them), from
        one forward-kinematics pass (with the velocity when there is one)."""
        robot, t = self.robot, self.terms
        model, data = robot.model, robot.data
        nv, v = robot.nv, t.v
        jc = np.empty((self.num_rows, nv))
        drift = np.zeros(self.num_rows)
        moving = v is not None and bool(v.any())
        if moving:
            zero = _ZEROS.get(nv)
            if zero is None:
                zero = _ZEROS[nv] = np.zeros(nv)
            pin.forwardKinematics(model, data, t.q, v, zero)
            pin.computeJointJacobians(model, data)  # (from the placements just computed)
        else:
            pin.computeJointJacobians(model, data, t.q)
        row = 0
        for dim, fid in zip(self.dims, self._frame_ids, strict=True):
            jc[row : row + dim] = pin.getFrameJacobian(model, data, fid, _LOCAL)[:dim]
            if moving:
                if dim == 3:
                    drift[row : row + 3] = pin.getFrameClassicalAcceleration(model, data, fid, _LOCAL).linear
                else:
                    drift[row : row + 6] = pin.getFrameAcceleration(model, data, fid, _LOCAL).vector
            row += dim
        cache = self.__dict__
        cache["contact_jacobian"] = jc
        cache["contact_drift"] = drift
        return jc, drift

    # ---------------------------------------------------------------- kinematics
    @cached_property
    def contact_jacobian(self) -> np.ndarray:
        """J_c, n_c × nv: stacked LOCAL frame Jacobians (3 linear rows for a point contact)."""
        robot = self.robot
        model, data = robot.model, robot.data
        nv = robot.nv
        out = np.empty((self.num_rows, nv))
        if not self.contacts:
            return out
        pin.computeJointJacobians(model, data, self.terms.q)
        row = 0
        for dim, fid in zip(self.dims, self._frame_ids, strict=True):
            j6 = pin.getFrameJacobian(model, data, fid, pin.LOCAL)
            out[row : row + dim] = j6.reshape(6, nv)[:dim]
            row += dim
        return out

    @cached_property
    def contact_drift(self) -> np.ndarray:
        """J̇_c v, n_c (m/s², rad/s²): the contact acceleration at q̈ = 0, in the contact frames.

        6-D contacts: the spatial acceleration (``getFrameAcceleration``, LOCAL); point contacts:
        the classical acceleration of the point (``getFrameClassicalAcceleration``, LOCAL), as
        Pinocchio's ``constraintDynamics`` (CONTACT_6D / CONTACT_3D). Zero when v is not given.
        """
        v = self.terms.v
        out = np.zeros(self.num_rows)
        if v is None or not self.contacts or not np.any(v):
            return out
        robot = self.robot
        model, data = robot.model, robot.data
        pin.forwardKinematics(model, data, self.terms.q, v, np.zeros(robot.nv))
        row = 0
        for dim, fid in zip(self.dims, self._frame_ids, strict=True):
            if dim == 3:
                out[row : row + 3] = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL).linear
            else:
                out[row : row + 6] = pin.getFrameAcceleration(model, data, fid, pin.LOCAL).vector
            row += dim
        return out

    # ---------------------------------------------------------------- the projection (C7)
    @cached_property
    def _whitened(self) -> tuple[np.ndarray, np.ndarray]:
        """(ĥ, W) = L⁻¹ (h, J_cᵀ) in one triangular solve (Ĵ = L⁻¹Jᵀ is ``terms._c_full``)."""
        t, robot = self.terms, self.robot
        nc = self.num_rows
        rhs = np.empty((robot.nv, 1 + nc), order="F")
        rhs[:, 0] = t.nonlinear_effects
        rhs[:, 1:] = self.contact_jacobian.T
        out = linalg.tri_solve(t.cholesky, rhs, lower=True)
        return out[:, 0], out[:, 1:]

    @cached_property
    def _s_hat(self) -> np.ndarray:
        """Ŝ = L⁻¹ Sᵀ, nv × k (only built when the passive coordinates are not first)."""
        return linalg.tri_solve(self.terms.cholesky, self.robot.selection.T, lower=True)

    @cached_property
    def _qr(self) -> tuple[np.ndarray, np.ndarray]:
        """(Q₁, R₁): thin QR of W = L⁻¹ J_cᵀ, Q₁ nv × n_c orthonormal, R₁ n_c × n_c (rank checked).

        Raises:
            RedundantContactsError: J_c is not of full row rank.
        """
        nv, nc = self.robot.nv, self.num_rows
        if nc == 0:
            return np.zeros((nv, 0)), np.zeros((0, 0))
        w = self._whitened[1]
        frames = [c.frame for c in self.contacts]
        if nc > nv:
            s = np.linalg.svd(w, compute_uv=False)
            rank = int((s > 1e-9 * s.max()).sum()) if s.size and s.max() > 0 else 0
            raise RedundantContactsError(rank, nc, float("inf"), frames)
        qr, tau, _, info = dgeqrf(w)
        if info != 0:  # pragma: no cover - invalid arguments only
            raise InvalidInputError(f"QR of the contact Jacobian failed (LAPACK info {info})")
        r1 = upper_triangle(qr, nc)
        diag = np.abs(r1.diagonal())
        if diag.min() <= 1e-300 or linalg.triangular_rcond(r1, lower=False) < CONTACT_RCOND:
            s = np.linalg.svd(w, compute_uv=False)
            rank = int((s > CONTACT_RCOND * s.max()).sum()) if s.max() > 0 else 0
            cond = float(s.max() / s.min()) if s.min() > 0 else float("inf")
            raise RedundantContactsError(min(rank, nc - 1), nc, cond, frames)
        self._reflectors = (qr, tau)
        q1, _, info = dorgqr(qr, tau)
        if info != 0:  # pragma: no cover
            raise InvalidInputError(f"QR of the contact Jacobian failed (LAPACK info {info})")
        return q1, r1

    @cached_property
    def _q_perp(self) -> np.ndarray:
        """Q_⊥, nv × (nv − n_c): orthonormal basis of the complement of the range of W (built
        only on demand: the step itself works with P_⊥ = I − Q₁Q₁ᵀ)."""
        nv, nc = self.robot.nv, self.num_rows
        q1 = self._qr[0]
        if nc == 0:
            return np.eye(nv)
        qr, tau = self._reflectors
        work = np.zeros((nv, nv), order="F")
        work[:, :nc] = qr
        q, _, info = dorgqr(work, tau)
        if info != 0:  # pragma: no cover
            raise InvalidInputError(f"QR of the contact Jacobian failed (LAPACK info {info})")
        del q1
        return q[:, nc:]

    def _perp(self, x: np.ndarray) -> np.ndarray:
        """P_⊥ x = x − Q₁ (Q₁ᵀ x): the part of x (whitened coordinates) the contacts leave free."""
        q1 = self._qr[0]
        return x - q1 @ (q1.T @ x) if self.num_rows else x.copy()

    @cached_property
    def _projected(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(Ĵ_⊥, ĥ_⊥, Q₁ᵀĥ, [Ĵ_⊥, ĥ_⊥]) with Ĵ_⊥ = P_⊥ Ĵ = Q_⊥ C and ĥ_⊥ = P_⊥ ĥ = Q_⊥ r (C7);
        the first two are views of the last (nv × (m + 1))."""
        h_hat = self._whitened[0]
        j_hat = self.terms._c_full
        q1 = self._qr[0]
        x = np.empty((j_hat.shape[0], j_hat.shape[1] + 1), order="F")
        x[:, :-1] = j_hat
        x[:, -1] = h_hat
        if not self.num_rows:
            return x[:, :-1], x[:, -1], np.zeros(0), x
        top = q1.T @ x
        perp = x - q1 @ top
        return perp[:, :-1], perp[:, -1], top[:, -1], perp

    @cached_property
    def _s_top(self) -> np.ndarray:
        """T = Q₁ᵀ Ŝ, n_c × k (= (L_M⁻ᵀ Q₁,a)ᵀ with the passive coordinates first)."""
        if not self.num_rows:
            return np.zeros((0, self.robot.num_actuated))
        q1 = self._qr[0]
        if self._fast:
            lm = self.terms.actuated_inertia_cholesky
            return linalg.tri_solve(lm, q1[self._nb :], lower=True, trans=True).T
        return q1.T @ self._s_hat

    # ---------------------------------------------------------------- contact forces (C3, C8)
    @cached_property
    def contact_inertia(self) -> np.ndarray:
        """Λ_c = (J_c A⁻¹ J_cᵀ)⁻¹ = R₁⁻¹ R₁⁻ᵀ, n_c × n_c (kg, kg·m, kg·m²)."""
        r1 = self._qr[1]
        ri = linalg.tri_solve(r1, np.eye(self.num_rows), lower=False) if self.num_rows else r1
        lam = ri @ ri.T
        return 0.5 * (lam + lam.T)

    @cached_property
    def contact_force_map(self) -> np.ndarray:
        """K = Λ_c J_c A⁻¹ Sᵀ = R₁⁻¹ Q₁ᵀ Ŝ, n_c × k: λ(Γ) = λ₀ − K Γ (C3)."""
        compiled = self.__dict__.get("_cfused")
        if compiled is not None:
            return compiled.contact_force_map()
        if not self.num_rows:
            return np.zeros((0, self.robot.num_actuated))
        return linalg.tri_solve(self._qr[1], self._s_top, lower=False)

    @cached_property
    def contact_force_bias(self) -> np.ndarray:
        """λ₀ = Λ_c (J_c A⁻¹ h − J̇_c v) = R₁⁻¹ (Q₁ᵀ ĥ − R₁⁻ᵀ J̇_c v), n_c (N, N·m): the contact
        force at zero actuated torque (C3)."""
        if not self.num_rows:
            return np.zeros(0)
        r1 = self._qr[1]
        rhs = self._projected[2] - self._drift_hat
        return linalg.tri_solve(r1, rhs, lower=False)

    @cached_property
    def _drift_hat(self) -> np.ndarray:
        """R₁⁻ᵀ J̇_c v (n_c)."""
        if not self.num_rows:
            return np.zeros(0)
        return linalg.tri_solve(self._qr[1], self.contact_drift, lower=False, trans=True)

    def contact_forces(self, tau) -> np.ndarray:
        """λ(Γ) = λ₀ − K Γ (C3): stacked contact forces (N, N·m; contact frames) for torques Γ (k)."""
        tau = np.asarray(tau, dtype=float)
        compiled = self.__dict__.get("_cfused")
        if compiled is not None and "contact_force_map" not in self.__dict__ and tau.shape == (compiled.k,):
            return compiled.contact_forces(np.ascontiguousarray(tau))
        return self.contact_force_bias - self.contact_force_map @ tau

    def _s_times(self, tau: np.ndarray) -> np.ndarray:
        """Ŝ Γ (nv): [0; L_M⁻¹ Γ] with the passive coordinates first."""
        if not self._fast:
            return self._s_hat @ tau
        out = np.zeros(self.robot.nv)
        out[self._nb :] = linalg.tri_solve(self.terms.actuated_inertia_cholesky, tau, lower=True)
        return out

    def acceleration(self, tau) -> np.ndarray:
        """q̈ (nv) of the constrained dynamics (C4, computed as C9) for actuated torques Γ (k)."""
        tau = np.asarray(tau, dtype=float)
        lt_qdd = self._perp(self._s_times(tau) - self._whitened[0])
        if self.num_rows:
            lt_qdd -= self._qr[0] @ self._drift_hat
        return linalg.tri_solve(self.terms.cholesky, lt_qdd, lower=True, trans=True)

    @cached_property
    def constrained_inverse_inertia(self) -> np.ndarray:
        """A_c⁻¹ = A⁻¹ − A⁻¹ J_cᵀ Λ_c J_c A⁻¹ = L⁻ᵀ Q_⊥ Q_⊥ᵀ L⁻¹, nv × nv, PSD (C5, C7)."""
        q_perp = self._q_perp
        half = linalg.tri_solve(self.terms.cholesky, q_perp, lower=True, trans=True)
        out = half @ half.T
        return 0.5 * (out + out.T)

    def constrained_inverse_inertia_times(self, x) -> np.ndarray:
        """A_c⁻¹ x = L⁻ᵀ P_⊥ L⁻¹ x (nv, or nv × n) without forming the nv × nv A_c⁻¹: two
        triangular solves and the projector P_⊥ = I − Q₁ Q₁ᵀ."""
        x = np.asarray(x, dtype=float)
        chol = self.terms.cholesky
        return linalg.tri_solve(
            chol, self._perp(linalg.tri_solve(chol, x, lower=True)), lower=True, trans=True
        )

    # ---------------------------------------------------------------- the actuation under contacts (C7, C10)
    @cached_property
    def constrained_actuation(self) -> np.ndarray:
        """B = Q_⊥ᵀ L⁻¹ Sᵀ, (nv − n_c) × k: Φ_c = S A_c⁻¹ Sᵀ = Bᵀ B (built on demand)."""
        q_perp = self._q_perp
        if self._fast:
            lm = self.terms.actuated_inertia_cholesky
            return linalg.tri_solve(lm, q_perp[self._nb :], lower=True, trans=True).T
        return q_perp.T @ self._s_hat

    @cached_property
    def constrained_actuated_inverse_inertia(self) -> np.ndarray:
        """Φ_c = S A_c⁻¹ Sᵀ = Bᵀ B = Φ − Tᵀ T (T = Q₁ᵀ Ŝ), k × k, PSD: Γᵀ Φ_c Γ is the acceleration
        energy q̈ᵀ A q̈ of the torques under the contacts; Φ − Φ_c = Kᵀ Λ_c⁻¹ K is the part of the
        free-floating Γᵀ Φ Γ that goes into the contact forces."""
        t = self._s_top
        out = self.terms.actuated_inverse_inertia - t.T @ t
        return 0.5 * (out + out.T)


def upper_triangle(a: np.ndarray, n: int) -> np.ndarray:
    """The upper triangle of a[:n, :n] (a cached 0/1 mask: np.triu builds its mask every call)."""
    mask = _TRIU.get(n)
    if mask is None:
        mask = _TRIU[n] = np.triu(np.ones((n, n)))
    return a[:n, :n] * mask


_TRIU: dict[int, np.ndarray] = {}

_ZEROS: dict[int, np.ndarray] = {}
"""Zero accelerations of each size (read-only use: the kinematics at q̈ = 0)."""
_LOCAL = pin.LOCAL
