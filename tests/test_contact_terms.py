"""Contact-consistent terms and ideal mapping, against Pinocchio's constrained forward dynamics."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.linalg import null_space

import wbc
from wbc.control.contact_mappings import (
    _ideal,
    check_no_contacts_for_generalized_jacobian,
    contact_ideal_torques,
)
from wbc.dynamics.contact_terms import RedundantContactsError, TaskBlockedError, compute_contact_terms
from wbc.model.catalog import robot_spec
from wbc.model.contacts import Contact
from wbc.model.random_robots import random_robot

KINDS = st.sampled_from(["point", "surface", "grasp"])


def constrained_dynamics(robot, contacts, q, v, tau):
    """(q̈, λ) from ``pin.constraintDynamics`` (exact: no proximal regularisation)."""
    return constrained_dynamics_full(robot, contacts, q, v, robot.full_torque(tau))


def constrained_dynamics_full(robot, contacts, q, v, gen_force):
    """(q̈, λ) from ``pin.constraintDynamics`` for an nv-vector of generalised forces."""
    model = robot.model
    data = model.createData()
    cms = pin.StdVec_RigidConstraintModel()
    for c in contacts:
        frame = model.frames[model.getFrameId(c.frame)]
        kind = pin.ContactType.CONTACT_3D if c.dim == 3 else pin.ContactType.CONTACT_6D
        cms.append(pin.RigidConstraintModel(kind, model, frame.parentJoint, frame.placement, pin.LOCAL))
    cds = pin.StdVec_RigidConstraintData()
    for cm in cms:
        cds.append(cm.createData())
    pin.initConstraintDynamics(model, data, cms, cds)
    qdd = pin.constraintDynamics(model, data, q, v, gen_force, cms, cds, pin.ProximalSettings(1e-14, 0.0, 1))
    return np.array(qdd), np.array(data.lambda_c)


def random_state(robot, rng):
    model = robot.model
    q = pin.neutral(model)
    q[:3] = rng.normal(size=3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    q[7:] = rng.uniform(-1.5, 1.5, model.nq - 7)
    return q, rng.normal(size=model.nv)


def draw_contacts(data, n_joints):
    count = data.draw(st.integers(1, 2))
    bodies = data.draw(st.lists(st.integers(0, n_joints - 1), min_size=count, max_size=count, unique=True))
    return tuple(Contact(f"body{b}", data.draw(KINDS), friction=0.8) for b in bodies)


def load_humanoid(**kw) -> wbc.Robot:
    spec = robot_spec("humanoid")
    return wbc.Robot.from_urdf(spec.urdf, free_flyer=True, **kw)


def crouched(robot) -> np.ndarray:
    """The humanoid standing on flat feet with bent knees, soles at z = 0, arms forward."""
    model = robot.model
    q = pin.neutral(model)
    for side in ("left", "right"):
        for joint, angle in (
            ("hip_pitch", -0.4),
            ("knee", 0.8),
            ("ankle_pitch", -0.4),
            ("shoulder_pitch", -0.6),
            ("elbow", -0.5),
        ):
            q[model.joints[model.getJointId(f"{side}_{joint}")].idx_q] = angle
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    q[2] -= data.oMf[model.getFrameId("left_sole")].translation[2]
    return q


FEET = (
    Contact("left_sole", "surface", half_length=0.12, half_width=0.05),
    Contact("right_sole", "surface", half_length=0.12, half_width=0.05),
)


def rel(a, b) -> float:
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / max(np.abs(b).max(), 1e-12))


# ---------------------------------------------------------------- λ(Γ) and q̈ against Pinocchio
@settings(max_examples=40)
@given(seed=st.integers(0, 10_000), n=st.integers(7, 12), data=st.data())
def test_contact_forces_and_accelerations_match_pinocchio(seed, n, data):
    robot, _ = random_robot(seed, n_joints=n, gravity=True)
    contacts = draw_contacts(data, n)
    rng = np.random.default_rng(seed)
    q, v = random_state(robot, rng)
    tau = rng.normal(scale=20.0, size=robot.num_actuated)
    try:
        ct = compute_contact_terms(robot, q, wbc.Task("ee"), contacts, v)
    except RedundantContactsError:
        assume(False)
    qdd, lam = constrained_dynamics(robot, contacts, q, v, tau)
    assert rel(ct.contact_forces(tau), lam) < 1e-8
    assert rel(ct.acceleration(tau), qdd) < 1e-8
    # the constraint holds: J_c q̈ + J̇_c v = 0
    acc = ct.contact_jacobian @ qdd + ct.contact_drift
    assert np.abs(acc).max() < 1e-8 * max(np.abs(ct.contact_drift).max(), np.abs(qdd).max(), 1.0)
    # closed forms (C3)–(C5) with explicit inverses, for the record
    A, Jc = ct.terms.mass_matrix, ct.contact_jacobian
    Ai = np.linalg.inv(A)
    lam_c = np.linalg.inv(Jc @ Ai @ Jc.T)
    assert rel(ct.contact_inertia, lam_c) < 1e-6
    assert rel(ct.constrained_inverse_inertia, Ai - Ai @ Jc.T @ lam_c @ Jc @ Ai) < 1e-6
    assert np.linalg.eigvalsh(ct.constrained_inverse_inertia).min() > -1e-9 * np.abs(Ai).max()


def test_humanoid_double_support_matches_pinocchio():
    robot = load_humanoid()
    rng = np.random.default_rng(1)
    q = crouched(robot)
    for _ in range(3):
        v = rng.normal(scale=0.5, size=robot.nv)
        tau = rng.normal(scale=30.0, size=robot.num_actuated)
        ct = compute_contact_terms(robot, q, wbc.Task("right_palm"), FEET, v)
        qdd, lam = constrained_dynamics(robot, FEET, q, v, tau)
        assert rel(ct.contact_forces(tau), lam) < 1e-9
        assert rel(ct.acceleration(tau), qdd) < 1e-9
    # hands braced on a rail too: 4 surface/grasp contacts, 24 rows
    braced = (*FEET, Contact("left_palm", "grasp"), Contact("right_palm", "point"))
    ct = compute_contact_terms(robot, q, wbc.Task("head"), braced, v)
    qdd, lam = constrained_dynamics(robot, braced, q, v, tau)
    assert rel(ct.contact_forces(tau), lam) < 1e-9
    assert rel(ct.acceleration(tau), qdd) < 1e-9


def test_redundant_contacts_raise():
    robot = load_humanoid()
    q = crouched(robot)
    both = (Contact("left_sole"), Contact("left_foot"))  # one rigid body held twice
    with pytest.raises(RedundantContactsError, match="contacts are redundant") as info:
        compute_contact_terms(robot, q, wbc.Task("right_palm"), both)
    assert isinstance(info.value, wbc.RankDeficientError)
    assert info.value.rank == 6 and info.value.required == 12
    # a task on a held body cannot be accelerated: TaskBlockedError
    ct = compute_contact_terms(robot, q, wbc.Task("left_foot"), FEET)
    with pytest.raises(TaskBlockedError, match="hold some task direction"):
        ct.task_inertia  # noqa: B018
    with pytest.raises(wbc.RankDeficientError):
        contact_ideal_torques(robot, q, wbc.Task("left_foot"), FEET, np.ones(3), terms=ct)


# ---------------------------------------------------------------- the physics check
@settings(max_examples=40)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(9, 13),
    axes=st.sampled_from(["linear", "full"]),
    data=st.data(),
)
def test_contact_ideal_produces_the_force_in_constrained_dynamics(seed, n, axes, data):
    """hold=False, gravity off, v = 0: the torques through Pinocchio's constrained forward
    dynamics give the task acceleration ẍ = J q̈ with Λ_t ẍ = F (Eq. 23 under contacts)."""
    robot, _ = random_robot(seed, n_joints=n, gravity=False)
    contacts = draw_contacts(data, n)
    rng = np.random.default_rng(seed + 1)
    q, _ = random_state(robot, rng)
    task = wbc.Task("ee", axes)
    force = rng.normal(scale=10.0, size=task.dim)
    try:
        ct = compute_contact_terms(robot, q, task, contacts)
        ct.check_rank()
        cond = float(np.linalg.cond(ct.actuated_task_map))
    except wbc.RankDeficientError:
        assume(False)
    assume(cond < 1e6)
    tau = contact_ideal_torques(robot, q, task, contacts, force, hold=False, terms=ct)
    qdd, _ = constrained_dynamics(robot, contacts, q, np.zeros(robot.nv), tau)
    xdd = ct.terms.jacobian @ qdd
    assert rel(ct.task_inertia @ xdd, force) < 1e-6
    assert rel(ct.produced_force(tau), force) < 1e-7


def test_humanoid_held_still_and_pushing():
    """Gravity on, v = 0, feet flat: with hold=True and F = 0 the robot does not accelerate; with
    F ≠ 0 its hand accelerates as Λ_t⁻¹ F (the force beyond holding)."""
    robot = load_humanoid()
    q = crouched(robot)
    task = wbc.Task("right_palm")
    v = np.zeros(robot.nv)
    ct = compute_contact_terms(robot, q, task, FEET, v)
    assert ct.holding_residual < 1e-9 * ct.unheld_acceleration_norm
    assert ct.unheld_acceleration_norm > 1.0  # gravity does act on the crouched robot
    tau = contact_ideal_torques(robot, q, task, FEET, np.zeros(3), v=v, terms=ct)
    qdd, lam = constrained_dynamics(robot, FEET, q, v, tau)
    assert np.abs(qdd).max() < 1e-9
    weight = pin.computeTotalMass(robot.model) * 9.81
    assert lam[2] + lam[8] == pytest.approx(weight, rel=1e-9)  # the feet carry the weight
    force = np.array([20.0, -5.0, 10.0])
    tau = contact_ideal_torques(robot, q, task, FEET, force, v=v, terms=ct)
    qdd, _ = constrained_dynamics(robot, FEET, q, v, tau)
    assert rel(ct.task_inertia @ (ct.terms.jacobian @ qdd), force) < 1e-9
    for wrench in (lam[:6], lam[6:]):
        assert FEET[0].violation(wrench) == 0.0  # standing still: inside the cones


# ---------------------------------------------------------------- the mapping's properties
@settings(max_examples=30)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(3, 9),
    root=st.sampled_from(["free_flyer", "prismatic", "planar", "fixed"]),
    axes=st.sampled_from(["linear", "angular", "full", (0, 1)]),
)
def test_without_contacts_it_is_the_ideal_mapping(seed, n, root, axes):
    robot, _ = random_robot(seed, root=root, n_joints=n)
    rng = np.random.default_rng(seed)
    q = pin.randomConfiguration(robot.model, -np.ones(robot.nq), np.ones(robot.nq))
    task = wbc.Task("ee", axes)
    force = rng.normal(size=task.dim)
    tau0 = rng.normal(size=robot.num_actuated)
    try:
        expected = wbc.ideal_torques(robot, q, task, force, tau0)
    except wbc.RankDeficientError:
        with pytest.raises(wbc.RankDeficientError):
            contact_ideal_torques(robot, q, task, None, force, tau0, hold=False)
        return
    got = contact_ideal_torques(robot, q, task, None, force, tau0, hold=False)
    assert np.array_equal(got, expected)  # (the same code path)
    # and the constrained-weight formula itself (C13) reduces to it: Φ_c = Φ, E = D, D_cᵀE = G
    ct = compute_contact_terms(robot, q, task, ())
    cond = float(np.linalg.cond(ct.actuated_task_map))
    if cond < 1e4:
        # the C13 form solves with D_cᵀE (condition number cond²): agreement to rounding of that order
        assert rel(_ideal(ct, force, tau0, 0.0), expected) < max(1e-8, 1e-12 * cond**2)
    # hold=True adds nothing when h = 0 (gravity off, v = 0)
    assert np.array_equal(contact_ideal_torques(robot, q, task, (), force, tau0), expected)
    ct = compute_contact_terms(robot, q, task, ())
    t = ct.terms
    try:
        assert rel(ct.torque_to_force, t.torque_to_force) < 1e-8
    except wbc.RankDeficientError:
        pass
    assert ct.contact_forces(tau0).shape == (0,)


def constrained_weight_reference(ct, force, tau0, delta):
    """Γ₀ + W⁻¹X_cᵀ(X_cW⁻¹X_cᵀ)⁻¹(F − X_cΓ₀) with W = Φ_c + δΦ from dense explicit matrices
    (A_c⁻¹ from explicit inverses), independently of the module's factorised formulas."""
    a, jc, jt = ct.terms.mass_matrix, ct.contact_jacobian, ct.terms.jacobian
    ai = np.linalg.inv(a)
    aci = ai - ai @ jc.T @ np.linalg.solve(jc @ ai @ jc.T, jc @ ai)
    act = ct.robot.actuated_dofs
    phi_c, phi = aci[np.ix_(act, act)], ai[np.ix_(act, act)]
    x = np.linalg.solve(jt @ aci @ jt.T, jt @ aci[:, act])
    wi_xt = np.linalg.solve(phi_c + delta * phi, x.T)
    return tau0 + wi_xt @ np.linalg.solve(x @ wi_xt, force - x @ tau0)


