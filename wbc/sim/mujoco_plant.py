"""MuJoCo as a second plant: the same robot, built from the same URDF by MuJoCo's own compiler.

The Pinocchio plants (:class:`wbc.sim.plant.Plant`, :class:`wbc.sim.contact_plant.ContactPlant`)
are our own simulators: contacts there are rigid, bilateral and anchored where they start, and
there is no floor and no joint limit. :class:`MujocoPlant` runs the same closed loop on physics
nobody here wrote: soft unilateral contacts with a floor that the soles can slip on and lift off,
joint limits and torque saturation at the actuators.

Model (:func:`build_mujoco_model`):

* the robot's URDF through ``mujoco.MjSpec.from_string`` with a ``<mujoco><compiler/></mujoco>``
  element: visual geometry discarded, inertias taken as written (``inertiafromgeom="false"``,
  ``balanceinertia="false"``: an invalid inertia is an error, not a correction), fixed links
  fused into their parents (``fusestatic``; Pinocchio merges them the same way);
* a free joint on the root body when the robot has a free flyer;
* a ``motor`` actuator on every actuated joint (gear 1, ``ctrlrange`` = the robot's torque limits:
  MuJoCo clips what is outside), generalized forces on the passive joints through
  ``qfrc_applied``; no damping, armature or friction loss the URDF does not ask for;
* joint limits from the URDF (MuJoCo's URDF compiler reads them);
* with ``[[contacts]]``: a floor plane at z = 0 when a contact is unilateral, a box of
  ``2·half_length × 2·half_width`` (and :data:`SOLE_THICKNESS`) whose bottom face is the sole
  frame's xy-plane for a surface contact, a sphere of :data:`POINT_RADIUS` touching the frame origin
  for a point contact, a weld to the world for a grasp; the URDF's collision geometry collides with
  the floor too. Robot geometry does not collide with itself (neither the controllers nor the
  Pinocchio plants model self-collision).

Friction: MuJoCo takes the friction of the geom of higher ``priority``. The contact geoms carry
their contact's μ (priority 2), the floor the smallest μ of the scenario's contacts (priority 1),
so the rest of the robot (its URDF collision geometry, priority 0) slides on the scenario's floor.

State convention (:class:`StateMap`, tested both ways): Pinocchio's free flyer is
``q = [x, y, z, qx, qy, qz, qw]``, ``v = [v_B, ω_B]`` (linear velocity of the base origin and
angular velocity, both in base axes); MuJoCo's free joint is ``qpos = [x, y, z, qw, qx, qy, qz]``,
``qvel = [v_W, ω_B]`` (the linear velocity in world axes). So ``v_W = R v_B`` (R the base
rotation), and a generalized force on the linear coordinates maps the same way. The other joints
are matched by name (their order can differ between the two compilers).

Integrators (:class:`MujocoSettings`): without contacts, RK4 with one substep per control step (the
order of the Pinocchio plant's RK4: the trajectories agree to the integrator's error); with
contacts, ``implicitfast`` with :data:`CONTACT_SUBSTEPS` substeps per control step (the contact
constraints are stiff; RK4 through contact events is not more accurate and costs four times more).
The torques are held over the control step (zero-order hold, as in the Pinocchio plants).

Contact parameters (see ``docs/mujoco.md``): elliptic friction cones (the true cone; the QP keeps
the forces in a pyramid inscribed in it), ``solref = (2·h, 1)`` with h the substep (the stiffest
time constant MuJoCo integrates stably, critically damped), ``solimp = (0.99, 0.999, 1 mm)``, and
the *no-slip* post-processing: MuJoCo's soft friction otherwise lets a loaded sole creep at a
velocity proportional to its tangential force even well inside the cone, which a real foot inside
its cone does not do.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass

import numpy as np
import pinocchio as pin

from wbc.exceptions import InvalidInputError, ModelError, ScenarioError
from wbc.model.contacts import Contact, as_contacts
from wbc.model.robot import Robot
from wbc.sim.joint_limits import JointLimitMonitor, LimitViolations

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


def _require_mujoco():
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
    mj = _require_mujoco()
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


class MujocoPlant:
    """The plant interface of :class:`wbc.sim.plant.Plant` / :class:`ContactPlant` on MuJoCo.

    ``step(q, v, tau)`` takes and returns the Pinocchio state (:class:`StateMap`), so every
    controller sees the same state whichever plant runs; ``tau`` is the full joint torque (nv,
    N or N·m), held for the control step: actuated joints through MuJoCo's motors (clipped at
    ``ctrlrange``), passive ones as applied generalized forces.

    With contacts it also gives what the run loop and the recorder read: :attr:`contact_forces`
    (MuJoCo's contact force on each contact frame's body, as a wrench at the frame origin in the
    frame's axes: the convention of the controllers' λ), :meth:`cone_violation`,
    :meth:`constraint_error`, and per contact frame the slip (horizontal displacement from the start,
    m) and lift-off (height of the frame origin above the floor, m; < 0: penetration).

    Args:
        robot: the robot (built from a URDF).
        dt: control step, s.
        contacts: the contacts (frames of ``robot``).
        q0: initial configuration (the start of slip, the anchor of grasps).
        settings: MuJoCo settings (default :meth:`MujocoSettings.for_dt`).
    """

    name = "mujoco"

    def __init__(
        self,
        robot: Robot,
        dt: float,
        contacts: Iterable[Contact] = (),
        q0: np.ndarray | None = None,
        settings: MujocoSettings | None = None,
    ):
        mj = _require_mujoco()
        dt = float(dt)
        if not (dt > 0 and math.isfinite(dt)):
            raise InvalidInputError(f"dt must be a finite number > 0 (s), got {dt!r}")
        self.robot, self.dt = robot, dt
        self.contacts = as_contacts(contacts)
        self.joint_limits = JointLimitMonitor(robot.model)
        if self.contacts and q0 is None:
            q0 = robot.neutral()
        self.mjmodel, self.geometry, self.settings = build_mujoco_model(
            robot, dt, self.contacts, q0, settings
        )
        self.mjdata = mj.MjData(self.mjmodel)
        self.map = StateMap(robot, self.mjmodel)
        self.substeps = self.settings.substeps
        self._pdata = robot.model.createData()
        act = [
            mj.mj_name2id(self.mjmodel, mj.mjtObj.mjOBJ_ACTUATOR, f"motor_{n}") for n in robot.actuated_joints
        ]
        self._act = np.array(act, dtype=int)
        self._passive = np.array(robot.passive_dofs, dtype=int)
        self._actuated = np.array(robot.actuated_dofs, dtype=int)
        self.nc = sum(c.dim for c in self.contacts)
        self._forces = np.full(self.nc, np.nan)
        self._fids = [robot.frame_id(c.frame) for c in self.contacts]
        self._kin = robot.model.createData()
        self._start = None
        self._q = None
        if q0 is not None:
            self._set_start(robot.check_configuration(q0))
        # the unilateral contacts, read in one batch from cfrc_ext (the bodies touching the floor)
        self._cols = np.cumsum([0] + [c.dim for c in self.contacts])[:-1].tolist()
        touch = [i for i, g in enumerate(self.geometry) if g.weld < 0]
        self._touch = np.array(touch, dtype=int)
        self._touch_body = np.array([self.geometry[i].body for i in touch], dtype=int)
        self._touch_root = np.asarray(self.mjmodel.body_rootid)[self._touch_body]
        self._touch_site = np.array([self.geometry[i].site for i in touch], dtype=int)
        self._touch_dim_list = [self.contacts[i].dim for i in touch]
        self._uniform = len(set(self._touch_dim_list)) <= 1
        self._touch_dims = self._touch_dim_list[0] if touch else 0
        self._touch_cols = (
            np.concatenate(
                [np.arange(self._cols[i], self._cols[i] + self.contacts[i].dim) for i in touch]
            ).astype(int)
            if touch
            else np.zeros(0, dtype=int)
        )

    def limit_violations(self, q: np.ndarray, v: np.ndarray) -> LimitViolations:
        """The joints of the state (q, v) outside their URDF position and velocity limits, counted
        in the Pinocchio state as :meth:`wbc.sim.plant.Plant.limit_violations` (MuJoCo's own
        joint limits, where the model has them, push back; this counts what remains)."""
        return self.joint_limits.check(q, v)

    # ------------------------------------------------------------------ state
    def _set_start(self, q0: np.ndarray) -> None:
        pin.framesForwardKinematics(self.robot.model, self._kin, q0)
        self._start = np.array([self._kin.oMf[f].translation.copy() for f in self._fids]).reshape(-1, 3)
        self._q = q0.copy()

    def set_state(self, q: np.ndarray, v: np.ndarray) -> None:
        """Put MuJoCo in the Pinocchio state (q, v) and run its forward pass."""
        qpos, qvel = self.map.to_mujoco(q, v)
        d = self.mjdata
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mujoco.mj_forward(self.mjmodel, d)

    # ------------------------------------------------------------------ dynamics
    def step(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance (q, v) by dt under the full joint torque ``tau`` (nv; zero-order hold).

        :attr:`contact_forces` becomes MuJoCo's contact force at the start of the step (the
        constraint forces of the forward pass at (q, v, τ)), as in the Pinocchio contact plant.
        """
        m, d = self.mjmodel, self.mjdata
        qpos, qvel = self.map.to_mujoco(q, v)
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        d.ctrl[self._act] = tau[self._actuated]
        if self._passive.size:
            full = np.zeros(self.robot.nv)
            full[self._passive] = tau[self._passive]
            d.qfrc_applied[:] = self.map.force_to_mujoco(q, full)
        if self.contacts:
            if self._start is None:
                self._set_start(q)
            # after mj_step, MuJoCo's contacts, constraint forces and body poses are those of the
            # forward pass at the start of the step (only qpos, qvel and time have moved on)
            mujoco.mj_step(m, d, 1)
            self._read_forces(q)
            if self.substeps > 1:
                mujoco.mj_step(m, d, self.substeps - 1)
        else:
            mujoco.mj_step(m, d, self.substeps)
        q_next, v_next = self.map.from_mujoco(d.qpos, d.qvel)
        self._q = q_next
        return q_next, v_next

    def _read_forces(self, q: np.ndarray) -> None:
        """The external wrench MuJoCo's contacts put on each contact frame's body (``cfrc_ext``:
        every contact point of that body, about the subtree's centre of mass, world axes) moved to
        the frame origin and turned into the frame's axes (the environment on the robot); a
        grasp's weld force through the frame Jacobian."""
        m, d = self.mjmodel, self.mjdata
        out = np.zeros(self.nc)
        if self._touch.size:
            mujoco.mj_rnePostConstraint(m, d)
            wrench = d.cfrc_ext[self._touch_body]  # (k, 6): [moment about the subtree CoM; force]
            f = wrench[:, 3:]
            r = d.subtree_com[self._touch_root] - d.site_xpos[self._touch_site]
            moment = wrench[:, :3] + np.stack(
                [
                    r[:, 1] * f[:, 2] - r[:, 2] * f[:, 1],
                    r[:, 2] * f[:, 0] - r[:, 0] * f[:, 2],
                    r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0],
                ],
                axis=1,
            )
            rot = d.site_xmat[self._touch_site].reshape(-1, 3, 3)  # frame axes in the world (columns)
            local = np.concatenate(
                [np.einsum("kji,kj->ki", rot, f), np.einsum("kji,kj->ki", rot, moment)], axis=1
            )
            out[self._touch_cols] = (
                local[:, : self._touch_dims].ravel()
                if self._uniform
                else np.concatenate([local[i, :dim] for i, dim in enumerate(self._touch_dim_list)])
            )
        for i, g in enumerate(self.geometry):
            if g.weld >= 0:
                col = self._cols[i]
                out[col : col + g.contact.dim] = self._weld_wrench(g, q)[: g.contact.dim]
        self._forces = out

    def _weld_wrench(self, g: ContactGeometry, q: np.ndarray) -> np.ndarray:
        """The weld's constraint wrench at the grasp frame, in its axes: the w with J_fᵀ w equal to
        the generalized force of the weld's constraint rows (J_f the frame's LOCAL Jacobian)."""
        m, d = self.mjmodel, self.mjdata
        rows = [
            r
            for r in range(d.nefc)
            if d.efc_type[r] == mujoco.mjtConstraint.mjCNSTR_EQUALITY and d.efc_id[r] == g.weld
        ]
        if not rows:
            return np.zeros(6)
        vec = np.zeros(d.nefc)
        vec[rows] = d.efc_force[rows]
        qfrc = np.zeros(m.nv)  # MuJoCo's generalized force of the weld (dual of qvel)
        mujoco.mj_mulJacTVec(m, d, qfrc, vec)
        # back to Pinocchio's dual of v: f_B = Rᵀ f_W on the free flyer's linear coordinates
        tau = np.empty(self.robot.nv)
        tau[self.map.v_pin] = qfrc[self.map.v_mj]
        if self.map.free_flyer:
            rot = pin.Quaternion(q[6], q[3], q[4], q[5]).normalized().toRotationMatrix()
            tau[0:3] = rot.T @ qfrc[0:3]
            tau[3:6] = qfrc[3:6]
        pm = self.robot.model
        pin.computeJointJacobians(pm, self._pdata, q)
        pin.updateFramePlacements(pm, self._pdata)
        jf = pin.getFrameJacobian(pm, self._pdata, self.robot.frame_id(g.contact.frame), pin.LOCAL)
        return np.linalg.lstsq(jf.T, tau, rcond=None)[0]

    # ------------------------------------------------------------------ contact read-outs
    @property
    def contact_forces(self) -> np.ndarray:
        """Stacked MuJoCo contact wrench per contact frame at the start of the last step (N, N·m;
        NaN before the first step), each ``[force; moment]`` at the frame origin in its axes."""
        return self._forces.copy()

    def forces_by_contact(self) -> dict[str, np.ndarray]:
        """:attr:`contact_forces` split per contact, by frame name."""
        out, col = {}, 0
        for c in self.contacts:
            out[c.frame] = self._forces[col : col + c.dim].copy()
            col += c.dim
        return out

    def cone_violation(self) -> float:
        """Largest violation of the linearised friction and CoP constraints by MuJoCo's forces of the
        last step, N (a lifted contact has zero force and no violation; NaN before a step)."""
        if not self.contacts:
            return 0.0
        out, col = 0.0, 0
        for c in self.contacts:
            lam = self._forces[col : col + c.dim]
            if c.unilateral and not np.any(lam):
                col += c.dim
                continue  # lifted off: no force, nothing to violate (the min-normal row is the QP's)
            out = max(out, c.violation(lam))
            col += c.dim
        return out if np.isfinite(self._forces).all() else float("nan")

    def contact_motion(self, q: np.ndarray | None = None) -> np.ndarray:
        """Per contact (rows): slip, the horizontal distance of the frame origin from where it started
        (m), and lift-off, its height above the floor z = 0 (m; < 0: MuJoCo's soft contact
        penetrates) — at q (default: the state after the last step)."""
        q = self._q if q is None else q
        out = np.zeros((len(self.contacts), 2))
        if not self.contacts or q is None:
            return out
        pin.framesForwardKinematics(self.robot.model, self._kin, q)
        for i, f in enumerate(self._fids):
            p = self._kin.oMf[f].translation
            out[i, 0] = math.hypot(p[0] - self._start[i, 0], p[1] - self._start[i, 1])
            out[i, 1] = p[2]
        return out

    def drift(self, q: np.ndarray | None = None) -> np.ndarray:
        """Per contact: (distance of the frame origin from where it started, m; 0). The MuJoCo contacts
        are not anchored: this is how far each frame moved (slip and lift together)."""
        q = self._q if q is None else q
        out = np.zeros((len(self.contacts), 2))
        if not self.contacts or q is None:
            return out
        pin.framesForwardKinematics(self.robot.model, self._kin, q)
        for i, f in enumerate(self._fids):
            out[i, 0] = np.linalg.norm(self._kin.oMf[f].translation - self._start[i])
        return out

    def constraint_error(self, q: np.ndarray | None = None) -> tuple[float, float]:
        """Largest (displacement of a contact frame from its start, m; 0) at q (see :meth:`drift`)."""
        d = self.drift(q)
        return (float(d[:, 0].max()), 0.0) if d.size else (0.0, 0.0)

    # ------------------------------------------------------------------ energy
    def momentum(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Centroidal momentum [linear (kg·m/s); angular about the CoM (kg·m²/s)], world axes."""
        h = pin.computeCentroidalMomentum(self.robot.model, self._pdata, q, v)
        return np.concatenate([h.linear, h.angular])

    def kinetic_energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """Kinetic energy, J."""
        return float(pin.computeKineticEnergy(self.robot.model, self._pdata, q, v))

    def momentum_and_energy(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, float]:
        """(:meth:`momentum`, :meth:`kinetic_energy`) with one forward kinematics pass."""
        model, data = self.robot.model, self._pdata
        h = pin.computeCentroidalMomentum(model, data, q, v).vector.copy()
        return h, float(pin.computeKineticEnergy(model, data))

    def metadata(self) -> dict[str, str]:
        """The plant and its settings, as strings (for the recording's metadata)."""
        return {"plant": self.name, **_settings_metadata(self.settings, self.contacts)}


def build_mujoco_plant(robot: Robot, scenario, q0: np.ndarray) -> MujocoPlant:
    """The :class:`MujocoPlant` of a scenario (its dt and contacts), started at q0.

    Raises:
        ScenarioError: ``integrator = "semi_implicit_euler"`` (a Pinocchio-plant setting; MuJoCo's
            integrator is chosen by :class:`MujocoSettings`) is not silently ignored.
        ModelError: MuJoCo's compiler refuses the robot.
    """
    if scenario.integrator != "rk4":
        raise ScenarioError(
            f"integrator = {scenario.integrator!r} is a setting of the Pinocchio plant; with "
            'plant = "mujoco" the integrator is MuJoCo\'s (RK4 without contacts, implicitfast with '
            "substeps with contacts): remove the key",
            path=scenario.source,
            key="integrator",
        )
    return MujocoPlant(robot, scenario.dt, scenario.contacts, q0)


def plant_metadata(scenario) -> dict[str, str]:
    """The MuJoCo plant's settings for a scenario, as strings (the recording's ``plant`` record)."""
    return _settings_metadata(MujocoSettings.for_dt(scenario.dt, bool(scenario.contacts)), scenario.contacts)


def _settings_metadata(settings: MujocoSettings, contacts: Sequence[Contact]) -> dict[str, str]:
    out = {"mujoco.version": _require_mujoco().__version__}
    out.update(settings.as_strings())
    out["mujoco.sole_thickness"] = repr(SOLE_THICKNESS)
    out["mujoco.point_radius"] = repr(POINT_RADIUS)
    unilateral = [c.friction for c in contacts if c.unilateral]
    if unilateral:
        out["mujoco.floor_friction"] = repr(min(unilateral))
    return out


__all__: Sequence[str] = (
    "MujocoPlant",
    "MujocoSettings",
    "StateMap",
    "ContactGeometry",
    "build_mujoco_model",
    "build_mujoco_plant",
    "plant_metadata",
    "SOLE_THICKNESS",
    "POINT_RADIUS",
    "CONTACT_SUBSTEPS",
)
