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
from collections.abc import Iterable, Sequence

import numpy as np
import pinocchio as pin

from wbc.exceptions import InvalidInputError, ScenarioError
from wbc.model.contacts import Contact, as_contacts
from wbc.model.robot import Robot
from wbc.sim.joint_limits import JointLimitMonitor, LimitViolations
from wbc.sim.mujoco_model import (
    CONTACT_SUBSTEPS,
    POINT_RADIUS,
    SOLE_THICKNESS,
    ContactGeometry,
    MujocoSettings,
    StateMap,
    build_mujoco_model,
    require_mujoco,
)

try:  # a runtime dependency; imported lazily so that a broken install names the fix
    import mujoco
except ImportError:  # pragma: no cover - mujoco is in the project's dependencies
    mujoco = None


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
        mj = require_mujoco()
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
    out = {"mujoco.version": require_mujoco().__version__}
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
