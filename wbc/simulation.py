"""Closed-loop simulation: plant, reference, the three controllers, metrics, recording.

The plant is Pinocchio's forward dynamics (ABA) of the full robot with τ = Sᵀ Γ_a (zero on passive
joints), integrated with a fixed step (RK4 or semi-implicit Euler) under a zero-order hold of the
torques. Every step, every controller of the scenario is evaluated on the same state ("what each
would have commanded") and one of them, the *driver*, drives the plant.

With ``[[contacts]]`` the plant is :class:`wbc.contact_plant.ContactPlant` (Pinocchio's constrained
dynamics, rigid contacts anchored where the contact frames are at the start, Baumgarte
stabilisation), the controllers are the contact-aware ones of :mod:`wbc.contact_controllers`, and
the run records the simulator's contact forces and those each controller's torques would cause.
"""

from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from .catalog import ROBOTS, robot_spec
from .controllers import Command, make_controller
from .exceptions import ModelError, ScenarioError, UnknownJointError, WbcError
from .robot import Robot
from .scenario import Scenario
from .task import Task
from .terms import TaskTerms, compute_terms

# ---------------------------------------------------------------- building the robot


def build_robot(scenario: Scenario) -> Robot:
    """Load the scenario's robot (shipped name or URDF path) with its passive joints and limits."""
    if scenario.robot in ROBOTS:
        spec = robot_spec(scenario.robot)
        path = spec.urdf
        free_flyer = spec.free_flyer if scenario.free_flyer is None else scenario.free_flyer
        passive = spec.unactuated if scenario.passive is None else scenario.passive
    else:
        path = Path(scenario.robot)
        if not path.is_absolute() and scenario.source:
            path = Path(scenario.source).parent / path
        if not path.is_file():
            raise ScenarioError(
                f"robot {scenario.robot!r} is neither a shipped robot ({', '.join(ROBOTS)}) nor "
                "an existing URDF file", path=scenario.source, key="robot")
        free_flyer = bool(scenario.free_flyer)
        passive = scenario.passive or ()
    robot = Robot.from_urdf(path, free_flyer=free_flyer, unactuated=passive, gravity=scenario.gravity)
    if scenario.torque_limits is not None:
        if len(scenario.torque_limits) != robot.num_actuated:
            raise ScenarioError(
                f"limits.torque has {len(scenario.torque_limits)} values; the robot has "
                f"{robot.num_actuated} actuated joints {list(robot.actuated_joints)}",
                path=scenario.source, key="limits.torque")
        robot.set_torque_limits(np.array(scenario.torque_limits))
    if scenario.torque_limit_scale != 1.0:
        robot.set_torque_limits((robot.torque_lower * scenario.torque_limit_scale,
                                 robot.torque_upper * scenario.torque_limit_scale))
    return robot


