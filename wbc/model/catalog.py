"""The robots wbc knows by name: those shipped with it, and those of the example-robot-data package.

Each entry says how to load the URDF (with or without a free-flyer root), which further joints are
passive, and a default task: the end-effector frame and the rows of its 6-D ``[linear; angular]``
Jacobian that the task force acts on.

Shipped robots (URDFs in ``wbc/data/robots/``), by their plain name:

==================== === === ======== ======= ===========================================
name                 nq  nv  actuated mass kg notes
==================== === === ======== ======= ===========================================
two_mass             2   2   1        3       paper Fig. 1; q1 passive, force along x
planar_space_robot   6   6   3        222     planar free base (x, y, yaw passive)
space_arm            14  13  7        575     free-flying satellite + 7-DoF arm
dual_arm_satellite   21  20  14       750     free-flying satellite + two 7-DoF arms
humanoid             38  37  31       76.9    free-flyer pelvis, legs/torso/arms/head
fixed_arm            7   7   7        75      the 7-DoF arm on a fixed base
==================== === === ======== ======= ===========================================

Robots of example-robot-data (``pip install example-robot-data``), by
``"example-robot-data:NAME"`` with ``NAME`` one of :data:`EXTERNAL_ROBOTS` (the names of the
package's own loaders: ``talos``, ``solo12``, ``anymal_c``, ``panda``, ``ur5``, ...), or
``"example-robot-data:DIR/SUBDIR/FILE.urdf"`` for any URDF of the package by its path under the
package's ``robots/`` folder. The package's PyPI wheel ships only data, under
``<site-packages>/cmeel.prefix/share/example-robot-data/robots``; :func:`erd_robots_dir` finds it
from the package's installed file list. Legged robots and humanoids get a free-flyer root.
"""

from __future__ import annotations

import functools
import importlib.metadata
from dataclasses import dataclass
from pathlib import Path

import pinocchio as pin

from wbc.data import data_dir
from wbc.exceptions import ModelError, UnknownJointError, UnknownRobotError
from wbc.model.model_checks import build_model
from wbc.model.robot import Robot

ROBOTS_DIR: Path = data_dir("robots")
"""Folder holding the shipped URDF files."""


@dataclass(frozen=True)
class RobotSpec:
    """A shipped robot and its defaults.

    Attributes:
        name: catalog name (the URDF file stem of a shipped robot; ``"example-robot-data:NAME"``
            for a robot of that package).
        urdf: path of the URDF file.
        free_flyer: add a free-flyer root joint when loading (the root link floats).
        unactuated: names of the joints that are passive besides the free flyer.
        end_effector: default end-effector frame name (``None``: none chosen; a scenario then
            names ``[task] frame``).
        task_axes: default task axes: ``"linear"`` (rows 0-2) or a tuple of rows of the 6-D
            ``[linear; angular]`` frame Jacobian.
        description: one-line human description.
    """

    name: str
    urdf: Path
    free_flyer: bool
    unactuated: tuple[str, ...]
    end_effector: str | None
    task_axes: str | tuple[int, ...]
    description: str
    source: str = "wbc"
    """Where the URDF comes from: ``"wbc"`` (shipped) or ``"example-robot-data"``."""


def _spec(name: str, **kwargs) -> RobotSpec:
    return RobotSpec(name=name, urdf=ROBOTS_DIR / f"{name}.urdf", **kwargs)


