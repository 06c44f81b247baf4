"""One controller and one mapping per concept, contacts an optional argument.

``QPController(..., contacts=)``, ``ideal_torques`` / ``achieved_force`` / ``compute_terms(...,
contacts=)`` against their thin aliases (bit for bit), against Pinocchio's constrained dynamics
(physics), against qpsolvers backends and an independent reference solver (optimality); copies,
pickles and the options that do not apply.
"""

from __future__ import annotations

import copy
import pickle
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import qpsolvers
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import wbc
from wbc.control.contact_mappings import contact_ideal_torques
from wbc.control.contact_qp import ContactQP
from wbc.control.qp import ContactQPController, FreeQP, QPController
from wbc.control.solution import ContactSolution, Solution
from wbc.dynamics.contact_terms import ContactTerms, compute_contact_terms
from wbc.model.contacts import Contact
from wbc.model.random_robots import random_robot

sys.path.insert(0, str(Path(__file__).parent))
from test_contact_qp import TASK, feet, reference  # noqa: E402
from test_contact_terms import FEET, constrained_dynamics, crouched, load_humanoid, random_state  # noqa: E402

#: binding cases of the standing humanoid (friction, then torque limits and CoP bind)
BINDING = [(0.05, [0.0, 300.0, 0.0], 1e4), (0.7, [600.0, 0.0, 0.0], None)]


@pytest.fixture(scope="module")
def humanoid():
    robot = load_humanoid()
    return robot, crouched(robot)


def task_acceleration_map(robot, q, task, contacts):
    """(J, Λ_t⁻¹ = J A_c⁻¹ Jᵀ) by dense NumPy from Pinocchio's CRBA and frame Jacobians: the contact
    rows in the contact frames (as ``pin.constraintDynamics``), the task rows world-aligned."""
    model, data = robot.model, robot.model.createData()
    a = pin.crba(model, data, q)
    a = np.triu(a) + np.triu(a, 1).T
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    rows = []
    for c in contacts:
        jc = pin.getFrameJacobian(model, data, model.getFrameId(c.frame), pin.LOCAL)
        rows.append(jc[: c.dim])
    jc = np.vstack(rows)
    ainv = np.linalg.inv(a)
    ac_inv = ainv - ainv @ jc.T @ np.linalg.solve(jc @ ainv @ jc.T, jc @ ainv)
    j = pin.getFrameJacobian(model, data, model.getFrameId(task.frame), pin.LOCAL_WORLD_ALIGNED)[:3]
    return j, j @ ac_inv @ j.T


# ---------------------------------------------------------------- the controller
@pytest.mark.parametrize("mu, force, limit", BINDING)
def test_qp_controller_with_contacts_is_the_contact_qp(humanoid, mu, force, limit):
    robot, q = humanoid
    cs = feet(mu)
    v = np.random.default_rng(1).normal(scale=0.1, size=robot.nv)
    force = np.array(force)
    one = QPController(robot, TASK, limit, contacts=cs)
    alias = ContactQPController(robot, TASK, cs, torque_limits=limit)
    assert isinstance(one, QPController) and isinstance(alias, QPController)
    assert type(one) is ContactQP and type(QPController(robot, TASK)) is FreeQP
    a, b = one.solve(q, v, force), alias.solve(q, v, force=force)
    assert type(a) is Solution and ContactSolution is Solution and wbc.ContactSolution is wbc.Solution
    assert np.array_equal(a.tau, b.tau) and a.solver_status == b.solver_status
    assert a.success and a.polished and a.contacts == cs and a.solver == "proxsuite"
    assert a.is_optimal()
    # q̈ and λ of the result are those of Pinocchio's constrained dynamics at these torques
    qdd, lam = constrained_dynamics(robot, cs, q, v, a.tau)
    assert np.allclose(a.acceleration, qdd, rtol=1e-8, atol=1e-8 * max(1.0, float(np.abs(qdd).max())))
    assert np.allclose(a.contact_forces, lam, rtol=1e-9, atol=1e-7)