def scenario_task(scenario: Scenario) -> Task:
    """The task of the scenario, defaulting to the robot's catalog task."""
    spec = robot_spec(scenario.robot) if scenario.robot in ROBOTS else None
    frame = scenario.frame or (spec.end_effector if spec else None)
    if frame is None:
        raise ScenarioError("task.frame is required for a robot given as a URDF path",
                            path=scenario.source, key="task.frame")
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
        self._lie = [robot.model.idx_vs[j] for j in range(1, robot.model.njoints)
                     if robot.model.joints[j].shortname() == "JointModelFreeFlyer"]

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ = ABA(q, v, τ)."""
        return pin.aba(self.model, self.data, q, v, tau)

    def _dexpinv(self, theta: np.ndarray, xi: np.ndarray) -> np.ndarray:
        """ξ + ½ [Θ, ξ] + 1/12 [Θ, [Θ, ξ]] on the free-flyer blocks, ξ elsewhere (a new array)."""
        out = xi.copy()
        for i in self._lie:
            mv0, mv1, mv2, mw0, mw1, mw2 = theta[i:i + 6].tolist()
            nv0, nv1, nv2, nw0, nw1, nw2 = xi[i:i + 6].tolist()
            # a = [Θ, ξ], b = [Θ, a] (spatial cross product of motions [v; ω]), in plain floats
            a0 = mw1 * nv2 - mw2 * nv1 + mv1 * nw2 - mv2 * nw1
            a1 = mw2 * nv0 - mw0 * nv2 + mv2 * nw0 - mv0 * nw2
            a2 = mw0 * nv1 - mw1 * nv0 + mv0 * nw1 - mv1 * nw0
            a3 = mw1 * nw2 - mw2 * nw1
            a4 = mw2 * nw0 - mw0 * nw2
            a5 = mw0 * nw1 - mw1 * nw0
            out[i:i + 6] = (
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


# ---------------------------------------------------------------- reference


class Reference:
    """Desired end-effector force F_desired(t, x, ẋ) for the scenario's target.

    Point (paper's Section 6): F = Kp (x_t − x) − Kd ẋ; circle: F = Kp (x_t − x) + Kd (ẋ_t − ẋ);
    force: F = force + amplitude sin(2π t / period). Task rows 0–2 use the frame position, rows 3–5
    the orientation error log₃(R_t Rᵀ) (world axes); the target orientation is the initial one.
    """

    def __init__(self, scenario: Scenario, task: Task, p0: np.ndarray, r0: np.ndarray):
        self.target = scenario.target
        self.rows = np.array(task.rows)
        self.lin = self.rows[self.rows < 3]
        self.ang = self.rows[self.rows >= 3] - 3
        m = task.dim
        self.kp = np.broadcast_to(np.asarray(scenario.kp, dtype=float), (m,)).copy() \
            if np.size(scenario.kp) in (1, m) else None
        self.kd = np.broadcast_to(np.asarray(scenario.kd, dtype=float), (m,)).copy() \
            if np.size(scenario.kd) in (1, m) else None
        if self.kp is None or self.kd is None:
            raise ScenarioError(f"gains.kp and gains.kd must be a number or {m} numbers (one per task row)",
                                path=scenario.source, key="gains")
        self.r0 = r0
        t = self.target
        if t.type == "force":
            force = np.asarray(t.force)
            amp = np.asarray(t.amplitude) if t.amplitude else np.zeros(m)
            if force.shape != (m,) or amp.shape != (m,):
                raise ScenarioError(
                    f"target.force and target.amplitude need {m} values (task rows {task.rows})",
                    path=scenario.source, key="target.force")
            self.force, self.amp = force, amp
        self.center = (np.asarray(t.position) if t.position is not None else p0 + np.asarray(t.offset))
        if t.type == "circle":
            n = np.asarray(t.normal, dtype=float)
            n /= np.linalg.norm(n)
            a = np.cross(n, [1.0, 0, 0]) if abs(n[0]) < 0.9 else np.cross(n, [0, 1.0, 0])
            a /= np.linalg.norm(a)
            self.u, self.w = a, np.cross(n, a)
            # start on the circle at the initial position's side: centre = p0 + offset, phase 0 at u
        self.p0 = p0
        self.is_force = t.type == "force"
        # a position task on x, y, z (rows 0-2 in order): F = Kp (x_t - x) + Kd (v_t - xdot)
        self._xyz = self.rows.tolist() == [0, 1, 2]
        self._zero3 = np.zeros(3)

    def position(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Target position (m) and velocity (m/s) at time t."""
        tg = self.target
        if tg.type == "circle":
            w = 2 * math.pi / tg.period
            c, s = math.cos(w * t), math.sin(w * t)
            pos = self.center + tg.radius * (c * self.u + s * self.w)
            vel = tg.radius * w * (-s * self.u + c * self.w)
            return pos, vel
        if tg.type == "point":
            return self.center, self._zero3
        return self.p0, self._zero3

    def force_desired(self, t: float, p: np.ndarray, rot: np.ndarray, xdot: np.ndarray) -> np.ndarray:
        """F_desired (m; N or N·m) at time t, frame position p, rotation rot, task velocity ẋ."""
        if self.is_force:
            tg = self.target
            return self.force + self.amp * math.sin(2 * math.pi * t / tg.period)
        pt, vt = self.position(t)
        if self._xyz:
            f = pt - p
            f *= self.kp
            if vt is self._zero3:
                return f - self.kd * xdot
            return f + self.kd * (vt - xdot)
        err = np.empty(self.rows.size)
        verr = -xdot.copy()
        nl = self.lin.size
        err[:nl] = (pt - p)[self.lin]
        verr[:nl] += vt[self.lin]
        if self.ang.size:
            err[nl:] = pin.log3(self.r0 @ rot.T)[self.ang]
        return self.kp * err + self.kd * verr


# ---------------------------------------------------------------- metrics


@dataclass
class RunMetrics:
    """Summary of one closed-loop run (driven by ``driver``).

    Attributes:
        final_error: tracking error at the end, m (NaN for force targets).
        rms_error: RMS tracking error over the run, m.
        settling_time: first time after which the error stays below the tolerance, s (NaN: never).
        force_ratio_mean/min/max: ‖F‖/‖F_desired‖ of the driver's applied torques.
        angle_mean_deg/max_deg: angle between F and F_desired, degrees.
        limit_hit_steps: steps where the driver's torques reached a limit.
        qp_solve_median_us/p99_us: QP solve time (when the QP was evaluated), µs, from a
            log-spaced histogram (±6 %).
        qp_fallbacks: QP steps that fell back to scaled ideal torques.
        steps: steps simulated; wall_time: s; interrupted: stopped by Ctrl-C.
        contact_cone_violation_max: with contacts, the largest violation of the linearised
            friction cones / CoP limits by the simulator's contact forces, N (the rigid contacts
            of the simulator never slip or lift; a real contact would have where this is > 0).
        contact_violation_steps: steps where that violation exceeded 1e-3 N.
        contact_normal_force_min: smallest normal force of a unilateral contact, N (< 0: pulling).
        contact_drift_max: largest position drift of a contact frame from its anchor, m.
        base_height_change_max: largest |z − z₀| of the free-flyer base, m (contacts only).
        per_controller_cone_violation: largest cone violation that each controller's torques
            would have caused, N.
    """

    driver: str
    steps: int = 0
    final_error: float = float("nan")
    rms_error: float = float("nan")
    settling_time: float = float("nan")
    force_ratio_mean: float = float("nan")
    force_ratio_min: float = float("nan")
    force_ratio_max: float = float("nan")
    angle_mean_deg: float = float("nan")
    angle_max_deg: float = float("nan")
    limit_hit_steps: int = 0
    qp_solve_median_us: float = float("nan")
    qp_solve_p99_us: float = float("nan")
    qp_fallbacks: int = 0
    damped_steps: int = 0
    wall_time: float = 0.0
    interrupted: bool = False
    per_controller_force_ratio: dict[str, float] = field(default_factory=dict)
    contact_cone_violation_max: float = float("nan")
    contact_violation_steps: int = 0
    contact_normal_force_min: float = float("nan")
    contact_drift_max: float = float("nan")
    base_height_change_max: float = float("nan")
    per_controller_cone_violation: dict[str, float] = field(default_factory=dict)

    def as_strings(self) -> dict[str, str]:
        """Flat string dictionary (for MCAP metadata)."""
        out = {}
        for key, value in self.__dict__.items():
            if isinstance(value, dict):
                for k, v in value.items():
                    out[f"{key}.{k}"] = repr(float(v))
            else:
                out[key] = repr(value) if isinstance(value, float) else str(value)
        return out


class _Stream:
    """Running count, sum, sum of squares, min and max of a scalar series (constant memory)."""

    __slots__ = ("n", "total", "squares", "low", "high")

    def __init__(self) -> None:
        self.n, self.total, self.squares = 0, 0.0, 0.0
        self.low, self.high = math.inf, -math.inf

    def add(self, x: float) -> None:
        self.n += 1
        self.total += x
        self.squares += x * x
        if x < self.low:
            self.low = x
        if x > self.high:
            self.high = x

    def mean(self) -> float:
        return self.total / self.n if self.n else float("nan")

    def rms(self) -> float:
        return math.sqrt(self.squares / self.n) if self.n else float("nan")


class _LogHistogram:
    """Quantiles of positive durations in constant memory: 20 bins per decade, 1e-7 s to 10 s
    (each quantile within ±6 % of the exact value)."""

    def __init__(self) -> None:
        self.counts = [0] * (8 * 20 + 2)  # a list: one Python increment per sample
        self.n = 0

    def add(self, seconds: float) -> None:
        i = 0 if seconds <= 1e-7 else int((math.log10(seconds) + 7.0) * 20.0) + 1
        self.counts[min(i, 8 * 20 + 1)] += 1
        self.n += 1

    def quantile(self, p: float) -> float:
        if not self.n:
            return float("nan")
        i = int(np.searchsorted(np.cumsum(self.counts), p * self.n, side="left"))
        # geometric centre of bin i
        return 10.0 ** ((i - 0.5) / 20.0 - 7.0) if i > 0 else 1e-7


class _MetricsAccumulator:
    """Run metrics from streaming statistics: memory does not grow with run length."""

    def __init__(self, driver: str, steps: int, dt: float, tolerance: float, controllers):
        self.m = RunMetrics(driver)
        self.err, self.ratio, self.angle = _Stream(), _Stream(), _Stream()
        self.qp_time = _LogHistogram()
        self.ratio_by = {c: _Stream() for c in controllers}
        self.dt, self.tol = dt, tolerance
        self.n = 0
        self.last_error = float("nan")
        self.last_above = -1  # last step whose error exceeded the tolerance
        self.normal_rows: list[int] = []  # rows of λ holding the normal force of a unilateral contact

    def add(self, i: int, error: float, commands: dict[str, Command], fd: np.ndarray):
        if error == error:  # not NaN
            self.err.add(error)
            self.last_error = error
            if error > self.tol:
                self.last_above = i
        hypot = math.hypot
        nfd = hypot(*fd.tolist())
        driver = self.m.driver
        d = None
        nf = 0.0
        for name, cmd in commands.items():
            if name == driver:
                d = cmd
            if nfd > 1e-9:
                n = hypot(*cmd.force.tolist())
                self.ratio_by[name].add(n / nfd)
                if d is cmd:
                    nf = n
            if name == "qp":
                self.qp_time.add(cmd.solve_time)
                if cmd.fallback:
                    self.m.qp_fallbacks += 1
        if d is None:
            d = commands[driver]
        if nfd > 1e-9:
            self.ratio.add(nf / nfd)
            if nf > 1e-12:
                c = min(1.0, max(-1.0, float(d.force @ fd) / (nf * nfd)))
                self.angle.add(math.degrees(math.acos(c)))
        if d.limits_hit.size:
            self.m.limit_hit_steps += 1
        if d.damped:
            self.m.damped_steps += 1
        self.n = i + 1

    def add_contacts(self, plant, commands: dict[str, Command], q: np.ndarray, z0: float | None):
        """Contact statistics of one step: the simulator's forces, drift, base height, and the
        cone violation each controller's torques would have caused."""
        m = self.m
        if m.contact_drift_max != m.contact_drift_max:  # first call
            m.contact_cone_violation_max, m.contact_drift_max = 0.0, 0.0
            m.contact_normal_force_min = math.inf
            m.base_height_change_max = 0.0 if z0 is not None else float("nan")
        viol = plant.cone_violation()
        if viol > m.contact_cone_violation_max:
            m.contact_cone_violation_max = viol
        if viol > 1e-3:
            m.contact_violation_steps += 1
        lam = plant.contact_forces
        for row in self.normal_rows:
            if lam[row] < m.contact_normal_force_min:
                m.contact_normal_force_min = float(lam[row])
        drift = plant.constraint_error(q)[0]
        if drift > m.contact_drift_max:
            m.contact_drift_max = drift
        if z0 is not None:
            dz = abs(float(q[2]) - z0)
            if dz > m.base_height_change_max:
                m.base_height_change_max = dz
        per = m.per_controller_cone_violation
        for name, cmd in commands.items():
            cv = getattr(cmd, "cone_violation", 0.0)
            if cv > per.get(name, 0.0) or name not in per:
                per[name] = float(cv)

    def finish(self, wall: float, interrupted: bool) -> RunMetrics:
        m, n = self.m, self.n
        m.steps, m.wall_time, m.interrupted = n, wall, interrupted
        if self.err.n:
            m.final_error = self.last_error
            m.rms_error = self.err.rms()
            if self.last_above < 0:
                m.settling_time = 0.0
            elif self.last_above < n - 1:
                m.settling_time = float((self.last_above + 1) * self.dt)
        if self.ratio.n:
            m.force_ratio_mean, m.force_ratio_min, m.force_ratio_max = (
                self.ratio.mean(), self.ratio.low, self.ratio.high)
        if self.angle.n:
            m.angle_mean_deg, m.angle_max_deg = self.angle.mean(), self.angle.high
        if self.qp_time.n:
            m.qp_solve_median_us = self.qp_time.quantile(0.5) * 1e6
            m.qp_solve_p99_us = self.qp_time.quantile(0.99) * 1e6
        for name, stream in self.ratio_by.items():
            if stream.n:
                m.per_controller_force_ratio[name] = stream.mean()
        if m.contact_normal_force_min == math.inf:  # contacts, but none unilateral
            m.contact_normal_force_min = float("nan")
        return m


# ---------------------------------------------------------------- links for recordings


def urdf_link_tree(urdf_text: str) -> list[tuple[str, str]]:
    """(link, parent link) for every URDF link, parents first; the root's parent is ``world``."""
    try:
        root = ET.fromstring(urdf_text)
    except ET.ParseError as exc:
        raise ModelError(f"URDF is not valid XML: {exc}") from exc
    links = [el.get("name") for el in root.findall("link")]
    parent = {}
    for joint in root.findall("joint"):
        p, c = joint.find("parent"), joint.find("child")
        if p is not None and c is not None:
            parent[c.get("link")] = p.get("link")
    order, seen = [], set()

    def visit(link):
        if link in seen:
            return
        if link in parent:
            visit(parent[link])
        seen.add(link)
        order.append((link, parent.get(link, "world")))

    for link in links:
        visit(link)
    return order


_REVOLUTE_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0),
                  "JointModelRZ": (0.0, 0.0, 1.0)}
