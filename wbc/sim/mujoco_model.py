"""The MuJoCo model of a wbc robot: its URDF compiled by MuJoCo with the robot's own inertias, the
passive joints unactuated, the contacts as welds (surfaces, grasps) or points on soles, and the map
between Pinocchio's and MuJoCo's state vectors (:class:`StateMap`); the settings of the simulation
(:class:`MujocoSettings`). :mod:`wbc.sim.mujoco_plant` steps it.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import asdict, dataclass

import numpy as np
import pinocchio as pin

from wbc.exceptions import InvalidInputError, ModelError
from wbc.model.contacts import Contact, as_contacts
from wbc.model.robot import Robot

try:  # a runtime dependency; imported lazily so that a broken install names the fix
    import mujoco
except ImportError:  # pragma: no cover - mujoco is in the project's dependencies
    mujoco = None


SOLE_THICKNESS = 0.01
"""Height of the box that represents a surface contact's sole, m (its bottom face is the sole)."""

POINT_RADIUS = 0.005
"""Radius of the sphere that represents a point contact, m (it touches the frame origin)."""

CONTACT_SUBSTEPS = 4
"""MuJoCo steps per control step with contacts (dt = 1 ms: 0.25 ms substeps)."""

_COMPILER = (
    '<mujoco><compiler discardvisual="true" fusestatic="true" balanceinertia="false" '
    'inertiafromgeom="false" strippath="false" angle="radian"/></mujoco>'
)


def require_mujoco():
    """The ``mujoco`` module, or a :class:`~wbc.exceptions.ModelError` with the install command."""
    if mujoco is None:  # pragma: no cover
        raise ModelError("the MuJoCo plant needs the 'mujoco' package: pip install mujoco")
    return mujoco


@dataclass(frozen=True)
class MujocoSettings:
    """How the MuJoCo model is integrated and its contacts solved (recorded in the metadata).

    Attributes:
        integrator: ``"rk4"`` or ``"implicitfast"`` (MuJoCo's names).
        substeps: MuJoCo steps per control step.
        timestep: MuJoCo's step, s (= dt / substeps).
        cone: ``"elliptic"`` or ``"pyramidal"`` friction cones.
        solref: (time constant s, damping ratio) of the contacts.
        solimp: (d0, d_width, width m, midpoint, power) impedance of the contacts.
        noslip_iterations: iterations of the no-slip post-processing (0: off).
        solver_iterations, tolerance: MuJoCo's main constraint solver (Newton).
    """

    integrator: str
    substeps: int
    timestep: float
    cone: str = "elliptic"
    solref: tuple[float, float] = (0.0005, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.99, 0.999, 0.001, 0.5, 2.0)
    noslip_iterations: int = 20
    solver_iterations: int = 100
    tolerance: float = 1e-10

    @classmethod
    def for_dt(cls, dt: float, contacts: bool) -> MujocoSettings:
        """The defaults for a control step ``dt`` (s), with or without contacts."""
        if contacts:
            h = dt / CONTACT_SUBSTEPS
            return cls("implicitfast", CONTACT_SUBSTEPS, h, solref=(2.0 * h, 1.0))
        return cls("rk4", 1, dt, solref=(2.0 * dt, 1.0))

    def as_strings(self) -> dict[str, str]:
        """Flat string dictionary (for MCAP metadata)."""
        return {f"mujoco.{k}": repr(v) if not isinstance(v, str) else v for k, v in asdict(self).items()}


# ---------------------------------------------------------------- state convention