@settings(max_examples=30)
@given(seed=st.integers(0, 10_000), n=st.integers(9, 13), data=st.data())
def test_null_space_and_minimum_constrained_energy(seed, n, data):
    """Γ₀ adds no task force; Γ − Γ₀ has the least acceleration energy under the contacts
    (Γᵀ Φ_c Γ) among the torques with the same force, and among those (they differ by
    internal-force torques) the least Γᵀ Φ Γ: the limit δ → 0 of the weight W = Φ_c + δ Φ."""
    robot, _ = random_robot(seed, n_joints=n, gravity=True)
    contacts = draw_contacts(data, n)
    rng = np.random.default_rng(seed + 2)
    q, v = random_state(robot, rng)
    task = wbc.Task("ee")
    try:
        ct = compute_contact_terms(robot, q, task, contacts, v)
        ct.check_rank()
    except wbc.RankDeficientError:
        assume(False)
    assume(float(np.linalg.cond(ct.actuated_task_map)) < 1e6)
    force = rng.normal(scale=10.0, size=3)
    tau0 = rng.normal(scale=10.0, size=robot.num_actuated)
    x = ct.torque_to_force
    scale = np.abs(x).max() * np.abs(tau0).max()
    gamma_0 = contact_ideal_torques(robot, q, task, contacts, np.zeros(3), tau0, hold=False, terms=ct)
    assert np.abs(x @ gamma_0).max() < 1e-8 * scale
    hold = ct.holding_torques
    gamma = contact_ideal_torques(robot, q, task, contacts, force, terms=ct)
    free = contact_ideal_torques(robot, q, task, contacts, force, hold=False, terms=ct)
    assert rel(x @ free, force) < 1e-8
    assert np.abs(gamma - hold - free).max() <= 1e-12 * np.abs(gamma).max()
    with_tau0 = contact_ideal_torques(robot, q, task, contacts, force, tau0, hold=False, terms=ct)
    assert rel(x @ with_tau0, force) < 1e-8
    phi_c = ct.constrained_actuated_inverse_inertia
    phi = ct.terms.actuated_inverse_inertia
    null_x = null_space(x)  # torques that add no task force
    internal = null_space(ct.constrained_actuation)  # Φ_c Γ = 0: they move nothing
    for u in (free, with_tau0 - tau0):
        # first order: the Φ_c cross term with every force-null-space direction vanishes ...
        cross = np.abs(null_x.T @ phi_c @ u).max() / (np.linalg.norm(phi_c, 2) * np.linalg.norm(u))
        assert cross < 1e-9
        # ... and among the Φ_c-minimisers (u + internal-force torques) u has the least Φ-norm
        if internal.size:
            tie = np.abs(internal.T @ phi @ u).max() / (np.linalg.norm(phi, 2) * np.linalg.norm(u))
            assert tie < 1e-9
        # perturbations within X_c Γ = F only increase Γᵀ W Γ, W = Φ_c + δ Φ (δ = 1e-6)
        w = phi_c + 1e-6 * phi
        energy = u @ w @ u
        for _ in range(5):
            pert = null_x @ rng.normal(size=null_x.shape[1]) * np.abs(u).max()
            assert (u + pert) @ w @ (u + pert) >= energy * (1 - 1e-9)
    # the dense formula with W = Φ_c + δ Φ tends to the mapping as δ → 0 (error O(δ) until the
    # dense solve's rounding, ~1e-16/δ relative, takes over)
    errs = [rel(with_tau0, constrained_weight_reference(ct, force, tau0, delta)) for delta in (1e-6, 1e-8)]
    assert min(errs) < 1e-3
    # the free-floating weight Φ (δ → ∞: the mapping before) is a different one
    assert rel(constrained_weight_reference(ct, force, tau0, 1e8), with_tau0) > 1e-4


