"""Scenario keys of the ``wholebody`` controller: ``[[tasks]]``, ``[wholebody]``, ``joint_limits``.

A scenario that lists ``"wholebody"`` among its ``controllers`` runs :class:`wbc.WholeBodyController`
with the scenario's own ``[task]`` (driven by ``[target]``) as the force task ``main`` in level 1,
and the ``[[tasks]]`` entries in their levels::

    [[tasks]]
    type = "force"          # force | frame | com | posture | base_orientation
    level = 1               # priority, 1 = highest (the main task's level); default 2
    weight = 1.0            # inside the level
    frame = "right_ee"      # force and frame tasks
    axes = "linear"         # as [task] axes (com: row indices 0..2)
    force = [0, 0, -20]     # force task: a constant force, N or N·m …
    offset = [0.1, 0, 0]    # … or regulated to start + offset by F = kp (x_t − x) − kd ẋ (N/m, N·s/m);
                            # motion tasks: the target relative to the start, m
    kp = 100.0              # motion tasks: 1/s² (PD of the desired acceleration)
    kd = 20.0               # 1/s (default 2√kp)
    name = "right_hand"     # default: type and frame

    [wholebody]
    compensate = true       # force tasks on top of gravity and velocity terms (default false)
    torque_rate = 2000.0    # N·m/s per actuator: |Γ − Γ_prev| ≤ torque_rate · dt (default none)
    rate_weight = 0.0       # torque-change cost in the posture level (dimensionless)
    horizon = 0.02          # s, joint-limit horizon
    braking = 5.0           # rad/s², joint-limit braking deceleration

    joint_limits = true     # top level: URDF position/velocity limits as constraints (default false)

The torque box (the scenario's limits) always applies, and with ``[[contacts]]`` each contact's
friction cone and centre of pressure.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wbc.exceptions import ScenarioError
from wbc.sim.scenario_checks import ScenarioChecker

TASK_TYPES = ("force", "frame", "com", "posture", "base_orientation")

WHOLEBODY_KEYS = ("tasks", "wholebody", "joint_limits")
"""The top-level scenario keys only the ``wholebody`` controller reads (a scenario without that
controller refuses them)."""

_TASK_KEYS = {
    "type": str,
    "level": int,
    "weight": float,
    "frame": str,
    "axes": (str, list),
    "force": list,
    "offset": list,
    "kp": float,
    "kd": float,
    "name": str,
}
_SETTINGS_KEYS = {
    "compensate": bool,
    "torque_rate": float,
    "rate_weight": float,
    "horizon": float,
    "braking": float,
}


@dataclass(frozen=True)
class TaskSpec:
    """One ``[[tasks]]`` entry (units: SI; see the module docstring)."""

    type: str
    level: int = 2
    weight: float = 1.0
    frame: str | None = None
    axes: Any = None
    force: tuple[float, ...] | None = None
    offset: tuple[float, ...] | None = None
    kp: float | None = None
    kd: float | None = None
    name: str | None = None


@dataclass(frozen=True)
class WholeBodySettings:
    """The ``[wholebody]`` table."""

    compensate: bool = False
    torque_rate: float | None = None
    rate_weight: float = 0.0
    horizon: float = 0.02
    braking: float = 5.0


@dataclass(frozen=True)
class WholeBodySpec:
    """What a scenario says about the ``wholebody`` controller."""

    tasks: tuple[TaskSpec, ...] = ()
    settings: WholeBodySettings = field(default_factory=WholeBodySettings)
    joint_limits: bool = False


def parse_wholebody(c: ScenarioChecker, data: dict, kw: dict) -> None:
    """``[[tasks]]``, ``[wholebody]`` and ``joint_limits`` into ``kw["wholebody"]`` (``c``: the
    scenario's checker, for line-numbered errors)."""
    tasks = []
    for _, entry, error in c.entries("tasks", data.get("tasks", []), _TASK_KEYS):
        kind = entry.get("type")
        if kind not in TASK_TYPES:
            raise error("type", f"must be one of {', '.join(TASK_TYPES)}, got {kind!r}")
        tkw: dict[str, Any] = {"type": kind}
        if "level" in entry:
            if entry["level"] < 1 or entry["level"] > 100:
                raise error(
                    "level", f"must be an integer in 1..100 (1 = highest priority), got {entry['level']}"
                )
            tkw["level"] = int(entry["level"])
        for key in ("weight", "kp", "kd"):
            if key in entry:
                value = float(entry[key])
                if not (np.isfinite(value) and value >= 0) or (key == "weight" and value == 0) or value > 1e9:
                    raise error(
                        key, f"must be a finite number {'> 0' if key == 'weight' else '>= 0'}, got {value}"
                    )
                tkw[key] = value
        for key in ("force", "offset"):
            if key in entry:
                vals = entry[key]
                if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in vals) or not all(
                    np.isfinite(float(x)) for x in vals
                ):
                    raise error(key, "must be an array of finite numbers")
                tkw[key] = tuple(float(x) for x in vals)
        if kind in ("force", "frame"):
            if "frame" not in entry:
                raise error("frame", f"a {kind} task needs a frame")
            tkw["frame"] = entry["frame"]
        elif "frame" in entry:
            raise error("frame", f"a {kind} task has no frame")
        if "axes" in entry:
            axes = entry["axes"]
            if isinstance(axes, list):
                hi = 2 if kind == "com" else 5
                if (
                    not axes
                    or len(set(axes)) != len(axes)
                    or not all(isinstance(a, int) and not isinstance(a, bool) and 0 <= a <= hi for a in axes)
                ):
                    raise error("axes", f"row indices must be distinct integers in 0..{hi}, got {axes!r}")
                axes = tuple(axes)
            elif kind == "com" or axes not in ("linear", "angular", "full"):
                raise error("axes", f"must be 'linear', 'angular', 'full' or row indices, got {axes!r}")
            tkw["axes"] = axes
        if kind == "force" and ("force" in tkw) == ("offset" in tkw):
            raise error(
                "force",
                "a force task needs either force = [...] (constant) or offset = [...] (PD to a point)",
            )
        if kind == "force" and "force" in tkw:
            m = _dim(tkw.get("axes", "linear"))
            if len(tkw["force"]) != m:
                raise error("force", f"must have {m} values (one per task row), got {len(tkw['force'])}")
        if "offset" in tkw and len(tkw["offset"]) != 3:
            raise error("offset", f"must have 3 values (m), got {len(tkw['offset'])}")
        if "name" in entry:
            tkw["name"] = entry["name"]
        tasks.append(TaskSpec(**tkw))
    settings = c.table(data.get("wholebody", {}), _SETTINGS_KEYS, "wholebody")
    skw: dict[str, Any] = {}
    if "compensate" in settings:
        skw["compensate"] = settings["compensate"]
    if "torque_rate" in settings:
        skw["torque_rate"] = c.positive(settings["torque_rate"], "wholebody", "torque_rate", upper=1e12)
    if "rate_weight" in settings:
        skw["rate_weight"] = c.positive(settings["rate_weight"], "wholebody", "rate_weight", allow_zero=True)
    for key in ("horizon", "braking"):
        if key in settings:
            skw[key] = c.positive(settings[key], "wholebody", key, upper=1e6)
    joint_limits = bool(data.get("joint_limits", False))
    spec = WholeBodySpec(tuple(tasks), WholeBodySettings(**skw), joint_limits)
    if spec != WholeBodySpec() and "wholebody" not in kw.get("controllers", ()):
        key = "tasks" if tasks else "wholebody" if settings else "joint_limits"
        raise c.error(
            "",
            key,
            "[[tasks]], [wholebody] and joint_limits are read by the 'wholebody' controller only: "
            'add "wholebody" to controllers',
        )
    kw["wholebody"] = spec


