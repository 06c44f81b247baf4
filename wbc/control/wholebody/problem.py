"""The whole-body problem at one state, in the actuated torques Γ_a alone.

Rigid-body dynamics with optional rigid contacts (:mod:`wbc.model.contacts` for the conventions)::

    A q̈ + h(q, v) = Sᵀ Γ_a + J_cᵀ λ,      J_c q̈ + J̇_c v = 0

are solved for (q̈, λ) as affine functions of the torques — the contact forces are eliminated
exactly, as in :mod:`wbc.dynamics.contact_terms` (C3–C4) — with Y = A⁻¹ J_cᵀ and
Λ_c = (J_c Y)⁻¹::

    λ(Γ) = K Γ + λ₀,    K = −Λ_c J_c A⁻¹ Sᵀ,    λ₀ = Λ_c (J_c A⁻¹ h − J̇_c v)
    q̈(Γ) = Q Γ + q̈₀,   Q = A⁻¹ Sᵀ + Y K,        q̈₀ = −A⁻¹ h + Y λ₀

(no contact: K, λ₀ empty, Q = A⁻¹ Sᵀ, q̈₀ = −A⁻¹ h). The inverse inertia the task forces see is
A_c⁻¹ = A⁻¹ − Y Λ_c Yᵀ (A⁻¹ without contacts), so that Q = A_c⁻¹ Sᵀ.

Every task and constraint is then affine in Γ (k variables), and each priority level is a
least-squares problem ‖R Γ − b‖² (rows of :func:`task_residual`) under linear inequalities:

* a motion task: R = √w J Q, b = √w (ẍ_d − J q̈₀ − J̇ v);
* a force task: with Λ⁻¹ = J A_c⁻¹ Jᵀ = U diag(σ²) Uᵀ and W = diag(1/σ) Uᵀ, the error
  ‖Λ ẍ − F‖²_{Λ⁻¹} = ‖W (ẍ − Λ⁻¹ F)‖², ẍ = J Q Γ (+ J q̈₀ + J̇ v when compensated): the ``qp``
  controller's primary term (where J A_c⁻¹ Jᵀ is singular, on the directions the robot can act on);
* the last level (:func:`posture_residual`): the acceleration energy ‖q̈ − A⁻¹ Sᵀ Γ₀‖²_A (Gauss's
  principle; uncompensated, q̈₀ is left out and it is ‖Γ − Γ₀‖²_Φ, the ``ideal`` mapping's
  null-space choice), plus an optional torque-rate cost in the same metric.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.linalg import cho_factor, cho_solve, solve_triangular

from wbc.dynamics.contact_terms import build_contact_terms
from wbc.exceptions import ModelError
from wbc.model.contacts import Contact
from wbc.model.robot import Robot
from wbc.model.task import Task

_LWA = pin.LOCAL_WORLD_ALIGNED


class WholeBodyState:
    """Dynamics at (q, v) with ``contacts`` held: the affine maps q̈(Γ), λ(Γ) and the kinematics the
    tasks read (frame Jacobians and drifts in ``LOCAL_WORLD_ALIGNED``, centre of mass).

    ``q`` and ``v`` are validated here.
    """

    def __init__(self, robot: Robot, q, v, contacts: tuple[Contact, ...] = ()):
        self.robot = robot
        self.q = q = robot.check_configuration(q)
        self.v = v = robot.check_velocity(v)
        self.contacts = contacts
        model, data = robot.model, robot.data
        a = pin.crba(model, data, q).copy()
        self.mass_matrix = a = np.triu(a) + np.triu(a, 1).T
        self.nonlinear = pin.nonLinearEffects(model, data, q, v).copy()
        try:
            self._chol = cho_factor(a, lower=True)
        except np.linalg.LinAlgError as exc:
            raise ModelError("the joint-space inertia matrix is not positive definite at this q") from exc
        sel = robot.selection
        ainv_st = cho_solve(self._chol, sel.T)
        ainv_h = cho_solve(self._chol, self.nonlinear)
        self.inverse_inertia = cho_solve(self._chol, np.eye(robot.nv))
        k = robot.num_actuated
        if contacts:
            ct = build_contact_terms(robot, q, Task(contacts[0].frame), contacts, v)  # validates
            jc, dc = ct.contact_jacobian.copy(), ct.contact_drift.copy()
            y = cho_solve(self._chol, jc.T)
            lam_c = np.linalg.inv(jc @ y)
            lam_c = 0.5 * (lam_c + lam_c.T)
            self.contact_force_map = -lam_c @ (jc @ ainv_st)
            self.contact_force_bias = lam_c @ (jc @ ainv_h - dc)
            self.acc_map = ainv_st + y @ self.contact_force_map
            self.acc_bias = -ainv_h + y @ self.contact_force_bias
            self.inverse_inertia = self.inverse_inertia - y @ lam_c @ y.T
        else:
            self.contact_force_map = np.zeros((0, k))
            self.contact_force_bias = np.zeros(0)
            self.acc_map = ainv_st
            self.acc_bias = -ainv_h
        # kinematics: frame Jacobians, placements and drifts (J̇ v at q̈ = 0)
        pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        self._frames: dict[str, tuple[np.ndarray, np.ndarray, pin.SE3, np.ndarray]] = {}
        self._com = None

    # ---------------------------------------------------------------- kinematics for the tasks
    def _frame(self, frame: str):
        hit = self._frames.get(frame)
        if hit is None:
            robot = self.robot
            model, data = robot.model, robot.data
            fid = robot.frame_id(frame)
            J = pin.getFrameJacobian(model, data, fid, _LWA).reshape(6, model.nv).copy()
            drift = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector.copy()
            vel = pin.getFrameVelocity(model, data, fid, _LWA).vector.copy()
            hit = self._frames[frame] = (J, drift, data.oMf[fid].copy(), vel)
        return hit

    def frame_rows(self, frame: str, rows) -> tuple[np.ndarray, np.ndarray]:
        """(J, J̇ v) of ``frame`` on ``rows`` of [linear; angular] (LOCAL_WORLD_ALIGNED)."""
        J, drift, _, _ = self._frame(frame)
        rows = list(rows)
        return J[rows], drift[rows]

    def placement(self, frame: str) -> pin.SE3:
        """World placement of ``frame``."""
        return self._frame(frame)[2]

    def frame_velocity(self, frame: str) -> np.ndarray:
        """[linear; angular] velocity of ``frame`` (LOCAL_WORLD_ALIGNED; m/s, rad/s)."""
        return self._frame(frame)[3]

    def com_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(J_com, J̇_com v, c, ċ): the CoM Jacobian (3 × nv), its drift (m/s²), position, velocity."""
        if self._com is None:
            model, data = self.robot.model, self.robot.data
            pin.centerOfMass(model, data, self.q, self.v, np.zeros(model.nv))
            c, cd, drift = data.com[0].copy(), data.vcom[0].copy(), data.acom[0].copy()
            J = pin.jacobianCenterOfMass(model, data, self.q).copy()
            self._com = (J, drift, c, cd)
        return self._com

    # ---------------------------------------------------------------- what the torques do
    def acceleration(self, tau: np.ndarray) -> np.ndarray:
        """q̈ = Q Γ + q̈₀ (nv)."""
        return self.acc_map @ tau + self.acc_bias

    def contact_forces(self, tau: np.ndarray) -> np.ndarray:
        """λ = K Γ + λ₀ (n_c; the environment on the robot, contact frames)."""
        return self.contact_force_map @ tau + self.contact_force_bias

    def cholesky_factor(self) -> np.ndarray:
        """Lower L with A = L Lᵀ."""
        return np.tril(self._chol[0])