def test_humanoid_moves_as_if_pushed_at_the_task_frame():
    """Held robot (B̃ of full row rank): the force part of the mapping causes exactly the motion
    of the force F applied at the task frame by the environment, q̈ = A_c⁻¹ Jᵀ F (the dynamically
    consistent behaviour), and the null-space part of Γ₀ the posture acceleration minus its task
    part, (I − J̄_c J) q̈(Γ₀) with J̄_c = A_c⁻¹ Jᵀ Λ_t — both through Pinocchio's constrained
    dynamics with the generalised force on every coordinate."""
    robot = load_humanoid()
    q = crouched(robot)
    task = wbc.Task("right_palm")
    rng = np.random.default_rng(4)
    v = rng.normal(scale=0.3, size=robot.nv)
    ct = compute_contact_terms(robot, q, task, FEET, v)
    assert ct.holding_residual < 1e-9 * ct.unheld_acceleration_norm
    force = np.array([30.0, -10.0, 20.0])
    tau0 = rng.normal(scale=20.0, size=robot.num_actuated)
    jt = ct.terms.jacobian
    sel = robot.selection.T

    def qdd_of(gen_force):  # q̈ of the held robot under an nv-vector of generalised forces
        out, _ = constrained_dynamics_full(robot, FEET, q, v, gen_force)
        return out

    base = qdd_of(sel @ ct.holding_torques)
    pushed = qdd_of(sel @ ct.holding_torques + jt.T @ force)
    tau = contact_ideal_torques(robot, q, task, FEET, force, v=v, terms=ct)
    assert rel(qdd_of(sel @ tau) - base, pushed - base) < 1e-9
    # the null-space part: (I − J̄_c J) of the acceleration Γ₀ alone would cause
    gam0 = contact_ideal_torques(robot, q, task, FEET, np.zeros(3), tau0, v=v, terms=ct)
    raw = qdd_of(sel @ (ct.holding_torques + tau0)) - base
    push_back = qdd_of(sel @ ct.holding_torques + jt.T @ ct.produced_force(tau0)) - base
    assert rel(qdd_of(sel @ gam0) - base, raw - push_back) < 1e-9
    assert np.abs(jt @ (qdd_of(sel @ gam0) - base)).max() < 1e-9 * np.abs(raw).max()