@pytest.mark.parametrize("solver", ["daqp", "quadprog", "clarabel"])
@pytest.mark.parametrize("mu, force, limit", BINDING)
def test_qpsolvers_backends_with_contacts(humanoid, solver, mu, force, limit):
    """Every qpsolvers backend solves the contact QP (shortcut off: the backend at every step);
    after the polish all give ProxSuite's torques, the KKT-verified optimum that DAQP called
    directly on the same matrices also finds."""
    if solver not in qpsolvers.available_solvers:
        pytest.skip(f"{solver} is not installed")
    robot, q = humanoid
    cs = feet(mu)
    v = np.zeros(robot.nv)
    force = np.array(force)
    prox = QPController(robot, TASK, limit, contacts=cs, shortcut=False).solve(q, v, force)
    ctrl = QPController(robot, TASK, limit, solver, contacts=cs, shortcut=False)
    sol = ctrl.solve(q, v, force)
    assert sol.success and sol.polished and sol.solver == solver
    assert isinstance(sol.raw, qpsolvers.Solution)
    assert sol.solver_status not in ("skipped", "active_set")
    assert np.abs(sol.tau - prox.tau).max() <= 1e-7 * np.abs(prox.tau).max()
    assert sol.check().optimal
    ct = compute_contact_terms(robot, q, TASK, cs, v)
    ref = reference(ctrl.matrices(ct, force))
    assert np.abs(sol.tau - ref).max() <= 1e-7 * np.abs(ref).max()


def test_backend_answer_unpolished_and_cold_proxsuite(humanoid):
    robot, q = humanoid
    cs = feet(0.05)
    v = np.zeros(robot.nv)
    force = np.array([0.0, 300.0, 0.0])
    warm = QPController(robot, TASK, 1e4, contacts=cs, shortcut=False).solve(q, v, force)
    cold = QPController(robot, TASK, 1e4, contacts=cs, shortcut=False, warm_start=False)
    sol = cold.solve(q, v, force)
    assert sol.success and sol.polished and cold._qp is None  # nothing kept: cold
    assert np.abs(sol.tau - warm.tau).max() <= 1e-8 * np.abs(warm.tau).max()
    raw = QPController(robot, TASK, 1e4, "daqp", contacts=cs, shortcut=False, polish=False).solve(q, v, force)
    assert raw.success and not raw.polished
    assert np.abs(raw.tau - warm.tau).max() <= 1e-5 * np.abs(warm.tau).max()


def test_the_controller_copies_and_pickles(humanoid):
    """Deep copies and pickles solve as the original (ProxSuite and a qpsolvers backend, with and
    without contacts); a shallow copy's settings are its own."""
    robot, q = humanoid
    cs = feet(0.05)
    v = np.zeros(robot.nv)
    force = np.array([0.0, 300.0, 0.0])
    for ctrl in (
        QPController(robot, TASK, 1e4, contacts=cs),
        QPController(robot, TASK, 1e4, "daqp", contacts=cs),
        QPController(robot, TASK, 50.0),
        QPController(robot, TASK, 50.0, "daqp"),
    ):
        first = ctrl.solve(q, v, force)
        for other in (copy.deepcopy(ctrl), pickle.loads(pickle.dumps(ctrl))):
            assert type(other) is type(ctrl) and other.solver == ctrl.solver
            # (the copy keeps the working set: it may take the active-set path where the first
            # step ran the backend; both are the optimum, to the 1e-8 of the internal-force directions)
            assert np.abs(other.solve(q, v, force).tau - first.tau).max() <= 1e-7 * np.abs(first.tau).max()
        shallow = copy.copy(ctrl)
        shallow.shortcut = False
        assert ctrl.shortcut is True
        ctrl.set_torque_limits(20.0)
        assert np.array_equal(ctrl.torque_upper, np.full(robot.num_actuated, 20.0))
    assert "contacts=" in repr(QPController(robot, TASK, contacts=cs))