_PRISMATIC_AXES = {"JointModelPX": (1.0, 0.0, 0.0), "JointModelPY": (0.0, 1.0, 0.0),
                   "JointModelPZ": (0.0, 0.0, 1.0)}


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions in (x, y, z, w) order."""
    av, aw, bv, bw = a[:3], a[3], b[:3], b[3]
    out = np.empty(4)
    out[:3] = aw * bv + bw * av + np.cross(av, bv)
    out[3] = aw * bw - av @ bv
    return out


def _xyzw(rotation: np.ndarray) -> np.ndarray:
    return np.array(pin.Quaternion(rotation).coeffs(), dtype=float)


class LinkPoseComputer:
    """Per step: every URDF link's pose relative to its parent link, in bulk arrays.

    A link's pose relative to its parent link is A · M_j(q_j) · B with A, B constant placements
    (URDF joint origin and Pinocchio frame placements) and M_j the motion of the one joint between
    them (none for a fixed joint). For revolute and prismatic joints this is linear in
    (cos θ/2, sin θ/2) for the quaternion and in (1, cos θ, sin θ, d) for the translation, so all
    links are evaluated at once as one batched product W(q) · C with precomputed coefficients C —
    no forward kinematics and no Python loop over the links; a free-flyer root reads its pose
    from q. Models with other joints (spherical, planar, mimic, ...) use forward kinematics; the
    closed form is checked against it at construction and is used only where it agrees.
    """

    def __init__(self, robot: Robot):
        from .recording import LinkPoses

        self._LinkPoses = LinkPoses
        model = robot.model
        tree = [(c, p) for c, p in urdf_link_tree(robot.urdf_text or "") if model.existFrame(c)]
        self.children = tuple(c for c, _ in tree)
        self.parents = tuple(p for _, p in tree)
        self.child_ids = [model.getFrameId(c) for c in self.children]
        self.parent_ids = [model.getFrameId(p) if p != "world" else -1 for p in self.parents]
        self.model, self.data = model, model.createData()
        self._coef = None
        try:
            fast = self._compile()
        except (ValueError, IndexError, AttributeError, RuntimeError):  # pragma: no cover
            fast = None
        if fast is not None:
            self._qidx, self._scale, self._coef, self._ff = fast
            if not self._agrees():
                self._coef = None

    # ---- the closed form

    def _compile(self):
        model = self.model
        n = len(self.children)
        qidx = np.zeros((n, 3), dtype=np.intp)
        scale = np.zeros((n, 3))
        coef = np.zeros((n, 9, 7))  # W = [cos a, sin a, a] (a: half angle, angle, displacement)
        ff: list[tuple[int, int, pin.SE3 | None, pin.SE3 | None]] = []
        one = pin.SE3.Identity()
        for k, (c, p) in enumerate(zip(self.child_ids, self.parent_ids, strict=True)):
            fc = model.frames[c]
            jc, pc = fc.parentJoint, fc.placement
            if p < 0:
                jp, pp = 0, one
            else:
                fp = model.frames[p]
                jp, pp = fp.parentJoint, fp.placement
            if jc == jp:  # fixed: constant
                rel = pp.actInv(pc)
                coef[k, 0, :3] = rel.translation  # cos(0) = 1
                coef[k, 0, 3:] = _xyzw(rel.rotation)
                continue
            if model.parents[jc] != jp:
                return None
            a_se3 = pp.actInv(model.jointPlacements[jc])
            b_se3 = pc
            joint = model.joints[jc]
            kind = joint.shortname()
            iq = model.idx_qs[jc]
            if kind == "JointModelFreeFlyer":
                ff.append((k, iq, None if a_se3.isIdentity() else a_se3.copy(),
                           None if b_se3.isIdentity() else b_se3.copy()))
                continue
            if kind in _REVOLUTE_AXES or kind == "JointModelRevoluteUnaligned":
                axis = np.array(_REVOLUTE_AXES[kind] if kind in _REVOLUTE_AXES
                                else joint.extract().axis, dtype=float)
                revolute = True
            elif kind in _PRISMATIC_AXES or kind == "JointModelPrismaticUnaligned":
                axis = np.array(_PRISMATIC_AXES[kind] if kind in _PRISMATIC_AXES
                                else joint.extract().axis, dtype=float)
                revolute = False
            else:
                return None
            axis = axis / np.linalg.norm(axis)
            ra, pa = a_se3.rotation, a_se3.translation
            rb, pb = b_se3.rotation, b_se3.translation
            qa, qb = _xyzw(ra), _xyzw(rb)
            q0 = _quat_mul(qa, qb)
            qidx[k] = iq
            if revolute:
                # q = cos(θ/2) qa⊗qb + sin(θ/2) qa⊗(axis, 0)⊗qb
                # p = pa + Ra (Rj pb), Rj pb = pb cos θ + (axis × pb) sin θ + axis (axis·pb)(1 − cos θ)
                scale[k] = (0.5, 1.0, 0.0)
                q1 = _quat_mul(_quat_mul(qa, np.array([*axis, 0.0])), qb)
                par = axis * (axis @ pb)
                coef[k, 0, 3:] = q0               # cos(θ/2)
                coef[k, 3, 3:] = q1               # sin(θ/2)
                coef[k, 2, :3] = pa + ra @ par    # cos(0) = 1
                coef[k, 1, :3] = ra @ (pb - par)  # cos θ
                coef[k, 4, :3] = ra @ np.cross(axis, pb)  # sin θ
            else:
                # q = qa⊗qb; p = pa + Ra (pb + axis d)
                scale[k] = (0.0, 0.0, 1.0)
                coef[k, 0, 3:] = q0
                coef[k, 0, :3] = pa + ra @ pb
                coef[k, 8, :3] = ra @ axis        # d
        return qidx, scale, coef, ff

    def _closed_form(self, q: np.ndarray) -> np.ndarray:
        a = q[self._qidx] * self._scale
        w = np.concatenate((np.cos(a), np.sin(a), a), axis=1)
        vals = np.matmul(w[:, None, :], self._coef).reshape(-1, 7)
        for k, iq, a_se3, b_se3 in self._ff:
            if a_se3 is None and b_se3 is None:
                vals[k] = q[iq:iq + 7]
            else:
                m = pin.XYZQUATToSE3(q[iq:iq + 7])
                if a_se3 is not None:
                    m = a_se3 * m
                if b_se3 is not None:
                    m = m * b_se3
                vals[k] = pin.SE3ToXYZQUAT(m)
        return vals

    def _kinematics(self, q: np.ndarray) -> np.ndarray:
        """The same poses by forward kinematics (reference, and models the closed form lacks)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        oMf = self.data.oMf
        vals = np.empty((len(self.children), 7))
        for i, (c, p) in enumerate(zip(self.child_ids, self.parent_ids, strict=True)):
            rel = oMf[c] if p < 0 else oMf[p].actInv(oMf[c])
            vals[i, :3] = rel.translation
            vals[i, 3:] = pin.Quaternion(rel.rotation).coeffs()
        return vals

    def _agrees(self) -> bool:
        rng = np.random.default_rng(0)
        q0 = pin.neutral(self.model)
        for trial in range(3):
            q = q0 if trial == 0 else pin.integrate(self.model, q0, rng.normal(size=self.model.nv))
            a, b = self._closed_form(q), self._kinematics(q)
            if not np.allclose(a[:, :3], b[:, :3], rtol=0.0, atol=1e-9):
                return False
            # q and -q are the same rotation
            same = np.minimum(np.abs(a[:, 3:] - b[:, 3:]).max(axis=1),
                              np.abs(a[:, 3:] + b[:, 3:]).max(axis=1))
            if same.size and same.max() > 1e-9:
                return False
        return True

    @property
    def closed_form(self) -> bool:
        """True when the poses come from the closed form (no forward kinematics per step)."""
        return self._coef is not None

    def values(self, q: np.ndarray) -> np.ndarray:
        """(n, 7) float array: per link translation xyz then quaternion xyzw."""
        return self._closed_form(q) if self._coef is not None else self._kinematics(q)

    def __call__(self, q: np.ndarray):
        vals = self.values(q)
        return self._LinkPoses(self.parents, self.children, vals[:, :3], vals[:, 3:], vals)


