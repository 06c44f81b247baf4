"""Velocity and gravity terms seen by a task: the drift J̇ v and the compensation of Eq. 20.

With A q̈ + h(q, v) = Sᵀ Γ_a (h: Coriolis, centrifugal and gravity) the task acceleration is
ẍ = J q̈ + J̇ v, so the force the task frame feels, Λ ẍ, is

    Λ ẍ = X Γ_a − Λ J A⁻¹ h + Λ J̇ v                                              (the paper's Eq. 20, μ + p)

and asking for Λ ẍ = F means producing X Γ_a = F + Λ (J A⁻¹ h − J̇ v): the paper's mapping with a
shifted force (:func:`compensation`). The null-space (posture) part is compensated too: among the
torques that give the task, the mapping picks the one closest to Γ₀ in the acceleration-energy
metric; compensated, it picks the one whose actual acceleration is closest to A⁻¹ Sᵀ Γ₀, i.e.
minimises ‖A⁻¹ (Sᵀ (Γ − Γ₀) − h)‖²_A = ‖Γ − Γ₀ − M u_a‖²_Φ + const with u = A⁻¹ h and
M = Φ⁻¹: the paper's mapping with Γ₀ shifted by M u_a (the torques that cancel the drift of the
actuated accelerations; for a fixed base M u_a = h, plain gravity and Coriolis compensation).

J̇ v is Pinocchio's classical frame acceleration at q̈ = 0 in ``LOCAL_WORLD_ALIGNED`` (the derivative
of J v for the rows of :class:`~wbc.model.task.Task`: world-axis linear acceleration of the frame
origin, angular acceleration).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from wbc.dynamics.task_terms import TaskTerms
from wbc.model.robot import Robot
from wbc.model.task import Task
from wbc.model.task_stack import TaskStack, as_task

_LWA = pin.LOCAL_WORLD_ALIGNED


def task_drift(robot: Robot, q: np.ndarray, v: np.ndarray, task: Task | TaskStack | list[Task]) -> np.ndarray:
    """J̇ v (m; m/s² and rad/s²): the task acceleration at q̈ = 0, stacked in task order.

    ``q`` and ``v`` are taken as validated (nq, nv).
    """
    task = as_task(task)
    model, data = robot.model, robot.data
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
    tasks = task.tasks if isinstance(task, TaskStack) else (task,)
    out = []
    for t in tasks:
        fid = robot.frame_id(t.frame)
        a = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector
        out.append(a[list(t.rows)])
    return np.concatenate(out)


def compensation(terms: TaskTerms, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ΔF, ΔΓ₀): the shifts of the force and of the posture torque that compensate h and J̇ v.

    ΔF = Λ (J A⁻¹ h − J̇ v) (m; N or N·m) and ΔΓ₀ = M (A⁻¹ h)_a (k; N or N·m), h = h(q, v) with
    the robot's gravity (see the module docstring). ``ideal(F + ΔF, Γ₀ + ΔΓ₀)`` then gives
    Λ (J q̈ + J̇ v) = F for the actual q̈ of the forward dynamics at (q, v).

    Raises:
        RankDeficientError: Λ does not exist (J A⁻¹ Jᵀ singular).
    """
    robot, q = terms.robot, terms.q
    h = pin.nonLinearEffects(robot.model, robot.data, q, v).copy()
    u = terms.solve_mass(h)  # A⁻¹ h
    drift = task_drift(robot, q, v, terms.task)
    dforce = terms.task_inertia @ (terms.jacobian @ u - drift)
    dtau0 = terms.inertia_times(np.ascontiguousarray(u[robot._index_a]))
    return dforce, dtau0