# ---------------------------------------------------------------- the mappings
def test_ideal_torques_with_contacts_by_constrained_dynamics(humanoid):
    """ideal_torques(..., contacts=) is the alias bit for bit, and the torques beyond holding cause
    the task acceleration Λ_t⁻¹ F under the contacts (Pinocchio's constrained dynamics, Λ_t by
    dense NumPy); achieved_force(..., contacts=) gives F back."""
    robot, q = humanoid
    rng = np.random.default_rng(3)
    j, lam_t_inv = task_acceleration_map(robot, q, TASK, FEET)
    for _ in range(3):
        v = rng.normal(scale=0.2, size=robot.nv)
        force = rng.normal(scale=10.0, size=3)
        tau0 = rng.normal(size=robot.num_actuated)
        tau = wbc.ideal_torques(robot, q, TASK, force, tau0, contacts=FEET, v=v)
        assert np.array_equal(tau, contact_ideal_torques(robot, q, TASK, FEET, force, tau0, v=v))
        hold = wbc.ideal_torques(robot, q, TASK, np.zeros(3), contacts=FEET, v=v)
        qdd, _ = constrained_dynamics(robot, FEET, q, v, tau)
        qdd_h, _ = constrained_dynamics(robot, FEET, q, v, hold)
        assert np.allclose(j @ (qdd - qdd_h), lam_t_inv @ force, rtol=1e-7, atol=1e-8)
        back = wbc.achieved_force(robot, q, TASK, tau, contacts=FEET, v=v)
        assert np.allclose(back, force, rtol=1e-8, atol=1e-8)
        raw = wbc.ideal_torques(robot, q, TASK, force, contacts=FEET, v=v, hold=False)
        assert np.allclose(
            wbc.achieved_force(robot, q, TASK, raw, contacts=FEET, hold=False), force, atol=1e-8
        )
    # at rest the holding torques hold the robot still
    hold = wbc.ideal_torques(robot, q, TASK, np.zeros(3), contacts=FEET)
    qdd, _ = constrained_dynamics(robot, FEET, q, np.zeros(robot.nv), hold)
    assert np.abs(qdd).max() < 1e-8


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(8, 12), kind=st.sampled_from(["point", "surface", "grasp"]))
def test_ideal_torques_with_contacts_on_random_robots(seed, n, kind):
    """Free-floating random robots under gravity, v ≠ 0, one contact: the task-force part of the
    torques causes Λ_t⁻¹ F under the contact (constrained dynamics; Λ_t by dense NumPy)."""
    robot, _ = random_robot(seed, n_joints=n, gravity=True)
    contacts = (Contact(f"body{n // 3}", kind, friction=0.7),)
    task = wbc.Task("ee")
    rng = np.random.default_rng(seed)
    q, v = random_state(robot, rng)
    v *= 0.1
    try:
        ct = wbc.compute_terms(robot, q, task, v, contacts=contacts)
        ct.check_rank()
    except wbc.WbcError:
        assume(False)
    assume(float(np.linalg.cond(ct.actuated_task_map)) < 1e4)
    assert isinstance(ct, ContactTerms) and ct is compute_contact_terms(robot, q, task, contacts, v)
    force = rng.normal(scale=5.0, size=3)
    tau = wbc.ideal_torques(robot, q, task, force, contacts=contacts, v=v, hold=False)
    zero = np.zeros(robot.num_actuated)
    j, lam_t_inv = task_acceleration_map(robot, q, task, contacts)
    qdd, _ = constrained_dynamics(robot, contacts, q, v, tau)
    qdd_0, _ = constrained_dynamics(robot, contacts, q, v, zero)
    expect = lam_t_inv @ force
    assert np.allclose(
        j @ (qdd - qdd_0), expect, rtol=1e-6, atol=1e-7 * max(1.0, float(np.abs(expect).max()))
    )


def test_options_that_do_not_apply_are_refused(humanoid):
    robot, q = humanoid
    f = np.zeros(3)
    bad = wbc.InvalidInputError
    with pytest.raises(bad, match="hold applies only with contacts"):
        QPController(robot, TASK, hold=False)
    with pytest.raises(bad, match="motion_weight applies only with contacts"):
        QPController(robot, TASK, motion_weight=0.5)
    with pytest.raises(bad, match="exact_force is not available with contacts"):
        QPController(robot, TASK, contacts=FEET, exact_force=True)
    with pytest.raises(bad, match="hold applies only with contacts"):
        wbc.ideal_torques(robot, q, TASK, f, hold=True)
    with pytest.raises(bad, match="compensate applies without contacts"):
        wbc.ideal_torques(robot, q, TASK, f, contacts=FEET, compensate=True)
    with pytest.raises(bad, match="hold and v apply only with contacts"):
        wbc.achieved_force(robot, q, TASK, np.zeros(robot.num_actuated), v=np.zeros(robot.nv))
    with pytest.raises(bad, match="damping applies without contacts"):
        wbc.achieved_force(robot, q, TASK, np.zeros(robot.num_actuated), contacts=FEET, damping=0.1)
    t = wbc.compute_terms(robot, q, TASK)
    with pytest.raises(bad, match="terms= applies with contacts"):
        wbc.compute_terms(robot, q, TASK, terms=t)
    with pytest.raises(wbc.UndefinedMappingError, match="not defined with contacts"):
        wbc.generalized_jacobian(robot, q, TASK, contacts=FEET)
    with pytest.raises(wbc.UndefinedMappingError, match="not defined with contacts"):
        wbc.generalized_transpose_torques(robot, q, TASK, f, contacts=FEET)
    with pytest.raises(bad, match="give the desired force once"):
        ContactQPController(robot, TASK, FEET).solve(q, None, f, force=f)


