"""The compiled contact core (:func:`wbc._fused.contact_core`) against the pure-Python contact terms
(QR-based, :mod:`wbc.dynamics.contact_terms`) and Pinocchio's constrained forward dynamics
(``pin.constraintDynamics``): the same contact forces, holding torques, task terms, contact ideal
and posture torques to rounding, on random robots with contacts (Hypothesis) and on the standing
humanoid; every rank decision near a threshold stays with the pure-Python path. No timing is
asserted (see ``wbc bench``)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import scipy.linalg
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from test_contact_terms import constrained_dynamics  # the reference: pin.constraintDynamics

import wbc
from wbc.control.contact_controllers import POSTURE_RIDGE, make_contact_controllers
from wbc.control.contact_mappings import contact_ideal_torques
from wbc.dynamics import task_terms as terms_module
from wbc.dynamics.contact_terms import (
    ContactTerms,
    RedundantContactsError,
    TaskBlockedError,
    compute_contact_terms,
)
from wbc.exceptions import RankDeficientError, WbcError
from wbc.model.catalog import robot_spec
from wbc.model.contacts import Contact
from wbc.model.random_robots import random_robot

fused = terms_module._fused
pytestmark = pytest.mark.skipif(fused is None, reason="WBC_PURE_PYTHON=1: no compiled core to compare")

KINDS = st.sampled_from(["point", "surface", "grasp"])
FEET = (
    Contact("left_sole", "surface", half_length=0.12, half_width=0.05),
    Contact("right_sole", "surface", half_length=0.12, half_width=0.05),
)


def both(robot, q, task, contacts, v):
    """(compiled, pure) contact terms at the same state, or the error class each path raised."""
    out = []
    for pure in (False, True):
        robot.state_cache.clear()
        with robot.pure_python(pure):
            try:
                out.append(compute_contact_terms(robot, q, task, contacts, v))
            except WbcError as exc:
                out.append(type(exc))
    assert not isinstance(out[1], ContactTerms) or "_cfused" not in out[1].__dict__
    return out[0], out[1]


def compiled(ct) -> bool:
    return isinstance(ct, ContactTerms) and "_cfused" in ct.__dict__


def close(a, b, rtol, what):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, what
    scale = max(1e-300, float(np.abs(b).max(initial=0.0)))
    err = float(np.abs(a - b).max(initial=0.0))
    assert err <= rtol * scale, f"{what}: |Δ| = {err:.3g} (scale {scale:.3g})"


def compare(ct, pt, robot, rng, rtol=1e-8):
    """Every term the compiled core stores, and the mappings on it, against the pure path."""
    close(ct.contact_jacobian, pt.contact_jacobian, 0.0, "J_c")
    close(ct.contact_drift, pt.contact_drift, 1e-12, "J̇_c v")
    close(ct.contact_force_bias, pt.contact_force_bias, rtol, "λ₀")
    close(ct.contact_force_map, pt.contact_force_map, rtol, "K")
    tau = rng.normal(scale=20.0, size=robot.num_actuated)
    close(ct.contact_forces(tau), pt.contact_forces(tau), rtol, "λ(Γ)")
    close(ct.holding_torques, pt.holding_torques, rtol, "Γ_h")
    close(ct.inverse_task_inertia, pt.inverse_task_inertia, rtol, "Λ_t⁻¹")
    close(ct.task_inertia, pt.task_inertia, 1e-7, "Λ_t")
    close(ct.torque_to_force, pt.torque_to_force, rtol, "X_c")
    close(ct.normalised_singular_values, pt.normalised_singular_values, 1e-9, "σ(D_c R_C⁻¹)")
    close(ct._task_qr[1], pt._task_qr[1], 1e-9, "σ(R_C)/‖Ĵ‖")
    r_c, r_p = ct._task_qr[0], pt._task_qr[0]
    close(r_c.T @ r_c, r_p.T @ r_p, rtol, "R_Cᵀ R_C")
    assert ct._gram[1] == pytest.approx(pt._gram[1], rel=1e-7), "rcond of the factor of D_cᵀ D_c"
    lg, lp = ct._gram[0], pt._gram[0]
    close(lg @ lg.T, lp @ lp.T, rtol, "D_cᵀ D_c")
    le, lpe = ct._consistent_gram[0], pt._consistent_gram[0]
    close(le @ le.T, lpe @ lpe.T, rtol, "D_cᵀ E")
    assert pt._pinv_fast  # the compiled core answers only where the Woodbury path is taken
    unheld = pt.unheld_acceleration_norm
    assert ct.unheld_acceleration_norm == pytest.approx(unheld, rel=1e-7, abs=1e-9)
    # both residuals are rounding (the robot can be held: B̃ has full row rank)
    assert ct.holding_residual <= 1e-9 * max(unheld, 1.0)
    assert pt.holding_residual <= 1e-9 * max(unheld, 1.0)
    task, contacts, q, v = ct.task, ct.contacts, ct.terms.q, ct.terms.v
    force = rng.normal(scale=10.0, size=task.dim)
    tau0 = rng.normal(scale=5.0, size=robot.num_actuated)
    for t0 in (None, tau0):
        for hold in (True, False):
            a = contact_ideal_torques(robot, q, task, contacts, force, t0, v=v, hold=hold, terms=ct)
            b = contact_ideal_torques(robot, q, task, contacts, force, t0, v=v, hold=hold, terms=pt)
            close(a, b, rtol, f"contact ideal torques (tau0 {t0 is not None}, hold {hold})")
    # the posture solve: (Φ_c + ρ I) Γ = S A_c⁻¹ A q̈_d, against the pure formulas (the ridged system is
    # ill-conditioned along the internal-force torques, so compare what Φ_c does with the answers)
    qdd = rng.normal(size=robot.nv)
    phi_c = pt.constrained_actuated_inverse_inertia
    rhs = pt.constrained_inverse_inertia_times(pt.terms.mass_matrix @ qdd)[robot.actuated_dofs]
    ridge = POSTURE_RIDGE * float(np.trace(phi_c)) / phi_c.shape[0]
    ref = np.linalg.solve(phi_c + ridge * np.eye(phi_c.shape[0]), rhs)
    got = ct._cfused.posture(qdd, POSTURE_RIDGE)
    close(phi_c @ got, phi_c @ ref, 1e-7, "Φ_c × posture torques")
    close(phi_c @ got, rhs, 1e-6, "Φ_c Γ = S A_c⁻¹ A q̈_d")
    return force


def draw_contacts(data, n_joints):
    count = data.draw(st.integers(1, 3))
    bodies = data.draw(st.lists(st.integers(0, n_joints - 1), min_size=count, max_size=count, unique=True))
    return tuple(Contact(f"body{b}", data.draw(KINDS), friction=0.8) for b in bodies)


@pytest.mark.slow
@settings(max_examples=120, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    root=st.sampled_from(["free_flyer", "fixed"]),
    n=st.integers(6, 14),
    axes=st.sampled_from(["linear", "angular", "full", (0, 2)]),
    data=st.data(),
)
def test_compiled_contact_terms_equal_the_qr_path_on_random_robots(seed, root, n, axes, data):
    robot, _ = random_robot(seed % 20_000, root=root, n_joints=n, gravity=True)
    contacts = draw_contacts(data, n)
    rng = np.random.default_rng(seed)
    q = robot.random_configuration(rng, position_range=0.5)
    v = rng.normal(size=robot.nv)
    task = wbc.Task("ee", axes)
    assume(check_random_state(robot, q, task, contacts, v, rng) is not None)


def check_random_state(robot, q, task, contacts, v, rng):
    """Compare both paths at one state: None when the pure path raises (then so does the compiled
    one, or it deferred), else whether the compiled core answered (and then agreed)."""
    ct, pt = both(robot, q, task, contacts, v)
    if not isinstance(pt, ContactTerms):
        assert ct is pt, "both paths raise the same error"
        return None
    try:
        pt.check_rank()
        pt._consistent_gram  # noqa: B018
    except (TaskBlockedError, RankDeficientError):
        # a rank decision: the pure path takes it, so the compiled core must have deferred
        assert not compiled(ct)
        return None
    if compiled(ct):
        compare(ct, pt, robot, rng)
        return True
    return False


@pytest.mark.slow
def test_most_random_states_take_the_compiled_contact_core():
    """Not a vacuous comparison: the compiled core answers most well-posed random states (it defers
    near the rank thresholds and where the contacts cannot hold the robot)."""
    took = []
    for seed in range(40):
        robot, _ = random_robot(seed, n_joints=12, gravity=True)
        rng = np.random.default_rng(seed)
        q = robot.random_configuration(rng, position_range=0.5)
        contacts = (Contact("body1", "point"), Contact(f"body{4 + seed % 6}", "surface"))
        got = check_random_state(robot, q, wbc.Task("ee"), contacts, rng.normal(size=robot.nv), rng)
        if got is not None:
            took.append(got)
    assert len(took) >= 20 and sum(took) >= 0.8 * len(took), (len(took), sum(took))


def test_compiled_contact_core_on_the_standing_humanoid_matches_pinocchio():
    robot = wbc.Robot.from_urdf(robot_spec("humanoid").urdf, free_flyer=True)
    model = robot.model
    q = pin.neutral(model)
    for side in ("left", "right"):
        for joint, angle in (("hip_pitch", -0.4), ("knee", 0.8), ("ankle_pitch", -0.4), ("elbow", -0.5)):
            q[model.joints[model.getJointId(f"{side}_{joint}")].idx_q] = angle
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    q[2] -= data.oMf[model.getFrameId("left_sole")].translation[2]
    rng = np.random.default_rng(3)
    task = wbc.Task("right_palm", "linear")
    for v in (np.zeros(robot.nv), rng.normal(scale=0.5, size=robot.nv)):
        ct, pt = both(robot, q, task, FEET, v)
        assert ct is not None, "the standing humanoid takes the compiled contact core"
        force = compare(ct, pt, robot, rng, rtol=1e-10)
        # Pinocchio's constrained dynamics with the compiled torques: the contact forces are λ(Γ),
        # the holding torques hold the robot still at v = 0, and the task acceleration the ideal
        # torques add to the holding ones is Λ_t⁻¹ F (the force F at the task frame, Eq. C6)
        tau = contact_ideal_torques(robot, q, task, FEET, force, v=v, terms=ct)
        qdd, lam = constrained_dynamics(robot, FEET, q, v, tau)
        close(ct.contact_forces(tau), lam, 1e-9, "λ(Γ) against pin.constraintDynamics")
        qdd_h, lam_h = constrained_dynamics(robot, FEET, q, v, ct.holding_torques)
        close(ct.contact_forces(ct.holding_torques), lam_h, 1e-9, "λ(Γ_h) against Pinocchio")
        jac = ct.terms.jacobian
        close(jac @ (qdd - qdd_h), ct.inverse_task_inertia @ force, 1e-8, "task acceleration of F")
        close(ct.produced_force(tau - ct.holding_torques), force, 1e-9, "X_c (Γ − Γ_h) = F")
        if not v.any():
            assert np.abs(qdd_h).max() < 1e-8, "the holding torques hold the robot still"


def test_the_controllers_run_on_the_compiled_core_and_agree_with_the_pure_path():
    """Both contact controllers of the standing scenario, with the posture spring and damper, give
    the pure path's torques, contact forces and produced force (the posture torques to the
    conditioning of the ridged solve)."""
    robot = wbc.Robot.from_urdf(robot_spec("humanoid").urdf, free_flyer=True)
    q0 = robot.neutral()
    model = robot.model
    for side in ("left", "right"):
        for joint, angle in (("hip_pitch", -0.25), ("knee", 0.5), ("ankle_pitch", -0.25)):
            q0[model.joints[model.getJointId(f"{side}_{joint}")].idx_q] = angle
    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)
    q0[2] -= data.oMf[model.getFrameId("left_sole")].translation[2]
    task = wbc.Task("right_palm", "linear")
    ctrls = make_contact_controllers(
        ("ideal", "qp"), robot, task, FEET, null_damping=10.0, null_stiffness=25.0, posture=q0
    )
    rng = np.random.default_rng(5)
    for _ in range(3):
        q = q0.copy()
        q[7:] += 0.02 * rng.normal(size=robot.nq - 7)
        v = rng.normal(scale=0.2, size=robot.nv)
        force = rng.normal(scale=20.0, size=3)
        for name, ctrl in ctrls.items():
            robot.state_cache.clear()
            terms = wbc.compute_terms(robot, q, task, v)
            a = ctrl.command(terms, v, force)
            assert "_cfused" in ctrl.shared(terms).__dict__
            with robot.pure_python():
                terms_p = wbc.compute_terms(robot, q, task, v)
                b = ctrl.command(terms_p, v, force)
                assert "_cfused" not in ctrl.shared(terms_p).__dict__
            close(a.tau, b.tau, 1e-5, f"{name} torques")
            close(a.contact_forces, b.contact_forces, 1e-5, f"{name} contact forces")
            close(a.force, b.force, 1e-6, f"{name} produced force")


def test_redundant_contacts_are_left_to_the_qr_path():
    """One rigid body held twice: the compiled core defers and the QR path raises as before."""
    robot = wbc.Robot.from_urdf(robot_spec("humanoid").urdf, free_flyer=True)
    q = robot.neutral()
    held = (Contact("left_sole"), Contact("left_foot"))
    robot.state_cache.clear()
    with pytest.raises(RedundantContactsError):
        compute_contact_terms(robot, q, wbc.Task("right_palm"), held)
    terms = wbc.compute_terms(robot, q, wbc.Task("right_palm"))
    terms._core()
    model, data = robot.model, robot.data
    ids = [robot.frame_id(c.frame) for c in held]
    jc = np.vstack([pin.computeFrameJacobian(model, data, q, i, pin.LOCAL) for i in ids])
    out: dict = {}
    code = fused.contact_core(
        terms._fused, terms.jacobian, jc, np.zeros(robot.nv), np.zeros(12), out, 1e-5, 1e-3, 1e-4
    )
    assert code == 2 and not out, "nothing stored: the contacts' rank is the QR path's decision"


def test_a_robot_that_cannot_be_held_is_left_to_the_qr_path():
    """One point contact under a floating base: B̃ lacks full row rank (more passive coordinates than
    contact rows), the compiled core defers, and the holding residual is the pure path's."""
    robot, _ = random_robot(7, n_joints=8, gravity=True)
    q = robot.random_configuration(np.random.default_rng(0))
    ct = compute_contact_terms(robot, q, wbc.Task("ee"), Contact("body3", "point"))
    assert "_cfused" not in ct.__dict__
    assert ct.holding_residual > 0