# ---------------------------------------------------------------- the run


@dataclass
class RunSetup:
    """Everything a run needs, built once from the scenario."""

    scenario: Scenario
    robot: Robot
    task: Task
    seed: int = 0


def prepare(scenario: Scenario, seed: int = 0) -> RunSetup:
    """Build the robot and task of a scenario and check that every controller can be built."""
    robot = build_robot(scenario)
    task = scenario_task(scenario)
    robot.frame_id(task.frame)
    if task.dim > robot.num_actuated:
        raise ScenarioError(
            f"task has {task.dim} rows but the robot has only {robot.num_actuated} actuated joints",
            path=scenario.source, key="task.axes")
    if scenario.contacts:
        from .contact_controllers import make_contact_controllers
        from .contact_plant import build_contact_plant, contact_initial_state
        from .contact_terms import TaskBlockedError, compute_contact_terms

        q0, v0 = contact_initial_state(robot, scenario, seed)
        make_contact_controllers(scenario.controllers, robot, task, scenario.contacts,
                                 null_damping=scenario.null_damping,
                                 null_stiffness=scenario.null_stiffness, posture=q0)
        build_contact_plant(robot, scenario, q0)
        try:  # a task the contacts hold still: refused here, not at the first step of the run
            compute_contact_terms(robot, q0, task, scenario.contacts, v0)._check_task()
        except TaskBlockedError as exc:
            raise ScenarioError(f"task.frame {task.frame!r} with these contacts: {exc}",
                                path=scenario.source, key="task.frame") from None
        return RunSetup(scenario, robot, task, seed)
    if scenario.null_stiffness:
        raise ScenarioError("null_stiffness (the posture spring) is used only with [[contacts]]; "
                            "free-floating scenarios damp the null space with null_damping",
                            path=scenario.source, key="null_stiffness")
    for name in scenario.controllers:
        make_controller(name, robot, task, scenario.null_damping)
    initial_state(robot, scenario, seed)
    return RunSetup(scenario, robot, task, seed)