def test_holding_torques_least_norm_and_residual():
    robot = load_humanoid()
    q = crouched(robot)
    ct = compute_contact_terms(robot, q, wbc.Task("right_palm"), FEET)
    hold = ct.holding_torques
    b = ct.constrained_actuation
    # the internal-force torques (null space of B) hold as well, with more Γᵀ Φ Γ
    internal = null_space(b)
    assert internal.shape[1] == robot.num_actuated - (robot.nv - 12)  # 31 − 25 = 6
    phi = ct.terms.actuated_inverse_inertia
    other = hold + internal @ np.ones(internal.shape[1]) * 10.0
    assert rel(b @ other, b @ hold) < 1e-9
    assert other @ phi @ other > hold @ phi @ hold
    assert not np.allclose(ct.contact_forces(other), ct.contact_forces(hold))
    # one point contact cannot hold a random floating robot: a residual > 0 that callers can flag
    rob, _ = random_robot(5, n_joints=8, gravity=True)
    qr, _ = random_state(rob, np.random.default_rng(5))
    ct1 = compute_contact_terms(rob, qr, wbc.Task("ee"), Contact("body2", "point"))
    assert ct1.holding_residual > 1e-3 * ct1.unheld_acceleration_norm > 0
    qdd, _ = constrained_dynamics(
        rob, (Contact("body2", "point"),), qr, np.zeros(rob.nv), ct1.holding_torques
    )
    lt_qdd = ct1.terms.cholesky.T @ qdd
    assert np.linalg.norm(lt_qdd) == pytest.approx(ct1.holding_residual, rel=1e-8)