ROBOTS: dict[str, RobotSpec] = {
    spec.name: spec
    for spec in (
        _spec(
            "two_mass",
            free_flyer=False,
            unactuated=("q1",),
            end_effector="ee",
            task_axes=(0,),
            description=(
                "The paper's Fig. 1: two masses (2 kg, 1 kg) on the x axis; q1 (ground to m1) "
                "passive, q2 (m1 to m2) actuated; force along x at m2 (frame 'ee')."
            ),
        ),
        _spec(
            "planar_space_robot",
            free_flyer=False,
            unactuated=("base_x", "base_y", "base_yaw"),
            end_effector="ee",
            task_axes=(0, 1),
            description=(
                "A 200 kg satellite free in the x-y plane (passive base_x, base_y, base_yaw) with "
                "a 3-link planar arm (1.0, 0.8, 0.5 m); planar force at the tip."
            ),
        ),
        _spec(
            "space_arm",
            free_flyer=True,
            unactuated=(),
            end_effector="ee",
            task_axes="linear",
            description=(
                "A free-floating 500 kg satellite with a 7-DoF arm (2.5 m, 75 kg) on its top "
                "face; 3-D force at the flange."
            ),
        ),
        _spec(
            "dual_arm_satellite",
            free_flyer=True,
            unactuated=(),
            end_effector="left_ee",
            task_axes="linear",
            description=(
                "A free-floating 600 kg satellite with two 7-DoF arms (left_, right_); "
                "3-D force at the left flange by default ('right_ee' also available)."
            ),
        ),
        _spec(
            "humanoid",
            free_flyer=True,
            unactuated=(),
            end_effector="right_hand",
            task_axes="linear",
            description=(
                "A 77 kg, 31-DoF humanoid on a free-flyer pelvis (legs 6+6, torso 3, arms 7+7, "
                "head 2); 3-D force at the right hand. Feet have flat box soles "
                "('left_sole', 'right_sole')."
            ),
        ),
        _spec(
            "fixed_arm",
            free_flyer=False,
            unactuated=(),
            end_effector="ee",
            task_axes="linear",
            description=(
                "The 7-DoF arm of space_arm on a fixed base: fully actuated reference case; "
                "3-D force at the flange."
            ),
        ),
    )
}
"""The shipped robots, by name."""


ERD = "example-robot-data"
"""The prefix of a robot of the example-robot-data package: ``"example-robot-data:talos"``."""

ERD_DISTRIBUTION = "example-robot-data"
"""The Python distribution that installs example-robot-data's files (its PyPI wheel)."""


@dataclass(frozen=True)
class ExternalRobot:
    """A robot of example-robot-data, by the name of the package's own loader.

    Attributes:
        name: the loader's name (``talos``); the robot is ``"example-robot-data:talos"``.
        path: the URDF's path under the package's ``robots/`` folder.
        free_flyer: legged robots, humanoids and flying robots float (a free-flyer root).
        end_effector: default end-effector frame, or ``None``.
    """

    name: str
    path: str
    free_flyer: bool
    end_effector: str | None = None