def test_an_empty_contact_list_is_no_contact_for_the_mappings():
    robot = wbc.load_robot("space_arm")
    q = robot.random_configuration(np.random.default_rng(0))
    task = wbc.Task("ee")
    force = np.array([1.0, -2.0, 0.5])
    assert np.array_equal(
        wbc.ideal_torques(robot, q, task, force, contacts=(), hold=False),
        wbc.ideal_torques(robot, q, task, force),
    )
    assert np.array_equal(
        wbc.generalized_jacobian(robot, q, task, contacts=()), wbc.generalized_jacobian(robot, q, task)
    )


# ---------------------------------------------------------------- QPController and the whole-body controller
@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    root=st.sampled_from(["free_flyer", "fixed"]),
    passive=st.integers(0, 1),
    limit=st.floats(0.5, 5.0),
)
def test_qp_controller_is_the_whole_body_controller_with_one_force_task(seed, root, passive, limit):
    """With one force task, no contacts, no compensation and binding torque limits, the QP
    controller's lexicographic optimum (force error in the Λ⁻¹ metric, then the Φ-closest to Γ₀
    among its minimisers) is the whole-body controller's (a force level, then the acceleration
    energy): over the minimisers X Γ is fixed, so ‖(I − EEᵀ) R (Γ − Γ₀)‖² and ‖R (Γ − Γ₀)‖² differ
    by a constant and the two secondaries have the same minimiser."""
    robot, _ = random_robot(seed, root=root, n_joints=6, passive_mid=passive, torque_limit=limit)
    rng = np.random.default_rng(seed)
    q = robot.random_configuration(rng)
    v = rng.normal(scale=0.1, size=robot.nv)
    force = rng.normal(scale=20.0, size=3)
    tau0 = rng.normal(scale=0.3 * limit, size=robot.num_actuated)
    try:
        t = wbc.compute_terms(robot, q, wbc.Task("ee"))
        t.check_rank()
    except wbc.WbcError:
        assume(False)
    assume(float(np.linalg.cond(t.torque_to_force @ t.torque_to_force.T)) < 1e6)
    qp = QPController(robot, wbc.Task("ee")).solve(q, v, force, tau0)
    wb = wbc.WholeBodyController(robot, [wbc.ForceTask("ee", force=force)]).solve(q, v, tau0)
    assert qp.success and wb.status == "solved"
    assume(qp.solver_status != "skipped")  # the limits bind (else both are ideal_torques, tested elsewhere)
    assert np.abs(qp.tau - wb.tau).max() <= 1e-6 * max(1.0, float(np.abs(qp.tau).max()))


def test_bad_contact_arguments_get_project_errors(humanoid):
    robot, q = humanoid
    f = np.zeros(3)
    bad = wbc.InvalidInputError
    for call in (
        lambda: wbc.ideal_torques(robot, q, TASK, f, contacts=5),
        lambda: QPController(robot, TASK, contacts=5),
        lambda: wbc.generalized_jacobian(robot, q, TASK, contacts=5),
    ):
        with pytest.raises(bad, match="contacts must be a wbc.Contact or a sequence"):
            call()
    two = [TASK, wbc.Task("left_palm")]
    with pytest.raises(bad, match="with contacts the task is one wbc.Task"):
        wbc.ideal_torques(robot, q, two, np.zeros(6), contacts=FEET)
    with pytest.raises(bad, match="with contacts the task is one wbc.Task"):
        wbc.compute_terms(robot, q, two, contacts=FEET)
    ct = wbc.compute_terms(robot, q, TASK, contacts=FEET)
    with pytest.raises(bad, match="terms must be the wbc.TaskTerms"):
        wbc.compute_terms(robot, q, TASK, contacts=FEET, terms=ct)
    with pytest.raises(bad, match="terms must be the wbc.TaskTerms"):
        QPController(robot, TASK).solve(q, None, f, terms=ct)
    # a non-finite velocity: flagged fallback, and no made-up acceleration
    v = np.zeros(robot.nv)
    v[3] = np.nan
    sol = QPController(robot, TASK, contacts=FEET).solve(q, v, np.array([1.0, 0.0, 0.0]))
    assert sol.status == "invalid_input" and sol.fallback and sol.acceleration is None
    # hold=None is the default (True), as in the mappings
    assert QPController(robot, TASK, contacts=FEET, hold=None).hold is True


def test_the_alias_is_importable_where_it_was():
    from wbc.control import contact_qp

    assert contact_qp.ContactQPController is wbc.ContactQPController
    assert issubclass(wbc.ContactQPController, QPController)