def test_generalized_jacobian_undefined_with_contacts_and_validation():
    check_no_contacts_for_generalized_jacobian(None)
    check_no_contacts_for_generalized_jacobian(())
    with pytest.raises(wbc.UndefinedMappingError, match="not defined with contacts"):
        check_no_contacts_for_generalized_jacobian(FEET)
    robot = load_humanoid()
    q = crouched(robot)
    with pytest.raises(wbc.UnknownFrameError):
        compute_contact_terms(robot, q, wbc.Task("right_palm"), Contact("nowhere"))
    other, _ = random_robot(1)
    t_other = wbc.compute_terms(other, pin.neutral(other.model), wbc.Task("ee"))
    with pytest.raises(wbc.InvalidInputError, match="another robot"):
        compute_contact_terms(robot, q, wbc.Task("right_palm"), FEET, terms=t_other)
    ct = compute_contact_terms(robot, q, wbc.Task("right_palm"), FEET)
    assert compute_contact_terms(robot, q, wbc.Task("right_palm"), FEET) is ct
    with pytest.raises(wbc.InvalidInputError, match="shape"):
        contact_ideal_torques(robot, q, wbc.Task("right_palm"), FEET, np.ones(4), terms=ct)
    with pytest.raises(wbc.InvalidInputError, match="another robot, task or contacts"):
        contact_ideal_torques(robot, q, wbc.Task("right_palm"), FEET[:1], np.ones(3), terms=ct)
    damped = contact_ideal_torques(robot, q, wbc.Task("right_palm"), FEET, np.ones(3), damping=1e-3, terms=ct)
    assert np.isfinite(damped).all()