def simulate(setup: RunSetup, driver: str, *, recorder=None, run_name: str | None = None,
             progress: Callable[[int, int], None] | None = None) -> RunMetrics:
    """Run the scenario closed-loop with ``driver`` driving the plant.

    Every controller of the scenario is evaluated at every step on the same state. With a
    ``recorder`` (:class:`wbc.recording.Recorder`), each step is written under the run
    ``run_name`` (default: the driver's name). Ctrl-C stops the run cleanly: the metrics so far are
    returned with ``interrupted=True`` and the KeyboardInterrupt is re-raised by the caller.
    """
    sc, robot, task = setup.scenario, setup.robot, setup.task
    if driver not in sc.controllers:
        raise ScenarioError(
            f"driver {driver!r} is not among the scenario's controllers {list(sc.controllers)}",
            path=sc.source, key="controllers")
    contacts = sc.contacts
    if contacts:
        from .contact_controllers import make_contact_controllers
        from .contact_plant import build_contact_plant, contact_initial_state

        q, v = contact_initial_state(robot, sc, setup.seed)
        controllers = make_contact_controllers(sc.controllers, robot, task, contacts,
                                               null_damping=sc.null_damping,
                                               null_stiffness=sc.null_stiffness, posture=q)
        plant = build_contact_plant(robot, sc, q)
    else:
        controllers = {n: make_controller(n, robot, task, sc.null_damping) for n in sc.controllers}
        plant = Plant(robot, sc.dt, sc.integrator)
        q, v = initial_state(robot, sc, setup.seed)
    steps, dt = sc.steps, sc.dt
    terms = compute_terms(robot, q, task, v)
    ref = Reference(sc, task, terms.frame_placement.translation.copy(),
                    terms.frame_placement.rotation.copy())
    acc = _MetricsAccumulator(driver, steps, dt, sc.settle_tolerance, controllers)
    z0 = float(q[2]) if contacts and robot.has_free_flyer else None
    row = 0
    for c in contacts:
        if c.unilateral:
            acc.normal_rows.append(row + 2)
        row += c.dim
    run = run_name or driver
    rec = recorder
    links = None
    model = robot.model
    act = robot.actuated_dofs
    nv = robot.nv
    items = list(controllers.items())
    lin = ref.lin
    xyz_error = lin.tolist() == [0, 1, 2]
    if rec is not None:
        from .recording import ControllerSample, PlantSample

        links = LinkPoseComputer(robot)
        joint_ids = [j for j in range(1, model.njoints) if model.nqs[j] == 1 and model.nvs[j] == 1]
        joint_names = [model.names[j] for j in joint_ids]
        jq = _index_or_slice([model.idx_qs[j] for j in joint_ids])
        jv = _index_or_slice([model.idx_vs[j] for j in joint_ids])
        rec.begin_run(run, joint_names=joint_names, controllers=list(sc.controllers),
                      contacts=[(c.frame, c.dim, c.friction if c.unilateral else None)
                                for c in contacts])
        # one sample object per stream, refilled every step (the recorder encodes at once)
        plant_sample = PlantSample(time_s=0.0, q=q, v=v, ee_position=q, target_position=q,
                                   tracking_error=0.0, momentum=q, kinetic_energy=0.0)
        samples = [ControllerSample(controller=n, driving=(n == driver), force_desired=q, force=q,
                                    tau=q, tau_lower=c.lower, tau_upper=c.upper)
                   for n, c in items]
        record = list(zip(samples, [n for n, _ in items], strict=True))
    start = time.perf_counter()
    interrupted = False
    progress_every = max(1, steps // 200)
    nan = float("nan")
    try:
        for i in range(steps):
            t = i * dt
            terms = TaskTerms(robot, q, task, v)  # the plant's own state: already valid
            placement = terms.frame_placement
            p, rot = placement.translation, placement.rotation
            xdot = terms.jacobian @ v
            fd = ref.force_desired(t, p, rot, xdot)
            commands = {n: c.command(terms, v, fd) for n, c in items}
            drive = commands[driver]
            if ref.is_force:
                error, target = nan, p
            else:
                target = ref.position(t)[0]
                if xyz_error:
                    e = target - p
                    error = math.sqrt(e @ e)
                elif lin.size:
                    error = float(np.linalg.norm((target - p)[lin]))
                else:
                    error = float(np.linalg.norm(pin.log3(ref.r0 @ rot.T)))
            tau_full = np.zeros(nv)
            tau_full[act] = drive.tau_applied
            # the plant first: with contacts its forces at (q, v, τ) are recorded with this step
            q_next, v_next = plant.step(q, v, tau_full)
            if rec is not None:
                ps = plant_sample
                ps.time_s, ps.q, ps.v, ps.ee_position, ps.target_position = t, q, v, p, target
                ps.tracking_error = 0.0 if error != error else error
                ps.momentum, ps.kinetic_energy = plant.momentum_and_energy(q, v)
                if contacts:
                    ps.contact_forces = plant.contact_forces
                for s, n in record:
                    c = commands[n]
                    s.force_desired, s.force, s.tau, s.limits_hit = fd, c.force, c.tau_applied, \
                        c.limits_hit
                    s.status, s.iterations, s.solve_time_s, s.fallback, s.damped = \
                        c.status, c.iterations, c.solve_time, c.fallback, c.damped
                    if contacts:
                        s.contact_forces, s.cone_violation = c.contact_forces, c.cone_violation
                rec.write_step(run, t, plant=ps, links=links(q), joint_positions=q[jq],
                               joint_velocities=v[jv], joint_efforts=tau_full[jv],
                               controllers=samples)
            # counted once written: a run stopped by Ctrl-C sums exactly the recorded steps
            acc.add(i, error, commands, fd)
            if contacts:
                acc.add_contacts(plant, commands, q, z0)
            q, v = q_next, v_next
            # one dot product each; the exact test only when it fails (overflow of a finite state)
            if not math.isfinite(q @ q + v @ v) and not (np.isfinite(q).all()
                                                          and np.isfinite(v).all()):
                raise WbcError(f"the simulation diverged at t = {t + dt:.4f} s (non-finite state); "
                               "reduce dt or the gains")
            if progress is not None and (i % progress_every == 0 or i == steps - 1):
                progress(i + 1, steps)
    except KeyboardInterrupt:
        interrupted = True
    metrics = acc.finish(time.perf_counter() - start, interrupted)
    if rec is not None:
        rec.end_run(run, metrics.as_strings(), completed=not interrupted)
    if interrupted:
        raise RunInterrupted(metrics)
    return metrics


def _index_or_slice(idx: list[int]) -> slice | np.ndarray:
    """A slice when the indices are consecutive (a view instead of a gather), else an array."""
    if idx and idx == list(range(idx[0], idx[0] + len(idx))):
        return slice(idx[0], idx[0] + len(idx))
    return np.array(idx, dtype=int)


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run; carries the metrics of the steps done."""

    def __init__(self, metrics: RunMetrics):
        super().__init__("run interrupted")
        self.metrics = metrics