def _dim(axes) -> int:
    return 3 if axes in ("linear", "angular") else 6 if axes == "full" else len(axes)


def build_wholebody(robot, scenario, task, q0, null_damping: float = 0.0):
    """The run's :class:`~wbc.control.wholebody.adapter.WholeBodyAdapter` for ``scenario`` at the
    initial configuration ``q0`` (targets given as offsets are relative to the start).

    Raises:
        ScenarioError: a task frame or joint the robot does not have, or a task the robot cannot
            take (e.g. a base orientation on a fixed base).
    """
    import pinocchio as pin

    from wbc.control.wholebody import (
        BaseOrientationTask,
        ComTask,
        ForceTask,
        FrameTask,
        JointLimits,
        PostureTask,
        TorqueLimits,
        TorqueRateLimit,
        WholeBodyController,
        default_constraints,
    )
    from wbc.control.wholebody.adapter import PointForce, WholeBodyAdapter
    from wbc.exceptions import WbcError

    spec: WholeBodySpec = scenario.wholebody
    main = ForceTask(task.frame, task.axes, name="main")
    levels: dict[int, list] = {1: [main]}
    points = []
    model, data = robot.model, robot.data
    pin.forwardKinematics(model, data, q0)
    pin.updateFramePlacements(model, data)
    for i, ts in enumerate(spec.tasks):
        try:
            if ts.type == "force":
                t = ForceTask(ts.frame, ts.axes or "linear", ts.force, weight=ts.weight, name=ts.name)
                if ts.offset is not None:
                    start = data.oMf[robot.frame_id(ts.frame)].translation.copy()
                    points.append(PointForce(t, start + np.array(ts.offset), ts.kp or 100.0, ts.kd or 20.0))
            elif ts.type == "frame":
                t = FrameTask(
                    ts.frame,
                    ts.axes or "full",
                    kp=ts.kp if ts.kp is not None else 100.0,
                    kd=ts.kd,
                    weight=ts.weight,
                    name=ts.name,
                )
                if ts.offset is not None:
                    start = data.oMf[robot.frame_id(ts.frame)].translation.copy()
                    t.set_target(position=start + np.array(ts.offset))
            elif ts.type == "com":
                t = ComTask(
                    ts.axes or (0, 1, 2),
                    kp=ts.kp if ts.kp is not None else 100.0,
                    kd=ts.kd,
                    weight=ts.weight,
                    name=ts.name,
                )
                if ts.offset is not None:
                    t.set_target(position=pin.centerOfMass(model, data, q0) + np.array(ts.offset))
            elif ts.type == "posture":
                t = PostureTask(
                    robot,
                    q0,
                    kp=ts.kp if ts.kp is not None else 10.0,
                    kd=ts.kd,
                    weight=ts.weight,
                    name=ts.name,
                )
            else:
                t = BaseOrientationTask(
                    robot, kp=ts.kp if ts.kp is not None else 100.0, kd=ts.kd, weight=ts.weight, name=ts.name
                )
            if isinstance(t, ForceTask):
                robot.frame_id(t.task.frame)
            elif isinstance(t, FrameTask):
                robot.frame_id(t.task.frame)
        except WbcError as exc:
            raise ScenarioError(f"tasks[{i}]: {exc}", path=scenario.source, key=f"tasks[{i}]") from None
        levels.setdefault(ts.level, []).append(t)
    ordered = [levels[k] for k in sorted(levels)]
    constraints = default_constraints(scenario.contacts)
    constraints[0] = TorqueLimits(robot.torque_lower, robot.torque_upper)
    if spec.joint_limits:
        constraints.append(JointLimits(spec.settings.horizon, braking=spec.settings.braking))
    if spec.settings.torque_rate is not None:
        constraints.append(TorqueRateLimit(spec.settings.torque_rate, scenario.dt))
    try:
        ctrl = WholeBodyController(
            robot,
            ordered,
            constraints=constraints,
            contacts=scenario.contacts,
            compensate=spec.settings.compensate,
            rate_weight=spec.settings.rate_weight,
        )
    except WbcError as exc:
        raise ScenarioError(f"wholebody controller: {exc}", path=scenario.source, key="tasks") from None
    return WholeBodyAdapter(robot, task, ctrl, main, points, null_damping)