@settings(max_examples=15)
@given(seed=st.integers(0, 10_000), n=st.integers(7, 11), data=st.data())
def test_structured_path_equals_the_general_one(seed, n, data):
    """With the passive coordinates first the terms use L⁻¹Sᵀ = [0; L_M⁻¹], the projector
    I − Q₁Q₁ᵀ instead of Q_⊥ and a 6 × 6 Woodbury solve for Γ_h; the general path (explicit
    L⁻¹Sᵀ, full Q, QR of B̃ᵀ) must give the same numbers."""
    robot, _ = random_robot(seed, n_joints=n, gravity=True)
    contacts = draw_contacts(data, n)
    rng = np.random.default_rng(seed)
    q, v = random_state(robot, rng)
    try:
        ct = compute_contact_terms(robot, q, wbc.Task("ee"), contacts, v)
        ct.check_rank()
    except wbc.RankDeficientError:
        assume(False)
    assert ct._fast
    general = type(ct)(ct.terms, ct.contacts)
    general._fast = False
    tau = rng.normal(scale=20.0, size=robot.num_actuated)
    for name in (
        "contact_force_map",
        "contact_force_bias",
        "torque_to_force",
        "actuated_task_map",
        "mass_normalised_actuation",
        "constrained_actuation",
        "constrained_actuated_inverse_inertia",
        "inverse_task_inertia",
    ):
        assert rel(getattr(general, name), getattr(ct, name)) < 1e-9, name
    assert rel(general.acceleration(tau), ct.acceleration(tau)) < 1e-9
    b = ct.constrained_actuation
    assert rel(ct.constrained_actuated_inverse_inertia, b.T @ b) < 1e-9
    if general.holding_residual < 1e-9 * max(general.unheld_acceleration_norm, 1.0):
        assert rel(ct.holding_torques, general.holding_torques) < 1e-8
    assert ct.holding_residual == pytest.approx(
        general.holding_residual, abs=1e-9 * max(ct.unheld_acceleration_norm, 1.0)
    )


