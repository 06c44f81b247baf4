"""Simulation of a robot held by rigid contacts: Pinocchio's constrained forward dynamics.

:class:`ContactPlant` is the :class:`wbc.sim.run.Plant` of a robot whose contact frames
(:class:`wbc.model.contacts.Contact`) are anchored to the world where they are at the initial
configuration q0. Its acceleration solves the KKT system of the rigidly constrained dynamics

    M q̈ + h = τ + J_cᵀ λ,        J_c q̈ + J̇_c v = −K_p e − K_d J_c v,

with ``pin.constraintDynamics`` (one ``pin.RigidConstraintModel`` per contact: ``CONTACT_6D`` for
surface and grasp contacts, ``CONTACT_3D`` for point contacts; joint 1 = the frame's parent joint
at the frame's placement, joint 2 = the universe at the anchor; ``LOCAL`` reference frame). The
right-hand side is Baumgarte's stabilisation: e is the drift of the contact frame from its anchor
(``log6(anchor⁻¹ · oMf)`` for 6-D contacts, the position offset in the frame's axes for point
contacts), so a drift decays like a critically damped oscillator when K_d = 2 √K_p. The rows of a
6-D contact constrain the spatial acceleration of the frame, those of a point contact the classical
acceleration of its origin.

λ is what :mod:`wbc.model.contacts` calls the contact force: the force (and moment about the frame
origin) that the environment exerts on the robot, in the contact frame's axes, ``[force; moment]``,
stacked in the order of the contacts. It is Pinocchio's ``data.lambda_c`` as is (checked against a
hand-built KKT solve in the tests: a sole under a robot standing in gravity gets λ_z > 0).

The contacts are bilateral and never slip: the plant holds them whatever the force, and reports
(:meth:`ContactPlant.cone_violation`) how far the forces of the last step were outside each
contact's linearised friction cone and centre-of-pressure limits. The integrator (RK4 on SE(3), or
semi-implicit Euler) is the one of :class:`Plant`: the constrained acceleration is just another
function of (q, v, τ).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
import pinocchio as pin

from wbc.dynamics.contact_terms import RedundantContactsError
from wbc.exceptions import InvalidInputError, ScenarioError, UnknownFrameError, WbcError
from wbc.model.contacts import Contact, as_contacts
from wbc.model.robot import Robot
from wbc.sim.plant import Plant, initial_state
from wbc.sim.scenario import DEFAULT_BAUMGARTE, INTEGRATORS, Scenario, contact_line
from wbc.util.validation import as_positive, short_repr

RANK_TOLERANCE = 1e-9
"""Smallest singular value of J_c, relative to the largest, for the contacts to count as
independent."""


class ContactRankError(RedundantContactsError):
    """The contact constraints are not independent: the stacked contact Jacobian J_c has rank below
    its number of rows, so the contact forces are not determined (e.g. a 6-D grasp on a 3-joint
    fixed-base arm, two contacts on the same rigid body). The plant's form of
    :class:`wbc.dynamics.contact_terms.RedundantContactsError` (catch that one for both); the message says
    whether it happened at the initial configuration or during the run.

    Attributes:
        rank: numerical rank of J_c.
        rows, required: rows of J_c (3 per point contact, 6 per surface or grasp contact).
        condition_number: ratio of its largest to its smallest singular value.
    """

    def __init__(self, rank: int, rows: int, condition_number: float, frames: Sequence[str], where: str):
        self.rank, self.rows, self.required, self.condition_number = rank, rows, rows, condition_number
        Exception.__init__(
            self,
            f"the contact Jacobian of {list(frames)} has rank {rank} < {rows} rows (condition "
            f"number {condition_number:.3g}) {where}: the contacts over-constrain the robot and "
            "their forces are not determined; use fewer contacts, point instead of surface "
            "contacts, or a configuration away from the singularity",
        )


def check_contact_frames(robot: Robot, contacts: Iterable[Contact], scenario: Scenario | None = None) -> None:
    """Check that every contact frame exists in the robot and moves with it.

    Raises:
        ScenarioError: (with ``scenario``) an unknown frame, with the valid frame names, the file and
            the line of the contact; or a frame fixed to the world (it cannot be a contact).
        UnknownFrameError: (without ``scenario``) an unknown frame, with the valid frame names.
        InvalidInputError: (without ``scenario``) a frame fixed to the world.
    """
    for i, contact in enumerate(as_contacts(contacts)):
        model = robot.model
        try:
            fid, unknown = robot.frame_id(contact.frame), None
        except UnknownFrameError as exc:
            fid, unknown = None, exc
        known = unknown is None
        fixed = known and model.frames[fid].parentJoint == 0
        if known and not fixed:
            continue
        if known:
            message = (
                f"contact frame {contact.frame!r} is fixed to the world (its parent joint is "
                "the universe): it cannot be held by the environment"
            )
        else:
            message = str(unknown)
        if scenario is None:
            if known:
                raise InvalidInputError(message)
            raise unknown
        raise ScenarioError(
            f"contacts[{i}].frame: {message}",
            path=scenario.source,
            key=f"contacts[{i}].frame",
            line=contact_line(scenario.toml_text, i, "frame"),
        )


def contact_jacobian(
    robot: Robot, contacts: Sequence[Contact], q: np.ndarray, data: pin.Data | None = None
) -> np.ndarray:
    """Stacked contact Jacobian J_c (Σ dim × nv) at q: the ``LOCAL`` frame Jacobians, 3 linear rows
    for a point contact and all 6 for the others (the rows of :mod:`wbc.model.contacts`)."""
    model = robot.model
    data = model.createData() if data is None else data
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    rows = []
    for c in contacts:
        jac = pin.getFrameJacobian(model, data, robot.frame_id(c.frame), pin.LOCAL)
        rows.append(jac[: c.dim])
    return np.vstack(rows) if rows else np.zeros((0, model.nv))


def static_torques(robot: Robot, contacts: Sequence[Contact], q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Torques and contact forces that hold the robot still at q: the least-squares (minimum-norm)
    solution of Sᵀ Γ_a + J_cᵀ λ = g(q) (gravity, v = 0).

    Returns:
        (τ, λ): the full joint torque τ = Sᵀ Γ_a (nv; N or N·m, zero on passive joints) and the
        stacked contact forces (N, N·m; the convention of :mod:`wbc.model.contacts`). The residual is zero
        when the contacts and actuators can balance gravity; when J_c has full row rank and
        q̈ = 0, λ is then the force the :class:`ContactPlant` returns for that τ.
    """
    contacts = as_contacts(contacts)
    model = robot.model
    data = model.createData()
    q = robot.check_configuration(q)
    g = pin.computeGeneralizedGravity(model, data, q)
    jc = contact_jacobian(robot, contacts, q, data)
    a = np.hstack([robot.selection.T, jc.T])
    x = np.linalg.lstsq(a, g, rcond=None)[0]
    k = robot.num_actuated
    return robot.full_torque(x[:k]), x[k:]