EXTERNAL_ROBOTS: dict[str, ExternalRobot] = {
    r.name: r
    for r in (
        ExternalRobot("a1", "a1_description/urdf/a1.urdf", True, "FR_foot"),
        ExternalRobot("allegro_left_hand", "allegro_hand_description/urdf/allegro_left_hand.urdf", False),
        ExternalRobot("allegro_right_hand", "allegro_hand_description/urdf/allegro_right_hand.urdf", False),
        ExternalRobot("anymal", "anymal_b_simple_description/robots/anymal.urdf", True, "LF_FOOT"),
        ExternalRobot("anymal_c", "anymal_c_simple_description/urdf/anymal.urdf", True, "LF_FOOT"),
        ExternalRobot(
            "anymal_kinova",
            "anymal_b_simple_description/robots/anymal-kinova.urdf",
            True,
            "j2s6s200_end_effector",
        ),
        ExternalRobot("asr_twodof", "asr_twodof_description/urdf/TwoDofs.urdf", False, "Tip"),
        ExternalRobot("b1", "b1_description/urdf/b1.urdf", True, "FR_foot"),
        ExternalRobot("b1_z1", "b1_description/urdf/b1-z1.urdf", True, "gripperStator"),
        ExternalRobot("baxter", "baxter_description/urdf/baxter.urdf", False, "right_gripper"),
        ExternalRobot("bolt", "bolt_description/robots/bolt.urdf", True, "FL_FOOT"),
        ExternalRobot(
            "double_pendulum", "double_pendulum_description/urdf/double_pendulum.urdf", False, "link2"
        ),
        ExternalRobot(
            "finger_edu", "finger_edu_description/robots/finger_edu.urdf", False, "finger_tip_link"
        ),
        ExternalRobot("g1", "g1_description/urdf/g1_29dof_rev_1_0.urdf", True, "right_rubber_hand"),
        ExternalRobot("go1", "go1_description/urdf/go1.urdf", True, "FR_foot"),
        ExternalRobot("go2", "go2_description/urdf/go2.urdf", True, "FR_foot"),
        ExternalRobot("hyq", "hyq_description/robots/hyq_no_sensors.urdf", True, "lf_foot"),
        ExternalRobot("icub", "icub_description/robots/icub.urdf", True, "r_gripper"),
        ExternalRobot("icub_reduced", "icub_description/robots/icub_reduced.urdf", True, "r_gripper"),
        ExternalRobot("kinova", "kinova_description/robots/kinova.urdf", False, "j2s6s200_end_effector"),
        ExternalRobot("laikago", "laikago_description/urdf/laikago.urdf", True, "FR_foot"),
        ExternalRobot("panda", "panda_description/urdf/panda.urdf", False, "panda_hand_tcp"),
        ExternalRobot("romeo", "romeo_description/urdf/romeo.urdf", True),
        ExternalRobot(
            "simple_humanoid", "simple_humanoid_description/urdf/simple_humanoid.urdf", True, "r_wrist"
        ),
        ExternalRobot("so100", "so_arm_description/urdf/so100.urdf", False, "jaw"),
        ExternalRobot("so101", "so_arm_description/urdf/so101.urdf", False, "gripper_frame_link"),
        ExternalRobot("solo8", "solo_description/robots/solo.urdf", True, "FL_FOOT"),
        ExternalRobot("solo12", "solo_description/robots/solo12.urdf", True, "FL_FOOT"),
        ExternalRobot("talos", "talos_data/robots/talos_reduced.urdf", True, "gripper_right_base_link"),
        ExternalRobot("talos_arm", "talos_data/robots/talos_left_arm.urdf", False, "gripper_left_base_link"),
        ExternalRobot("talos_full", "talos_data/robots/talos_full_v2.urdf", True, "gripper_right_base_link"),
        ExternalRobot("tiago", "tiago_description/robots/tiago.urdf", False, "arm_tool_link"),
        ExternalRobot("tiago_no_hand", "tiago_description/robots/tiago_no_hand.urdf", False, "arm_tool_link"),
        ExternalRobot("ur3", "ur_description/urdf/ur3_robot.urdf", False, "tool0"),
        ExternalRobot("ur5", "ur_description/urdf/ur5_robot.urdf", False, "tool0"),
        ExternalRobot("ur10", "ur_description/urdf/ur10_robot.urdf", False, "tool0"),
        ExternalRobot("xarm7", "xarm_description/urdf/xarm7.urdf", False, "link_eef"),
        ExternalRobot("z1", "z1_description/urdf/z1.urdf", False, "gripperStator"),
    )
}
"""The robots of example-robot-data known by name (the names of the package's own loaders where it
has one), with the URDF each loads and whether it floats."""


FLOATING_DESCRIPTIONS = frozenset(
    {
        "a1_description",
        "alex_description",
        "alexander_description",
        "anymal_b_simple_description",
        "anymal_c_simple_description",
        "b1_description",
        "bolt_description",
        "borinot_description",
        "centauro_description",
        "g1_description",
        "go1_description",
        "go2_description",
        "hector_description",
        "hextilt_description",
        "human_description",
        "hyq_description",
        "icub_description",
        "iris_description",
        "laikago_description",
        "quadruped_description",
        "romeo_description",
        "simple_humanoid_description",
        "solo_description",
        "talos_data",
    }
)
"""The description folders of example-robot-data whose robots float: legged robots, humanoids and
flying robots (a free-flyer root). Arms, hands and wheeled bases are fixed."""

