"""What the simulator hands the recorder at every step, and the topic names and schemas of a recording.

:class:`PlantSample`, :class:`ControllerSample` and :class:`LinkPose`/:class:`LinkPoses` are plain
dataclasses, so the simulation (:mod:`wbc.sim.run`) fills them without knowing the wire format;
:class:`TaskInfo` and :class:`JointLimitInfo` declare, when a run begins, a controller's tasks and the
joint limits its plant checks. The topic functions and schema names are the file layout that
:mod:`wbc.logs.reader` reads back (``docs/recording.md`` describes it for someone without wbc).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "ControllerSample",
    "FORMAT_VERSION",
    "JOINT_STATE_MSGDEF",
    "JointLimitInfo",
    "LinkPose",
    "LinkPoses",
    "PlantSample",
    "STRING_MSGDEF",
    "TOPIC_ROBOT_DESCRIPTION",
    "TaskInfo",
    "topic_controller",
    "topic_joint_states",
    "topic_plant",
    "topic_tf",
]

FORMAT_VERSION = "1"
WRITER_NAME = "wbc.recording"

TOPIC_ROBOT_DESCRIPTION = "/robot_description"
WORLD_FRAME = "world"

STRING_SCHEMA = "std_msgs/msg/String"
STRING_MSGDEF = "string data\n"
JOINT_STATE_SCHEMA = "sensor_msgs/msg/JointState"
JOINT_STATE_MSGDEF = """\
std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
FRAME_TRANSFORMS_SCHEMA = "foxglove.FrameTransforms"


def topic_tf(run: str) -> str:
    """The topic of a run's link transforms (``foxglove.FrameTransforms``)."""
    return f"/{run}/tf"


def topic_joint_states(run: str) -> str:
    """The topic of a run's joint states (``sensor_msgs/msg/JointState``)."""
    return f"/{run}/joint_states"


def topic_plant(run: str) -> str:
    """The topic of a run's plant state (``wbc.PlantState``)."""
    return f"/{run}/plant"


def topic_controller(run: str, controller: str) -> str:
    """The topic of one controller's outputs in a run (``wbc.ControllerStep``)."""
    return f"/{run}/controllers/{controller}"


# --------------------------------------------------------------------------------------------
# Samples passed by the simulator


@dataclass(slots=True)
class LinkPose:
    """Pose of URDF link ``child`` relative to its parent link ``parent`` (the root link's
    parent is the frame ``"world"``): the URDF tree transform, applied directly to the link's
    URDF geometry. A plain tuple ``(parent, child, translation, rotation_xyzw)`` is accepted
    in its place."""

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float]


@dataclass(slots=True)
class LinkPoses:
    """All link poses of one step in bulk (faster than a list of :class:`LinkPose`).

    ``parents[i]`` / ``children[i]`` name link i's parent frame and the link;
    ``translations`` is (n, 3), ``rotations_xyzw`` is (n, 4). Reuse the same name tuples from
    step to step.
    """

    parents: tuple[str, ...]
    children: tuple[str, ...]
    translations: np.ndarray
    rotations_xyzw: np.ndarray
    #: optional (n, 7) float64 C-contiguous array [translation | rotation_xyzw] whose column
    #: views are ``translations`` and ``rotations_xyzw``: given, the recorder uses it as is.
    packed: np.ndarray | None = None