class ContactPlant(Plant):
    """A :class:`Plant` whose contact frames are rigidly held where they are at ``q0``.

    Args:
        robot: the robot.
        dt: time step, s.
        contacts: the contacts (:class:`wbc.model.contacts.Contact`; frames of ``robot``).
        q0: configuration at which the contact frames are anchored to the world.
        integrator: ``"rk4"`` (Runge–Kutta–Munthe-Kaas) or ``"semi_implicit_euler"``.
        baumgarte: (K_p in 1/s², K_d in 1/s) of the drift stabilisation, both ≥ 0. The default
            (2500, 100) is critically damped with a 20 ms time constant: a drift decays in ~0.1 s,
            and ω·dt = 0.05 at dt = 1 ms keeps both integrators stable.

    Raises:
        UnknownFrameError: a contact frame that is not in the model.
        InvalidInputError: a bad configuration, integrator or gain; a frame fixed to the world.
        ContactRankError: J_c(q0) has dependent rows.

    Attributes:
        contacts: the contacts, in the order of the stacked force λ.
        anchors: world placement of each contact frame at q0 (``pin.SE3``).
        nc: rows of λ (Σ dim).
    """

    def __init__(
        self,
        robot: Robot,
        dt: float,
        contacts: Iterable[Contact],
        q0: np.ndarray,
        integrator: str = "rk4",
        baumgarte: tuple[float, float] = DEFAULT_BAUMGARTE,
    ):
        if integrator not in INTEGRATORS:
            raise InvalidInputError(
                f"integrator must be one of {', '.join(INTEGRATORS)}, got {short_repr(integrator)}"
            )
        super().__init__(robot, as_positive(dt, "dt"), integrator)
        self.contacts = as_contacts(contacts)
        check_contact_frames(robot, self.contacts)
        try:
            kp, kd = baumgarte
        except (TypeError, ValueError):
            raise InvalidInputError(
                f"baumgarte must be a pair (kp, kd), got {short_repr(baumgarte)}"
            ) from None
        self.baumgarte = (
            as_positive(kp, "baumgarte kp", allow_zero=True),
            as_positive(kd, "baumgarte kd", allow_zero=True),
        )
        q0 = robot.check_configuration(q0)
        model = self.model
        self._cdata = model.createData()
        self._kin = model.createData()
        pin.framesForwardKinematics(model, self._kin, q0)
        self._fids = [robot.frame_id(c.frame) for c in self.contacts]
        self.anchors = tuple(self._kin.oMf[f].copy() for f in self._fids)
        self.nc = sum(c.dim for c in self.contacts)
        corrector = pin.BaumgarteCorrectorParameters(*self.baumgarte)
        models = []
        for c, fid, anchor in zip(self.contacts, self._fids, self.anchors, strict=True):
            frame = model.frames[fid]
            kind = pin.ContactType.CONTACT_3D if c.kind == "point" else pin.ContactType.CONTACT_6D
            cm = pin.RigidConstraintModel(
                kind, model, frame.parentJoint, frame.placement, 0, anchor, pin.ReferenceFrame.LOCAL
            )
            cm.name = c.frame
            cm.setBaumgarteCorrectorParameters(corrector)
            models.append(cm)
        self._models = pin.StdVec_RigidConstraintModel(models)
        self._datas = pin.StdVec_RigidConstraintData([cm.createData() for cm in models])
        if self.contacts:
            pin.initConstraintDynamics(model, self._cdata, self._models, self._datas)
        # exact KKT solve (J_c has full row rank, checked): no proximal iterations
        self._prox = pin.ProximalSettings(1e-12, 1e-12, 0.0, 1)
        self._check_rank(q0, "at the initial configuration")
        self._forces = np.full(self.nc, np.nan)
        self._capture = False
        self._q = q0.copy()
        self._anchor_t = [a.translation for a in self.anchors]
        # per contact: its rows of λ and its cone (C, b, row scale), for cone_violation
        self._cones = []
        col = 0
        for c in self.contacts:
            self._cones.append((slice(col, col + c.dim), *c._cached_rows()))
            col += c.dim

    # ------------------------------------------------------------------ dynamics
    def _check_rank(self, q: np.ndarray, where: str) -> None:
        if not self.contacts:
            return
        s = np.linalg.svd(contact_jacobian(self.robot, self.contacts, q, self._kin), compute_uv=False)
        rank = int(np.sum(s > RANK_TOLERANCE * s[0])) if s.size and s[0] > 0 else 0
        if rank < self.nc:
            cond = s[0] / s[-1] if s.size and s[-1] > 0 else math.inf
            raise ContactRankError(rank, self.nc, cond, [c.frame for c in self.contacts], where)

    def solve(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Constrained forward dynamics at one state: (q̈ in m/s² or rad/s², λ in N and N·m).

        Raises:
            ContactRankError: J_c(q) lost rank (the KKT system is singular).
        """
        if not self.contacts:
            return Plant.acceleration(self, q, v, tau), np.zeros(0)
        a = pin.constraintDynamics(self.model, self._cdata, q, v, tau, self._models, self._datas, self._prox)
        if not np.isfinite(a).all():
            self._non_finite(q)
        return a, self._cdata.lambda_c.copy()

    def _non_finite(self, q: np.ndarray) -> None:
        """Raise the error of a non-finite acceleration at q (ContactRankError when J_c lost rank)."""
        self._check_rank(q, "during the run")
        raise WbcError(
            "the constrained dynamics gave a non-finite acceleration (state or "
            "torque not finite, or an ill-conditioned contact Jacobian)"
        )

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ of the constrained dynamics (the contact forces of the first call of a step are kept)."""
        if not self.contacts:
            return Plant.acceleration(self, q, v, tau)
        # solve() without copying λ at the stages that do not keep it
        a = pin.constraintDynamics(self.model, self._cdata, q, v, tau, self._models, self._datas, self._prox)
        if not np.isfinite(a).all():
            self._non_finite(q)
        if self._capture:
            self._forces = self._cdata.lambda_c.copy()
            self._capture = False
        return a

    def step(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance (q, v) by dt under the full joint torque ``tau``; :attr:`contact_forces` becomes
        the contact force at (q, v, τ), the start of the step."""
        self._capture = True
        try:
            q_next, v_next = super().step(q, v, tau)
        finally:
            self._capture = False
        self._q = q_next
        return q_next, v_next

    @property
    def contact_forces(self) -> np.ndarray:
        """Stacked contact force λ at the start of the last step (N, N·m; NaN before the first step),
        each contact's ``[force; moment]`` in its own frame, the environment acting on the robot."""
        return self._forces.copy()

    def forces_by_contact(self) -> dict[str, np.ndarray]:
        """:attr:`contact_forces` split per contact, by frame name."""
        out, col = {}, 0
        for c in self.contacts:
            out[c.frame] = self._forces[col : col + c.dim].copy()
            col += c.dim
        return out

    def cone_violation(self) -> float:
        """Largest violation of the contacts' linearised friction and CoP constraints by the forces of
        the last step, N (0: inside; the plant holds the contacts anyway; NaN before a step)."""
        if not self.contacts:
            return 0.0
        lam = self._forces
        out = 0.0
        for rows, cmat, lower, scale in self._cones:  # Contact.violation of each contact's rows
            if cmat.shape[0]:
                out = max(out, float(max(((lower - cmat @ lam[rows]) * scale).max(), 0.0)))
        return out if np.isfinite(lam).all() else float("nan")

    # ------------------------------------------------------------------ drift
    def drift(self, q: np.ndarray | None = None) -> np.ndarray:
        """Per contact: (position drift, m; rotation drift, rad) of the frame from its anchor at q
        (default: the state after the last step, q0 before). A point contact's rotation is free and
        reported as 0."""
        q = self._q if q is None else q
        pin.forwardKinematics(self.model, self._kin, q)  # (only the contact frames are placed)
        out = np.zeros((len(self.contacts), 2))
        for i, (c, fid, anchor) in enumerate(zip(self.contacts, self._fids, self.anchors, strict=True)):
            oMf = pin.updateFramePlacement(self.model, self._kin, fid)
            out[i, 0] = math.dist(oMf.translation, anchor.translation)
            if c.kind != "point":
                out[i, 1] = np.linalg.norm(pin.log3(anchor.rotation.T @ oMf.rotation))
        return out

    def _position_drift_max(self, q: np.ndarray) -> float:
        """The largest position drift of the contacts at q, m (``constraint_error(q)[0]``)."""
        model, kin = self.model, self._kin
        pin.forwardKinematics(model, kin, q)
        update, dist = pin.updateFramePlacement, math.dist
        out = 0.0
        for fid, anchor in zip(self._fids, self._anchor_t, strict=True):
            d = dist(update(model, kin, fid).translation, anchor)
            if d > out or d != d:
                out = d
        return out

    def constraint_error(self, q: np.ndarray | None = None) -> tuple[float, float]:
        """Largest (position drift in m, rotation drift in rad) of the contacts at q (see
        :meth:`drift`)."""
        d = self.drift(q)
        return (float(d[:, 0].max()), float(d[:, 1].max())) if d.size else (0.0, 0.0)


# ---------------------------------------------------------------- scenarios


def place_on_ground(robot: Robot, contacts: Sequence[Contact], q: np.ndarray) -> np.ndarray:
    """q with the free-flyer base shifted along world z so that the lowest contact frame origin is at
    z = 0 (m). Other coordinates are unchanged.

    Raises:
        InvalidInputError: no contact, or a robot without a free-flyer root.
    """
    contacts = as_contacts(contacts)
    if not contacts:
        raise InvalidInputError("placing the robot on the ground needs at least one contact")
    if not robot.has_free_flyer:
        raise InvalidInputError("placing the robot on the ground needs a free-flyer root")
    model, data = robot.model, robot.model.createData()
    q = robot.check_configuration(q).copy()
    pin.framesForwardKinematics(model, data, q)
    lowest = min(data.oMf[robot.frame_id(c.frame)].translation[2] for c in contacts)
    q[model.idx_qs[1] + 2] -= lowest
    return q


def consistent_velocity(
    robot: Robot, contacts: Sequence[Contact], q: np.ndarray, v: np.ndarray
) -> np.ndarray:
    """v after a perfectly inelastic impact on the contacts: v − M⁻¹J_cᵀ(J_c M⁻¹J_cᵀ)⁻¹ J_c v, the
    velocity closest to v in the kinetic-energy metric with J_c v = 0 (m/s, rad/s)."""
    contacts = as_contacts(contacts)
    if not contacts:
        return np.array(v, dtype=float)
    model, data = robot.model, robot.model.createData()
    jc = contact_jacobian(robot, contacts, q, data)
    mass = pin.crba(model, data, q)
    mass = np.triu(mass) + np.triu(mass, 1).T
    minv_jt = np.linalg.solve(mass, jc.T)
    return v - minv_jt @ np.linalg.solve(jc @ minv_jt, jc @ v)


def contact_initial_state(robot: Robot, scenario: Scenario, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Initial (q, v) of a scenario with contacts: :func:`wbc.sim.run.initial_state`, then
    (``[initial] ground = true``) the base shifted so the lowest contact frame is at z = 0, and the
    velocity made consistent with the contacts (:func:`consistent_velocity`).

    Raises:
        ScenarioError: bad contact frames, or ``ground`` without a free flyer.
    """
    q, v = initial_state(robot, scenario, seed)
    check_contact_frames(robot, scenario.contacts, scenario)
    if scenario.ground:
        if not robot.has_free_flyer or not scenario.contacts:
            raise ScenarioError(
                "initial.ground: placing the robot on the ground needs a free-flyer "
                "root and at least one [[contacts]] entry",
                path=scenario.source,
                key="initial.ground",
            )
        q = place_on_ground(robot, scenario.contacts, q)
    if scenario.contacts and np.any(v):
        v = consistent_velocity(robot, scenario.contacts, q, v)
    return q, v


def build_contact_plant(robot: Robot, scenario: Scenario, q0: np.ndarray) -> ContactPlant:
    """The :class:`ContactPlant` of a scenario (its dt, integrator, contacts and Baumgarte gains),
    anchored at q0 (from :func:`contact_initial_state`).

    Raises:
        ScenarioError: a bad contact frame (with the file and line).
        ContactRankError: the contacts over-constrain the robot at q0.
    """
    check_contact_frames(robot, scenario.contacts, scenario)
    return ContactPlant(robot, scenario.dt, scenario.contacts, q0, scenario.integrator, scenario.baumgarte)