FIXED_URDFS = frozenset({"talos_data/robots/talos_left_arm.urdf"})
"""URDFs of a floating description folder that are fixed-base (Talos's arm alone)."""


def erd_floats(path: str) -> bool:
    """Whether the example-robot-data URDF ``path`` (under ``robots/``) gets a free-flyer root."""
    return path.split("/", 1)[0] in FLOATING_DESCRIPTIONS and path not in FIXED_URDFS


@functools.cache
def erd_robots_dir() -> Path | None:
    """The ``robots/`` folder of the installed example-robot-data package, or ``None``.

    Found from the distribution's installed file list (``importlib.metadata``): the PyPI wheel puts
    the data under ``<site-packages>/cmeel.prefix/share/example-robot-data/robots`` and has no
    Python module to import.
    """
    try:
        files = importlib.metadata.files(ERD_DISTRIBUTION) or []
    except importlib.metadata.PackageNotFoundError:
        return None
    marker = "/share/example-robot-data/robots/"
    for f in files:
        text = str(f).replace("\\", "/")
        if marker in text and text.endswith(".urdf"):
            located = Path(str(f.locate()))
            parts = located.as_posix()
            root = Path(parts[: parts.index(marker) + len(marker) - 1])
            if root.is_dir():
                return root
    return None


def _erd_missing(name: str) -> ModelError:
    return ModelError(
        f"robot {name!r} is a robot of the example-robot-data package, which is not installed; "
        f'install it with `pip install example-robot-data` (or the extra: `pip install "wbc[robots]"`)'
    )


def _external_spec(name: str) -> RobotSpec:
    """The catalog entry of ``"example-robot-data:NAME"`` (a loader name or a URDF path)."""
    rest = name[len(ERD) + 1 :]
    entry = EXTERNAL_ROBOTS.get(rest)
    if entry is None and not rest.endswith(".urdf"):
        valid = [f"{ERD}:{n}" for n in EXTERNAL_ROBOTS] + [f"{ERD}:DIR/.../FILE.urdf"]
        raise UnknownRobotError(name, valid)
    root = erd_robots_dir()
    if root is None:
        raise _erd_missing(name)
    if entry is None:
        urdf = (root / rest).resolve()
        if root.resolve() not in urdf.parents or not urdf.is_file():
            raise ModelError(
                f"robot {name!r}: no URDF {rest!r} under example-robot-data's robots folder "
                f"{str(root)!r}; the URDFs there are: {', '.join(erd_urdfs()[:80])}"
            )
        free_flyer, end_effector, description = erd_floats(rest), None, f"example-robot-data {rest}"
    else:
        urdf = root / entry.path
        free_flyer, end_effector = entry.free_flyer, entry.end_effector
        description = f"example-robot-data {entry.path}"
    return RobotSpec(
        name=name,
        urdf=urdf,
        free_flyer=free_flyer,
        unactuated=(),
        end_effector=end_effector,
        task_axes="linear",
        description=description,
        source=ERD,
    )


def erd_urdfs() -> list[str]:
    """Paths (under the ``robots/`` folder) of every URDF of the installed example-robot-data,
    sorted; ``[]`` when the package is not installed."""
    root = erd_robots_dir()
    if root is None:
        return []
    return sorted(p.relative_to(root).as_posix() for p in root.glob("*/*/*.urdf"))


def is_known_robot(name: str) -> bool:
    """True when ``name`` is a shipped robot or spelled ``"example-robot-data:..."``."""
    return isinstance(name, str) and (name in ROBOTS or name.startswith(f"{ERD}:"))