def test_singular_values_and_condition_estimates_against_lapack():
    rng = np.random.default_rng(0)
    for n in range(1, 7):
        for scale in (1.0, 1e-6, 1e6):
            a = rng.normal(size=(n, n)) * scale
            a[:, 0] *= 1e-5  # a small singular value, kept to high relative accuracy
            s = np.linalg.svd(a, compute_uv=False)
            close(fused.singular_values(a), s, 1e-13, f"singular values, n = {n}")
            assert fused.singular_values(a)[-1] == pytest.approx(s[-1], rel=1e-9)
    for n in (7, 12, 24, 48, 96):  # the contact factors: up to 96 stacked rows
        lower = np.tril(rng.normal(size=(n, n))) + n * np.eye(n)
        rc, _ = scipy.linalg.lapack.dtrcon(lower, norm="1", uplo="L")
        assert fused.trcon(lower) == pytest.approx(rc, rel=1e-11)
    with pytest.raises(ValueError):
        fused.singular_values(np.eye(7))


def test_the_compiled_contact_core_refuses_bad_arguments():
    robot = wbc.Robot.from_urdf(robot_spec("humanoid").urdf, free_flyer=True)
    q = robot.neutral()
    terms = wbc.compute_terms(robot, q, wbc.Task("right_palm"))
    terms._core()
    fc, nv = terms._fused, robot.nv
    jc = np.zeros((6, nv))
    with pytest.raises(ValueError):
        fused.contact_core(fc, terms.jacobian, jc.astype(np.float32), np.zeros(nv), np.zeros(6), {}, 1, 1, 1)
    with pytest.raises(ValueError):
        fused.contact_core(fc, terms.jacobian, np.zeros((6, nv - 1)), np.zeros(nv), np.zeros(6), {}, 1, 1, 1)
    with pytest.raises(ValueError):
        fused.contact_core(fc, terms.jacobian, jc, np.zeros(nv + 1), np.zeros(6), {}, 1, 1, 1)
    with pytest.raises(ValueError):
        fused.contact_core(fc, terms.jacobian[:2], jc, np.zeros(nv), np.zeros(6), {}, 1, 1, 1)
    with pytest.raises(TypeError):
        fused.ContactCore()
    # a zero contact row: J_c is rank deficient, nothing stored
    out: dict = {}
    assert fused.contact_core(fc, terms.jacobian, jc, np.zeros(nv), np.zeros(6), out, 1e-5, 1e-3, 1e-4) == 2
    assert not out


def test_an_extension_without_the_contact_core_takes_the_pure_path(monkeypatch):
    """An editable install whose ``wbc._fused`` predates the contact core (not rebuilt after an
    update) runs the contact terms on the pure-Python path instead of failing."""
    from wbc.dynamics import contact_terms

    monkeypatch.setattr(contact_terms, "_CONTACT_CORE", None)
    robot = wbc.Robot.from_urdf(robot_spec("humanoid").urdf, free_flyer=True)
    q = robot.neutral()
    task = wbc.Task("right_palm")
    ct = compute_contact_terms(robot, q, task, FEET)
    assert "_cfused" not in ct.__dict__
    assert np.isfinite(contact_ideal_torques(robot, q, task, FEET, [1.0, 0, 0], terms=ct)).all()