@dataclass
class Level:
    """One priority level: minimise ‖R Γ − b‖² (rows of all its tasks, weighted)."""

    matrix: np.ndarray
    vector: np.ndarray
    names: list[str] = field(default_factory=list)


def task_residual(state: WholeBodyState, rows, compensate: bool) -> tuple[np.ndarray, np.ndarray]:
    """(R, b) of one task (see the module docstring): its weighted error is ‖R Γ − b‖²."""
    J, drift = rows.jacobian, rows.drift
    jq = J @ state.acc_map
    w = np.sqrt(rows.weight)
    bias = J @ state.acc_bias + drift
    if rows.kind == "motion":
        return w * jq, w * (rows.target - bias)
    w_rows, s = _metric_rows(J @ state.inverse_inertia @ J.T)
    b = s * s * (w_rows @ rows.target) - (w_rows @ bias if compensate else 0.0)  # W Λ⁻¹ F = σ Uᵀ F
    return w * (w_rows @ jq), w * b


def _metric_rows(lam_inv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(W, σ) with Λ⁻¹ = U diag(σ²) Uᵀ and W = diag(1/σ) Uᵀ on the eigenvalues above 1e-12 of the
    largest, so that ‖W (ẍ − Λ⁻¹ F)‖ = ‖W ẍ − σ Uᵀ F‖ is the error ‖ẍ − Λ⁻¹ F‖_Λ (Λ = (Λ⁻¹)⁺
    where J A⁻¹ Jᵀ is singular: the task keeps the directions the robot can act on)."""
    lam_inv = 0.5 * (lam_inv + lam_inv.T)
    ev, u = np.linalg.eigh(lam_inv)
    keep = ev > 1e-12 * max(float(ev.max(initial=0.0)), 1e-300)
    sig = np.sqrt(ev[keep])
    return (u[:, keep] / sig).T, sig


def posture_residual(
    state: WholeBodyState,
    tau0: np.ndarray,
    compensate: bool,
    tau_prev: np.ndarray | None = None,
    rate_weight: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(R, b) of the last level: ‖Lᵀ (Q (Γ − Γ₀) + c q̈₀)‖² (c = 1 when compensated) — the
    acceleration energy of the deviation from the posture torque's motion — plus
    ``rate_weight`` · ‖L⁻¹ Sᵀ (Γ − Γ_prev)‖² (the torque change, in the free-floating Φ metric)."""
    lt = state.cholesky_factor().T
    r = lt @ state.acc_map
    b = r @ tau0 - (lt @ state.acc_bias if compensate else 0.0)
    if tau_prev is not None and rate_weight > 0:
        w = np.sqrt(rate_weight)
        lfac = state.cholesky_factor()
        rr = w * solve_triangular(lfac, state.robot.selection.T, lower=True)
        r = np.vstack([r, rr])
        b = np.concatenate([b, rr @ tau_prev])
    return r, b


def torque_norm_residual(state: WholeBodyState) -> tuple[np.ndarray, np.ndarray]:
    """(R, 0) with ‖R Γ‖² = Γᵀ Φ Γ (free-floating Φ = S A⁻¹ Sᵀ): picks, among torques that leave
    every level and the motion unchanged (internal forces between contacts), the smallest."""
    r = solve_triangular(state.cholesky_factor(), state.robot.selection.T, lower=True)
    return r, np.zeros(r.shape[0])