def robot_spec(name: str) -> RobotSpec:
    """The catalog entry of a robot known by name: a shipped robot (``"space_arm"``) or a robot
    of example-robot-data (``"example-robot-data:talos"``, or
    ``"example-robot-data:talos_data/robots/talos_full_v2.urdf"``).

    Raises:
        UnknownRobotError: ``name`` is neither (the message lists the valid names).
        ModelError: an example-robot-data robot when that package is not installed (the message
            says how to install it), or a path that is not one of its URDFs.
    """
    if isinstance(name, str) and name.startswith(f"{ERD}:"):
        return _external_spec(name)
    try:
        return ROBOTS[name]
    except (KeyError, TypeError):
        valid = sorted(ROBOTS) + [f"{ERD}:{n}" for n in EXTERNAL_ROBOTS]
        raise UnknownRobotError(str(name), valid) from None


def load_robot(
    name: str,
    *,
    free_flyer: bool | None = None,
    unactuated: tuple[str, ...] | None = None,
    gravity: bool = True,
    allow_invalid_inertia: bool = False,
) -> Robot:
    """A robot known by name, loaded: ``load_robot("space_arm")``,
    ``load_robot("example-robot-data:panda")``.

    Args:
        name: a shipped robot or ``"example-robot-data:NAME"`` (see :func:`robot_spec`).
        free_flyer: override the catalog's choice of a free-flyer root.
        unactuated: override the catalog's passive joints (besides the free flyer).
        gravity, allow_invalid_inertia: as in :meth:`wbc.Robot.from_urdf`.

    Returns:
        The :class:`wbc.Robot`, its torque limits the URDF efforts; ``robot.name`` is ``name``.

    Raises:
        UnknownRobotError, ModelError: as :func:`robot_spec` and :meth:`wbc.Robot.from_urdf`.
    """
    spec = robot_spec(name)
    robot = Robot.from_urdf(
        spec.urdf,
        free_flyer=spec.free_flyer if free_flyer is None else bool(free_flyer),
        unactuated=spec.unactuated if unactuated is None else tuple(unactuated),
        gravity=gravity,
        allow_invalid_inertia=allow_invalid_inertia,
    )
    robot.name = spec.name
    return robot


def _load_model(spec: RobotSpec) -> pin.Model:
    if spec.source == ERD and erd_robots_dir() is None:
        raise _erd_missing(spec.name)
    if not spec.urdf.is_file():
        raise ModelError(f"URDF of robot {spec.name!r} not found at {str(spec.urdf)!r}")
    try:
        text = spec.urdf.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelError(f"cannot read URDF of robot {spec.name!r}: {exc}") from exc
    return build_model(text, str(spec.urdf), spec.free_flyer)


def robot_summary(name: str) -> dict:
    """Sizes and mass of a robot known by name, computed by loading its URDF with Pinocchio
    (a few milliseconds; no checks of the model).

    Returns:
        ``{"name", "nq", "nv", "actuated", "mass_kg", "end_effector", "free_flyer"}`` where
        ``actuated = nv - 6 * free_flyer - (DoFs of the unactuated joints)`` and ``mass_kg`` is
        ``pin.computeTotalMass``.

    Raises:
        UnknownRobotError: ``name`` is not a known robot.
        ModelError: the URDF file is missing or cannot be parsed.
        UnknownJointError: a declared unactuated joint is not in the model.
    """
    spec = robot_spec(name)
    model = _load_model(spec)
    passive_dofs = 6 if spec.free_flyer else 0
    moving = [model.names[j] for j in range(1, model.njoints) if model.nvs[j] > 0]
    for joint in spec.unactuated:
        if joint not in moving:
            raise UnknownJointError(joint, moving)
        passive_dofs += model.nvs[model.getJointId(joint)]
    return {
        "name": spec.name,
        "nq": model.nq,
        "nv": model.nv,
        "actuated": model.nv - passive_dofs,
        "mass_kg": float(pin.computeTotalMass(model)),
        "end_effector": spec.end_effector,
        "free_flyer": spec.free_flyer,
    }