class StateMap:
    """Maps (q, v) and generalized forces between a :class:`Robot` and its MuJoCo model.

    Free flyer: quaternion ``xyzw`` (Pinocchio) ↔ ``wxyz`` (MuJoCo), linear velocity in base axes
    (Pinocchio) ↔ world axes (MuJoCo); angular velocity in base axes in both. Other joints: scalar
    joints matched by name.

    Raises:
        ModelError: a joint of the robot that MuJoCo's model does not have, or a joint type
            (planar, spherical, continuous) this map does not cover.
    """

    def __init__(self, robot: Robot, model):
        self.robot = robot
        pm = robot.model
        self.nq, self.nv = pm.nq, pm.nv
        self.free_flyer = robot.has_free_flyer
        q_pin, q_mj, v_pin, v_mj = [], [], [], []
        for j in range(1, pm.njoints):
            name, short = pm.names[j], pm.joints[j].shortname()
            if short == "JointModelFreeFlyer":
                if j != 1:
                    raise ModelError(f"free flyer {name!r} is not the root joint")
                continue
            if pm.nqs[j] != 1 or pm.nvs[j] != 1:
                raise ModelError(
                    f"joint {name!r} ({short}) has nq = {pm.nqs[j]}, nv = {pm.nvs[j]}: the MuJoCo plant "
                    "maps scalar (revolute, prismatic) joints and a free-flyer root only"
                )
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise ModelError(f"joint {name!r} of the robot is not in the MuJoCo model")
            q_pin.append(pm.idx_qs[j])
            v_pin.append(pm.idx_vs[j])
            q_mj.append(int(model.jnt_qposadr[jid]))
            v_mj.append(int(model.jnt_dofadr[jid]))
        expected = (pm.nq, pm.nv)
        if (model.nq, model.nv) != expected:
            raise ModelError(
                f"MuJoCo model has nq = {model.nq}, nv = {model.nv}; the robot has nq, nv = {expected}"
            )
        self.q_pin, self.q_mj = np.array(q_pin, dtype=int), np.array(q_mj, dtype=int)
        self.v_pin, self.v_mj = np.array(v_pin, dtype=int), np.array(v_mj, dtype=int)

    def to_mujoco(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(qpos, qvel) of the Pinocchio state (q, v)."""
        qpos, qvel = np.empty(self.nq), np.empty(self.nv)
        if self.free_flyer:
            qpos[0:3] = q[0:3]
            qpos[3] = q[6]
            qpos[4:7] = q[3:6]
            rot = pin.Quaternion(q[6], q[3], q[4], q[5]).normalized().toRotationMatrix()
            qvel[0:3] = rot @ v[0:3]
            qvel[3:6] = v[3:6]
        qpos[self.q_mj] = q[self.q_pin]
        qvel[self.v_mj] = v[self.v_pin]
        return qpos, qvel

    def from_mujoco(self, qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pinocchio (q, v) of the MuJoCo state (qpos, qvel)."""
        q, v = np.empty(self.nq), np.empty(self.nv)
        if self.free_flyer:
            q[0:3] = qpos[0:3]
            q[3:6] = qpos[4:7]
            q[6] = qpos[3]
            rot = pin.Quaternion(qpos[3], qpos[4], qpos[5], qpos[6]).normalized().toRotationMatrix()
            v[0:3] = rot.T @ qvel[0:3]
            v[3:6] = qvel[3:6]
        q[self.q_pin] = qpos[self.q_mj]
        v[self.v_pin] = qvel[self.v_mj]
        return q, v

    def force_to_mujoco(self, q: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """MuJoCo generalized force (dual of qvel) of a Pinocchio generalized force (dual of v)."""
        out = np.empty(self.nv)
        if self.free_flyer:
            rot = pin.Quaternion(q[6], q[3], q[4], q[5]).normalized().toRotationMatrix()
            out[0:3] = rot @ tau[0:3]
            out[3:6] = tau[3:6]
        out[self.v_mj] = tau[self.v_pin]
        return out


# ---------------------------------------------------------------- model


@dataclass(frozen=True)
class ContactGeometry:
    """Where a contact frame lives in the MuJoCo model.

    Attributes:
        contact: the contact.
        body: MuJoCo body id that carries the frame (its parent joint's body).
        placement: the frame in that body's coordinates (``pin.SE3``; the body frame is the
            Pinocchio joint frame).
        geom: id of the contact geom (-1 for a grasp).
        weld: id of the weld equality (grasp), else -1.
        site: id of the site at the contact frame.
    """

    contact: Contact
    body: int
    placement: pin.SE3
    geom: int
    weld: int
    site: int


def build_mujoco_model(
    robot: Robot,
    dt: float,
    contacts: Iterable[Contact] = (),
    q0: np.ndarray | None = None,
    settings: MujocoSettings | None = None,
):
    """Compile the MuJoCo model of ``robot`` (see the module docstring).

    Args:
        robot: a robot built from a URDF (``robot.urdf_text``).
        dt: control step, s.
        contacts: the scenario's contacts (floor, contact geometry, friction, welds).
        q0: configuration at which grasps are welded to the world (required with a grasp).
        settings: integration and contact settings (default :meth:`MujocoSettings.for_dt`).

    Returns:
        (mujoco.MjModel, list of :class:`ContactGeometry`, settings).

    Raises:
        ModelError: no URDF text, or MuJoCo's compiler refuses the URDF (its message included).
    """
    mj = require_mujoco()
    contacts = as_contacts(contacts)
    if not robot.urdf_text:
        raise ModelError("the MuJoCo plant builds the robot from its URDF: build it with Robot.from_urdf")
    settings = settings or MujocoSettings.for_dt(dt, bool(contacts))
    text, count = re.subn(r"(<robot\b[^>]*>)", r"\1" + _COMPILER, robot.urdf_text, count=1)
    if not count:
        raise ModelError("the robot's URDF has no <robot> element")
    try:
        spec = mj.MjSpec.from_string(text)
    except Exception as exc:  # MuJoCo raises ValueError with the parser's message
        raise ModelError(f"MuJoCo cannot parse the URDF of {robot.name!r}: {exc}") from exc
    pm = robot.model
    root = spec.worldbody.first_body()
    if robot.has_free_flyer:
        if root is None:
            raise ModelError("the URDF has no root link for the free joint")
        root.add_freejoint(name="root_joint")
    spec.option.timestep = settings.timestep
    spec.option.gravity = np.asarray(pm.gravity.linear, dtype=float)
    spec.option.integrator = {
        "rk4": mj.mjtIntegrator.mjINT_RK4,
        "implicitfast": mj.mjtIntegrator.mjINT_IMPLICITFAST,
    }[settings.integrator]
    spec.option.cone = {"elliptic": mj.mjtCone.mjCONE_ELLIPTIC, "pyramidal": mj.mjtCone.mjCONE_PYRAMIDAL}[
        settings.cone
    ]
    spec.option.solver = mj.mjtSolver.mjSOL_NEWTON
    spec.option.iterations = settings.solver_iterations
    spec.option.tolerance = settings.tolerance
    spec.option.noslip_iterations = settings.noslip_iterations if contacts else 0
    # robot geometry collides with the floor only (contype 1 / conaffinity 0 against 0 / 1)
    for geom in spec.geoms:
        geom.contype, geom.conaffinity, geom.priority = 1, 0, 0
    unilateral = [c for c in contacts if c.unilateral]
    if unilateral:
        floor = spec.worldbody.add_geom()
        floor.name = "floor"
        floor.type = mj.mjtGeom.mjGEOM_PLANE
        floor.size = [0.0, 0.0, 1.0]
        floor.contype, floor.conaffinity, floor.priority = 0, 1, 1
        floor.friction = [min(c.friction for c in unilateral), 0.0, 0.0]
        floor.condim = 3
    # actuators: one motor per actuated joint, clipped at the robot's limits
    lower, upper = robot.torque_lower, robot.torque_upper
    for i, name in enumerate(robot.actuated_joints):
        act = spec.add_actuator()
        act.name = f"motor_{name}"
        act.target = name
        act.trntype = mj.mjtTrn.mjTRN_JOINT
        act.gainprm[0] = 1.0
        if np.isfinite(lower[i]) and np.isfinite(upper[i]):
            act.ctrllimited = 1
            act.ctrlrange = [float(lower[i]), float(upper[i])]
        else:
            act.ctrllimited = 0
    # contact geometry on the body of each contact frame's parent joint
    bodies = {}
    for j in range(1, pm.njoints):
        body = _body_of_joint(spec, pm.names[j], j, robot)
        bodies[j] = body
    planned = []
    data0 = pm.createData()
    if q0 is not None:
        pin.framesForwardKinematics(pm, data0, robot.check_configuration(q0))
    for c in contacts:
        fid = robot.frame_id(c.frame)
        frame = pm.frames[fid]
        body = bodies[frame.parentJoint]
        placement = frame.placement
        geom_name = weld_name = ""
        site = body.add_site()  # the contact frame itself: MuJoCo computes its pose every step
        site.name = f"frame_{c.frame}"
        site.pos = placement.translation
        quat = pin.Quaternion(placement.rotation)
        site.quat = [quat.w, quat.x, quat.y, quat.z]
        if c.kind in ("surface", "point"):
            geom = body.add_geom()
            geom.name = geom_name = f"contact_{c.frame}"
            if c.kind == "surface":
                geom.type = mj.mjtGeom.mjGEOM_BOX
                geom.size = [c.half_length, c.half_width, 0.5 * SOLE_THICKNESS]
                offset = np.array([0.0, 0.0, 0.5 * SOLE_THICKNESS])
            else:
                geom.type = mj.mjtGeom.mjGEOM_SPHERE
                geom.size = [POINT_RADIUS, 0.0, 0.0]
                offset = np.array([0.0, 0.0, POINT_RADIUS])
            geom.pos = placement.translation + placement.rotation @ offset
            quat = pin.Quaternion(placement.rotation)
            geom.quat = [quat.w, quat.x, quat.y, quat.z]
            geom.contype, geom.conaffinity, geom.priority = 1, 0, 2
            geom.friction = [c.friction, 0.0, 0.0]
            geom.condim = 3
            geom.mass = 0.0
            geom.density = 0.0
        else:  # grasp: a weld of the frame to the world where it is at q0
            if q0 is None:
                raise InvalidInputError(f"grasp contact {c.frame!r} needs q0 (where it is welded)")
            anchor = data0.oMf[fid]
            wsite = spec.worldbody.add_site()
            wsite.name = f"anchor_{c.frame}"
            wsite.pos = anchor.translation
            aq = pin.Quaternion(anchor.rotation)
            wsite.quat = [aq.w, aq.x, aq.y, aq.z]
            eq = spec.add_equality()
            eq.name = weld_name = f"weld_{c.frame}"
            eq.type = mj.mjtEq.mjEQ_WELD
            eq.objtype = mj.mjtObj.mjOBJ_SITE
            eq.name1, eq.name2 = site.name, wsite.name
            eq.solref = list(settings.solref)
            eq.solimp = list(settings.solimp)
        planned.append((c, body.name, placement, geom_name, weld_name))
    for joint in spec.joints:  # joint limits: as stiff as the contacts
        joint.solref_limit = list(settings.solref)
        joint.solimp_limit = list(settings.solimp)
    for geom in spec.geoms:
        geom.solref = list(settings.solref)
        geom.solimp = list(settings.solimp)
    try:
        model = spec.compile()
    except Exception as exc:
        raise ModelError(f"MuJoCo cannot compile the model of {robot.name!r}: {exc}") from exc
    _copy_inertias(robot, model)
    out = []
    for c, body_name, placement, geom_name, weld_name in planned:
        out.append(
            ContactGeometry(
                c,
                mj.mj_name2id(model, mj.mjtObj.mjOBJ_BODY, body_name),
                placement,
                mj.mj_name2id(model, mj.mjtObj.mjOBJ_GEOM, geom_name) if geom_name else -1,
                mj.mj_name2id(model, mj.mjtObj.mjOBJ_EQUALITY, weld_name) if weld_name else -1,
                mj.mj_name2id(model, mj.mjtObj.mjOBJ_SITE, f"frame_{c.frame}"),
            )
        )
    return model, out, settings


def _copy_inertias(robot: Robot, model) -> None:
    """Give each MuJoCo body the inertia of the Pinocchio body it is: mass, centre of mass and
    principal axes and moments of the joint's (fused) body, from ``robot.model``. The URDF gives
    both compilers the same values; this also carries a model that was changed after it was read
    (a scenario's ``[model_error]`` plant, ``[model] base_mass_scale``) into MuJoCo."""
    pm = robot.model
    for j in range(1, pm.njoints):
        name = "root_joint" if (j == 1 and robot.has_free_flyer) else pm.names[j]
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise ModelError(f"joint {pm.names[j]!r} of the robot is not in the MuJoCo model")
        body = int(model.jnt_bodyid[jid])
        inertia = pm.inertias[j]
        moments, axes = np.linalg.eigh(0.5 * (inertia.inertia + inertia.inertia.T))
        if np.linalg.det(axes) < 0:
            axes[:, 0] = -axes[:, 0]
        quat = pin.Quaternion(axes)
        model.body_mass[body] = inertia.mass
        model.body_ipos[body] = inertia.lever
        model.body_inertia[body] = np.maximum(moments, 0.0)
        model.body_iquat[body] = [quat.w, quat.x, quat.y, quat.z]
    mujoco.mj_setConst(model, mujoco.MjData(model))


def _body_of_joint(spec, joint_name: str, joint_id: int, robot: Robot):
    """The MjSpec body that a Pinocchio joint moves (its frame is the joint frame)."""
    if joint_id == 1 and robot.has_free_flyer:
        return spec.worldbody.first_body()
    for joint in spec.joints:
        if joint.name == joint_name:
            return joint.parent
    raise ModelError(f"joint {joint_name!r} of the robot is not in MuJoCo's model of the URDF")


# ---------------------------------------------------------------- plant
