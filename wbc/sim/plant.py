"""The robot of a scenario and the free plant: Pinocchio forward dynamics (ABA) with τ = Sᵀ Γ_a.

The plant integrates the full robot with a fixed step (RK4, with Runge–Kutta–Munthe-Kaas on the free
flyer, or semi-implicit Euler) under a zero-order hold of the torques; zero torque on passive joints.
It does not stop a joint at its URDF limits; it counts the joints outside them
(:meth:`Plant.limit_violations`, :mod:`wbc.sim.joint_limits`), which every run records.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from wbc._native import _fused
from wbc.exceptions import ModelError, ScenarioError, UnknownJointError, UnknownRobotError
from wbc.model.catalog import ROBOTS, is_known_robot, robot_spec
from wbc.model.robot import Robot
from wbc.model.task import Task
from wbc.sim.joint_limits import JointLimitMonitor, LimitViolations
from wbc.sim.scenario import Scenario

# ---------------------------------------------------------------- building the robot


# ---------------------------------------------------------------- building the robot


def build_robot(scenario: Scenario) -> Robot:
    """Load the scenario's robot (shipped name, ``"example-robot-data:NAME"`` or URDF path) with
    its passive joints and limits."""
    if is_known_robot(scenario.robot):
        try:
            spec = robot_spec(scenario.robot)
        except (UnknownRobotError, ModelError) as exc:
            raise ScenarioError(f"robot: {exc}", path=scenario.source, key="robot") from None
        path = spec.urdf
        free_flyer = spec.free_flyer if scenario.free_flyer is None else scenario.free_flyer
        passive = spec.unactuated if scenario.passive is None else scenario.passive
    else:
        path = Path(scenario.robot)
        if not path.is_absolute() and scenario.source:
            path = Path(scenario.source).parent / path
        if not path.is_file():
            raise ScenarioError(
                f"robot {scenario.robot!r} is neither a shipped robot ({', '.join(ROBOTS)}), nor "
                '"example-robot-data:NAME", nor an existing URDF file',
                path=scenario.source,
                key="robot",
            )
        free_flyer = bool(scenario.free_flyer)
        passive = scenario.passive or ()
    robot = Robot.from_urdf(
        path,
        free_flyer=free_flyer,
        unactuated=passive,
        gravity=scenario.gravity,
        allow_invalid_inertia=scenario.allow_invalid_inertia,
    )
    if is_known_robot(scenario.robot):
        robot.name = scenario.robot
    if scenario.torque_limits is not None:
        if len(scenario.torque_limits) != robot.num_actuated:
            raise ScenarioError(
                f"limits.torque has {len(scenario.torque_limits)} values; the robot has "
                f"{robot.num_actuated} actuated joints {list(robot.actuated_joints)}",
                path=scenario.source,
                key="limits.torque",
            )
        robot.set_torque_limits(np.array(scenario.torque_limits))
    if scenario.torque_limit_scale != 1.0:
        robot.set_torque_limits(
            (
                robot.torque_lower * scenario.torque_limit_scale,
                robot.torque_upper * scenario.torque_limit_scale,
            )
        )
    return robot


def scenario_task(scenario: Scenario) -> Task:
    """The task of the scenario, defaulting to the robot's catalog task."""
    spec = robot_spec(scenario.robot) if is_known_robot(scenario.robot) else None
    frame = scenario.frame or (spec.end_effector if spec else None)
    if frame is None:
        raise ScenarioError(
            "task.frame is required for a robot given as a URDF path or without a default end effector",
            path=scenario.source,
            key="task.frame",
        )
    axes = scenario.axes or (spec.task_axes if spec else "linear")
    return Task(frame, axes)