@dataclass(slots=True)
class ControllerSample:
    """One controller's output at one step. ``force_ratio`` (‖force‖/‖force_desired‖, NaN when
    ‖force_desired‖ ~ 0) and ``force_angle_rad`` (0 when either norm ~ 0) are computed by the
    recorder."""

    controller: str
    driving: bool
    force_desired: np.ndarray
    force: np.ndarray
    tau: np.ndarray
    tau_lower: np.ndarray
    tau_upper: np.ndarray
    limits_hit: Sequence[int] = ()
    status: str = "ok"
    iterations: int = 0
    solve_time_s: float = 0.0
    fallback: bool = False
    damped: bool = False
    #: the stacked contact forces λ these torques would produce (N, N·m; the ``contacts`` of
    #: ``begin_run``, ``[force; moment]`` per contact in its frame); None: not recorded
    contact_forces: np.ndarray | None = None
    #: how far λ is outside the friction cones, N (0 inside)
    cone_violation: float = 0.0
    #: per-task series of a controller begun with ``tasks`` (:class:`TaskInfo`): the tasks'
    #: desired and achieved values stacked in the declared order (Σ dim each; force tasks N or
    #: N·m, motion tasks their acceleration, m/s² or rad/s²) and one tracking error per task (NaN:
    #: the task has no target); None: not recorded
    task_desired: np.ndarray | None = None
    task_achieved: np.ndarray | None = None
    task_tracking_error: np.ndarray | None = None


@dataclass(slots=True)
class PlantSample:
    """State of the simulated robot at one step."""

    time_s: float
    q: np.ndarray
    v: np.ndarray
    ee_position: np.ndarray
    target_position: np.ndarray
    tracking_error: float
    momentum: np.ndarray
    kinetic_energy: float
    #: the simulator's actual stacked contact forces λ (N, N·m), None: not recorded
    contact_forces: np.ndarray | None = None
    #: per contact frame, the horizontal distance of its origin from its start (m) and its height
    #: above the floor (m), from a plant whose contacts can slip and lift (MuJoCo); None: not recorded
    contact_slip: np.ndarray | None = None
    contact_lift: np.ndarray | None = None
    #: joint-limit violations of this state (a run begun with ``joint_limits``): joints outside
    #: their position limits and the largest excess (rad or m), joints above their velocity
    #: limits and the largest excess (rad/s or m/s); None: not recorded
    joint_limit_violations: int | None = None
    joint_limit_excess: float | None = None
    velocity_limit_violations: int | None = None
    velocity_limit_excess: float | None = None


@dataclass(frozen=True, slots=True)
class TaskInfo:
    """One task of a controller, declared when a run begins (``begin_run(tasks=...)``, metadata
    record ``run/<run>/tasks/<controller>``).

    Attributes:
        name: the task's name (unique within the controller).
        kind: ``"force"`` (values are forces, N or N·m) or ``"motion"`` (values are task
            accelerations, m/s² or rad/s²).
        dim: its rows in the stacked ``task_desired`` / ``task_achieved``.
        type: what the task is (``"force"``, ``"frame"``, ``"com"``, ``"posture"``,
            ``"base_orientation"``; free text for other controllers).
        level: its priority level, 1 = highest (0: none).
        components: a label per row (e.g. ``"x"``, ``"rz"``, a joint name); default ``"0"``, ``"1"`` …
        units: the unit of each row (e.g. ``"N"``, ``"N m"``, ``"m/s^2"``); default none.
        tracking_unit: the unit of its tracking error (``"m"``, ``"rad"``); ``""``: the task has no
            target, its tracking error is NaN.
    """

    name: str
    kind: str
    dim: int
    type: str = ""
    level: int = 0
    components: tuple[str, ...] = ()
    units: tuple[str, ...] = ()
    tracking_unit: str = ""


@dataclass(frozen=True, slots=True)
class JointLimitInfo:
    """The joint limits a plant checks, declared when a run begins (``begin_run(joint_limits=...)``,
    metadata record ``run/<run>/joint_limits``); the steps then carry the violation counts.

    Attributes:
        position_joints: joints whose position limits are checked, with ``lower`` and ``upper``
            (rad or m).
        velocity_joints: joints whose velocity limits are checked, with ``velocity`` (rad/s, m/s).
        position_tolerance, velocity_tolerance: beyond a limit by more than this is a violation.
    """

    position_joints: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    velocity_joints: tuple[str, ...]
    velocity: tuple[float, ...]
    position_tolerance: float
    velocity_tolerance: float