def test_holding_woodbury_equals_the_qr_of_b(monkeypatch):
    robot = load_humanoid()
    q = crouched(robot)
    fast = compute_contact_terms(robot, q, wbc.Task("right_palm"), FEET)
    monkeypatch.setattr("wbc.dynamics.contact_holding._HOLD_FAST_RCOND", 2.0)  # never taken
    slow = type(fast)(fast.terms, fast.contacts)
    assert rel(slow.holding_torques, fast.holding_torques) < 1e-11
    assert slow.holding_residual < 1e-9 and fast.holding_residual < 1e-9


def test_constrained_inverse_inertia_times_equals_the_matrix():
    robot = load_humanoid()
    q = crouched(robot)
    ct = compute_contact_terms(robot, q, wbc.Task("right_palm"), FEET)
    x = np.random.default_rng(3).normal(size=(robot.nv, 2))
    assert rel(ct.constrained_inverse_inertia_times(x), ct.constrained_inverse_inertia @ x) < 1e-12
    acinv = ct.constrained_inverse_inertia
    assert rel(ct.constrained_inverse_inertia_times(x[:, 0]), acinv @ x[:, 0]) < 1e-12
    # the held soles do not move: J_c A_c⁻¹ = 0
    moved = ct.contact_jacobian @ ct.constrained_inverse_inertia_times(x)
    assert np.abs(moved).max() < 1e-12 * np.abs(x).max()


def test_contact_on_a_world_fixed_frame_is_refused():
    """A contact frame whose parent joint is the universe (the ``universe`` frame, a fixed base's
    base link) is refused with the plant's message, not taken as redundant contacts (the QP used to
    accept it and return zero torques flagged as a solver error at every step)."""
    from wbc.control.contact_controllers import make_contact_controllers
    from wbc.control.qp import ContactQPController

    robot = load_humanoid()
    q, task = crouched(robot), wbc.Task("right_palm", "linear")
    bad = (FEET[0], Contact("universe"))
    with pytest.raises(wbc.exceptions.InvalidInputError, match="fixed to the world"):
        compute_contact_terms(robot, q, task, bad)
    with pytest.raises(wbc.exceptions.InvalidInputError, match="fixed to the world"):
        contact_ideal_torques(robot, q, task, bad, np.zeros(3))
    with pytest.raises(wbc.exceptions.InvalidInputError, match="fixed to the world"):
        ContactQPController(robot, task, bad)
    with pytest.raises(wbc.exceptions.InvalidInputError, match="fixed to the world"):
        make_contact_controllers(["ideal"], robot, task, bad)
    fixed = wbc.Robot.from_urdf(robot_spec("fixed_arm").urdf)
    base = next(f.name for f in fixed.model.frames if f.parentJoint == 0 and f.name != "universe")
    with pytest.raises(wbc.exceptions.InvalidInputError, match="fixed to the world"):
        compute_contact_terms(
            fixed, pin.neutral(fixed.model), wbc.Task(fixed.frame_names[-1], "linear"), Contact(base, "grasp")
        )