def initial_state(robot: Robot, scenario: Scenario, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Initial (q, v): neutral, then the scenario's joints, base pose, and seeded perturbation."""
    model = robot.model
    if scenario.initial_q is not None:
        q = robot.check_configuration(np.array(scenario.initial_q))
    else:
        q = robot.neutral()
        if robot.has_free_flyer:
            q[0:3] = scenario.base_position
            q[3:7] = scenario.base_orientation_xyzw
        for name, value in scenario.initial_joints.items():
            if not model.existJointName(name) or model.nqs[model.getJointId(name)] != 1:
                valid = [model.names[j] for j in range(1, model.njoints) if model.nqs[j] == 1]
                raise UnknownJointError(name, valid, f"in [initial] joints of {scenario.source}")
            q[model.idx_qs[model.getJointId(name)]] = value
    if scenario.perturbation > 0:
        rng = np.random.default_rng(seed)
        dq = np.zeros(robot.nv)
        dq[robot.actuated_dofs] = rng.normal(scale=scenario.perturbation, size=robot.num_actuated)
        q = pin.integrate(model, q, dq)
    v = np.zeros(robot.nv) if scenario.initial_v is None else np.array(scenario.initial_v)
    v = robot.check_velocity(v)
    return q, v


# ---------------------------------------------------------------- plant


_DEXPINV = getattr(_fused, "dexpinv", None)
"""The compiled :meth:`Plant._dexpinv`, or None (no compiled core, or one built before it)."""
_RK4_STAGE = getattr(_fused, "rk4_stage", None) if _DEXPINV is not None else None
_RK4_COMBINE = getattr(_fused, "rk4_combine", None) if _RK4_STAGE is not None else None
if _RK4_COMBINE is None:
    _RK4_STAGE = None


class Plant:
    """Forward dynamics (ABA) with τ = Sᵀ Γ_a, fixed step, zero-order hold of the torques.

    ``rk4`` is the Runge–Kutta–Munthe-Kaas method of order 4: a free-flyer configuration lives on
    SE(3) and Pinocchio integrates body velocities on the right, q ⊕ Θ = q · exp(Θ), so the stage
    increments are corrected by the inverse differential of the exponential,
    Θ̇ = ξ + ½ [Θ, ξ] + 1/12 [Θ, [Θ, ξ]] (the Lie bracket is the spatial cross product of motions).
    Joints whose configuration is Euclidean need no correction. Linear and angular momentum of a
    free-floating robot stay conserved to ~1e-11 relative over 10 s at dt = 1 ms (tested);
    ``semi_implicit_euler`` is cheaper (one ABA per step) and first order.
    """

    def __init__(self, robot: Robot, dt: float, integrator: str = "rk4"):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.dt = float(dt)
        self.integrator = integrator
        self._lie = [
            robot.model.idx_vs[j]
            for j in range(1, robot.model.njoints)
            if robot.model.joints[j].shortname() == "JointModelFreeFlyer"
        ]
        self.joint_limits = JointLimitMonitor(robot.model)

    def limit_violations(self, q: np.ndarray, v: np.ndarray) -> LimitViolations:
        """The joints of the state (q, v) outside their URDF position and velocity limits
        (:class:`wbc.sim.joint_limits.JointLimitMonitor`)."""
        return self.joint_limits.check(q, v)

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ = ABA(q, v, τ)."""
        return pin.aba(self.model, self.data, q, v, tau)

    def _dexpinv(self, theta: np.ndarray, xi: np.ndarray) -> np.ndarray:
        """ξ + ½ [Θ, ξ] + 1/12 [Θ, [Θ, ξ]] on the free-flyer blocks, ξ elsewhere (a new array)."""
        if _DEXPINV is not None:  # the same operations in compiled code
            return _DEXPINV(theta, xi, self._lie)
        out = xi.copy()
        for i in self._lie:
            mv0, mv1, mv2, mw0, mw1, mw2 = theta[i : i + 6].tolist()
            nv0, nv1, nv2, nw0, nw1, nw2 = xi[i : i + 6].tolist()
            # a = [Θ, ξ], b = [Θ, a] (spatial cross product of motions [v; ω]), in plain floats
            a0 = mw1 * nv2 - mw2 * nv1 + mv1 * nw2 - mv2 * nw1
            a1 = mw2 * nv0 - mw0 * nv2 + mv2 * nw0 - mv0 * nw2
            a2 = mw0 * nv1 - mw1 * nv0 + mv0 * nw1 - mv1 * nw0
            a3 = mw1 * nw2 - mw2 * nw1
            a4 = mw2 * nw0 - mw0 * nw2
            a5 = mw0 * nw1 - mw1 * nw0
            out[i : i + 6] = (
                nv0 + 0.5 * a0 + (mw1 * a2 - mw2 * a1 + mv1 * a5 - mv2 * a4) / 12.0,
                nv1 + 0.5 * a1 + (mw2 * a0 - mw0 * a2 + mv2 * a3 - mv0 * a5) / 12.0,
                nv2 + 0.5 * a2 + (mw0 * a1 - mw1 * a0 + mv0 * a4 - mv1 * a3) / 12.0,
                nw0 + 0.5 * a3 + (mw1 * a5 - mw2 * a4) / 12.0,
                nw1 + 0.5 * a4 + (mw2 * a3 - mw0 * a5) / 12.0,
                nw2 + 0.5 * a5 + (mw0 * a4 - mw1 * a3) / 12.0,
            )
        return out

    def step(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance (q, v) by dt under the full joint torque ``tau`` (nv, zero on passive joints)."""
        dt, model, acc = self.dt, self.model, self.acceleration
        integrate = pin.integrate
        if self.integrator == "semi_implicit_euler":
            v1 = v + dt * acc(q, v, tau)
            return integrate(model, q, v1 * dt), v1
        h = 0.5 * dt
        a1 = acc(q, v, tau)
        th2 = h * v
        v2 = h * a1
        v2 += v
        a2 = acc(integrate(model, q, th2), v2, tau)
        if self._lie and _RK4_STAGE is not None:  # the same operations in compiled code
            f2, th3, v3 = _RK4_STAGE(th2, v2, a2, v, h, self._lie)
            a3 = acc(integrate(model, q, th3), v3, tau)
            f3, th4, v4 = _RK4_STAGE(th3, v3, a3, v, dt, self._lie)
            a4 = acc(integrate(model, q, th4), v4, tau)
            f4 = _DEXPINV(th4, v4, self._lie)
            s, v_next = _RK4_COMBINE(v, f2, f3, f4, a1, a2, a3, a4, dt / 6.0)
            return integrate(model, q, s), v_next
        if self._lie:
            f2 = self._dexpinv(th2, v2)
            th3 = h * f2
            v3 = h * a2
            v3 += v
            a3 = acc(integrate(model, q, th3), v3, tau)
            f3 = self._dexpinv(th3, v3)
            th4 = dt * f3
            v4 = dt * a3
            v4 += v
            a4 = acc(integrate(model, q, th4), v4, tau)
            f4 = self._dexpinv(th4, v4)
        else:
            f2 = v2
            v3 = h * a2
            v3 += v
            a3 = acc(integrate(model, q, h * v2), v3, tau)
            f3 = v3
            v4 = dt * a3
            v4 += v
            a4 = acc(integrate(model, q, dt * v3), v4, tau)
            f4 = v4
        # q ⊕ dt/6 (v + 2 f2 + 2 f3 + f4), v + dt/6 (a1 + 2 a2 + 2 a3 + a4)
        s = f2 + f3
        s *= 2.0
        s += v
        s += f4
        s *= dt / 6.0
        q_next = integrate(model, q, s)
        v_next = a2 + a3  # (the accelerations are not modified: a subclass may keep them)
        v_next *= 2.0
        v_next += a1
        v_next += a4
        v_next *= dt / 6.0
        v_next += v
        return q_next, v_next

    def momentum(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Centroidal momentum [linear (kg·m/s); angular about the CoM (kg·m²/s)], world axes."""
        h = pin.computeCentroidalMomentum(self.model, self.data, q, v)
        return np.concatenate([h.linear, h.angular])

    def kinetic_energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """Kinetic energy, J."""
        return float(pin.computeKineticEnergy(self.model, self.data, q, v))

    def momentum_and_energy(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, float]:
        """(:meth:`momentum`, :meth:`kinetic_energy`) with one forward kinematics pass."""
        model, data = self.model, self.data
        h = pin.computeCentroidalMomentum(model, data, q, v).vector.copy()
        return h, float(pin.computeKineticEnergy(model, data))  # reads data.v of that pass
