"""Contact-aware controllers: the generalized transpose refused, holding, posture, QP vs ideal."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import linprog

from wbc.control.contact_controllers import make_contact_controllers
from wbc.dynamics.terms import TaskTerms
from wbc.exceptions import InvalidInputError, UndefinedMappingError
from wbc.model.contacts import stacked_cone
from wbc.sim.contact_plant import build_contact_plant, contact_initial_state
from wbc.sim.plant import build_robot, scenario_task
from wbc.sim.scenario import load_scenario


@pytest.fixture(scope="module")
def standing():
    sc = load_scenario("humanoid_standing_push")
    robot = build_robot(sc)
    task = scenario_task(sc)
    q, v = contact_initial_state(robot, sc)
    return sc, robot, task, q, v


def test_generalized_transpose_is_refused_with_contacts(standing):
    sc, robot, task, _, _ = standing
    with pytest.raises(UndefinedMappingError, match="momentum"):
        make_contact_controllers(["generalized_transpose"], robot, task, sc.contacts)


def test_unknown_controller_and_missing_posture(standing):
    sc, robot, task, _, _ = standing
    with pytest.raises(InvalidInputError, match="valid with contacts"):
        make_contact_controllers(["pid"], robot, task, sc.contacts)
    with pytest.raises(InvalidInputError, match="posture"):
        make_contact_controllers(["ideal"], robot, task, sc.contacts, null_stiffness=1.0)


def test_ideal_holds_the_standing_humanoid_still(standing):
    """With F = 0 the holding torques keep the robot at rest: no motion in 0.3 s, cones respected."""
    sc, robot, task, q0, v0 = standing
    ctrl = make_contact_controllers(["ideal"], robot, task, sc.contacts)["ideal"]
    plant = build_contact_plant(robot, sc, q0)
    q, v = q0.copy(), v0.copy()
    for _ in range(300):
        cmd = ctrl.command(TaskTerms(robot, q, task, v), v, np.zeros(task.dim))
        q, v = plant.step(q, v, robot.full_torque(cmd.tau_applied))
    assert np.abs(v).max() < 1e-6
    assert np.abs(q - q0).max() < 1e-6
    # the contact forces the controller predicts are those of the plant, and they carry the weight
    np.testing.assert_allclose(cmd.contact_forces, plant.contact_forces, rtol=1e-6, atol=1e-6)
    weight = sum(robot.model.inertias[j].mass for j in range(robot.model.njoints)) * 9.81
    assert cmd.contact_forces[[2, 8]].sum() == pytest.approx(weight, rel=1e-6)
    assert cmd.cone_violation == 0.0


def test_forces_are_produced_and_qp_equals_ideal_when_nothing_binds(standing):
    sc, robot, task, q, v = standing
    ctrls = make_contact_controllers(["ideal", "qp"], robot, task, sc.contacts, null_damping=sc.null_damping)
    terms = TaskTerms(robot, q, task, v)
    fd = np.array([5.0, -2.0, 3.0])
    ideal = ctrls["ideal"].command(terms, v, fd)
    qp = ctrls["qp"].command(terms, v, fd)
    np.testing.assert_allclose(ideal.force, fd, atol=1e-8)
    assert ideal.limits_hit.size == 0 and ideal.cone_violation == 0.0
    np.testing.assert_allclose(qp.tau, ideal.tau, rtol=0, atol=1e-9 * np.abs(ideal.tau).max())
    assert not qp.fallback


def test_qp_keeps_the_contacts_inside_their_cones_where_ideal_does_not(standing):
    """A sideways push on a slippery floor (μ = 0.05): the ideal torques would make the soles slip,
    the QP's keep them in their contact wrench cones and still produce nearly the force."""
    sc, robot, task, q, v = standing
    slippery = [dataclasses.replace(c, friction=0.05) for c in sc.contacts]
    ctrls = make_contact_controllers(["ideal", "qp"], robot, task, slippery)
    terms = TaskTerms(robot, q, task, v)
    fd = np.array([0.0, 150.0, 0.0])
    ideal = ctrls["ideal"].command(terms, v, fd)
    qp = ctrls["qp"].command(terms, v, fd)
    assert ideal.limits_hit.size == 0 and ideal.cone_violation > 1.0
    assert not qp.fallback and qp.limits_hit.size == 0
    assert qp.cone_violation < 1e-6
    # the QP trades some force for less whole-body motion when the cones bind (its motion weight,
    # docs/contacts.md): measured 4.5 N off 150 N here with the soles' twisting-moment rows (0.12 N
    # without them). The exact force is feasible (an LP by scipy finds torques in the box whose
    # contact forces are inside every cone); the QP's answer is at least as good for its objective.
    np.testing.assert_allclose(qp.force, fd, atol=0.05 * 150)
    ct = ctrls["qp"].shared(terms)
    k = robot.num_actuated
    x0, lam0 = ct.produced_force(np.zeros(k)), ct.contact_forces(np.zeros(k))
    xmap = np.column_stack([ct.produced_force(e) - x0 for e in np.eye(k)])
    kmap = np.column_stack([ct.contact_forces(e) - lam0 for e in np.eye(k)])
    cmat, lower = stacked_cone(slippery)
    exact = linprog(
        np.zeros(k),
        A_ub=-(cmat @ kmap),
        b_ub=cmat @ lam0 - lower,
        A_eq=xmap,
        b_eq=fd - x0 + xmap @ ct.holding_torques,
        bounds=list(zip(robot.torque_lower, robot.torque_upper, strict=True)),
        method="highs",
    )
    assert exact.status == 0, exact.message
    mats = ctrls["qp"].qp.matrices(ct, fd, ctrls["qp"].tau0(terms, v))
    assert mats.violation(exact.x) < 1e-6
    assert mats.objective(qp.tau) <= mats.objective(exact.x) + 1e-9 * abs(mats.objective(exact.x))


def test_posture_spring_brings_a_joint_back(standing):
    sc, robot, task, q0, v0 = standing
    ctrl = make_contact_controllers(
        ["ideal"], robot, task, sc.contacts, null_damping=10.0, null_stiffness=25.0, posture=q0
    )["ideal"]
    plant = build_contact_plant(robot, sc, q0)
    j = robot.model.idx_qs[robot.model.getJointId("left_elbow")]
    q, v = q0.copy(), v0.copy()
    q[j] += 0.2
    for _ in range(1500):
        cmd = ctrl.command(TaskTerms(robot, q, task, v), v, np.zeros(task.dim))
        q, v = plant.step(q, v, robot.full_torque(cmd.tau_applied))
    assert abs(q[j] - q0[j]) < 0.02  # 10 % of the offset after 1.5 s (time constant 0.2 s)


def test_posture_torques_are_the_best_contact_consistent_posture_acceleration(standing):
    """Γ₀ minimises ‖q̈(Γ) − q̈_d‖_A over Γ (q̈(Γ) = A_c⁻¹ Sᵀ Γ): no perturbation does better."""
    import pinocchio as pin

    sc, robot, task, q0, _ = standing
    ctrl = make_contact_controllers(
        ["ideal"], robot, task, sc.contacts, null_damping=10.0, null_stiffness=25.0, posture=q0
    )["ideal"]
    rng = np.random.default_rng(3)
    q = pin.integrate(robot.model, q0, rng.normal(scale=0.05, size=robot.nv))
    v = rng.normal(size=robot.nv)
    terms = TaskTerms(robot, q, task, v)
    tau0 = ctrl.tau0(terms, v)
    ct = ctrl.shared(terms)
    qdd_d = -10.0 * v - 25.0 * pin.difference(robot.model, q0, q)
    A = terms.mass_matrix

    def cost(tau):
        e = ct.constrained_inverse_inertia_times(robot.full_torque(tau)) - qdd_d
        return float(e @ A @ e)

    best = cost(tau0)
    assert best < cost(np.zeros(robot.num_actuated))
    for _ in range(20):
        assert best <= cost(tau0 + rng.normal(scale=1.0, size=robot.num_actuated)) + 1e-9 * best


def test_task_held_by_the_contacts_falls_back_to_holding(standing):
    """A task frame the contacts hold still has no task force: the ideal controller holds the
    robot (flagged) instead of raising in the middle of a run."""
    sc, robot, task, q, v = standing
    from wbc.model.contacts import Contact
    from wbc.model.task import Task

    held = Task("left_sole", "linear")
    ctrl = make_contact_controllers(["ideal"], robot, held, sc.contacts)["ideal"]
    cmd = ctrl.command(TaskTerms(robot, q, held, v), v, np.array([1.0, 0.0, 0.0]))
    assert cmd.damped and "blocked" in cmd.status
    np.testing.assert_allclose(cmd.tau, ctrl.shared(TaskTerms(robot, q, held, v)).holding_torques)
    with pytest.raises(InvalidInputError, match="friction_sides"):
        Contact("left_sole", friction_sides=10**8)


def test_interrupted_run_counts_only_the_recorded_steps(standing):
    """Ctrl-C while a step is being written: the summary's step count is that of the file."""
    from wbc.sim.run import RunInterrupted, prepare, simulate

    sc = standing[0].with_duration(0.05)

    class StopAt:
        def __init__(self, n):
            self.n, self.written = n, 0

        def begin_run(self, run, **kw):
            pass

        def write_step(self, run, t, **kw):
            if self.written == self.n:
                raise KeyboardInterrupt
            self.written += 1

        def end_run(self, run, summary, **kw):
            self.summary = summary

    rec = StopAt(17)
    with pytest.raises(RunInterrupted) as info:
        simulate(prepare(sc), "qp", recorder=rec)
    assert info.value.metrics.steps == rec.written == 17
    assert rec.summary["steps"] == "17"


def test_qp_controllers_copy_and_pickle_mid_run(standing):
    """A QP controller with a live ProxSuite problem deep-copies and pickles (multiprocessing):
    the copy drops the backend problem and rebuilds it, and its next commands are the original's."""
    import copy
    import pickle

    from wbc.control.controllers import QPControllerAdapter, make_controller

    sc, robot, task, q, v = standing
    slippery = [dataclasses.replace(c, friction=0.05) for c in sc.contacts]  # the cones bind
    contact_qp = make_contact_controllers(["qp"], robot, task, slippery)["qp"]
    free_qp = make_controller("qp", robot, task, 2.0)
    warm_qp = QPControllerAdapter(robot, task, 2.0, shortcut=False)  # ProxSuite at every step
    fd = np.array([0.0, 150.0, 0.0])
    for ctrl in (contact_qp, free_qp, warm_qp):
        first = ctrl.command(TaskTerms(robot, q, task, v), v, fd)
        if ctrl is warm_qp:
            assert ctrl.qp._qp is not None  # a live backend problem is held
        for clone in (copy.deepcopy(ctrl), pickle.loads(pickle.dumps(ctrl))):
            assert clone.__dict__.get("qp") is not ctrl.__dict__.get("qp")
            a = ctrl.command(TaskTerms(robot, q, task, v), v, 1.1 * fd)
            b = clone.command(TaskTerms(clone.robot, q, task, v), v, 1.1 * fd)
            np.testing.assert_allclose(b.tau, a.tau, rtol=1e-7, atol=1e-7 * np.abs(a.tau).max())
        assert first.tau.shape == (robot.num_actuated,)


def test_posture_torques_shared_only_between_the_same_gains_and_posture(standing):
    """The controllers of a step share the posture torques of the state (computed once) only when
    their gains and posture are the same; each gets its own copy."""
    import pinocchio as pin

    sc, robot, task, q0, _ = standing
    kw = dict(null_damping=10.0, null_stiffness=25.0, posture=q0)
    both = make_contact_controllers(["ideal", "qp"], robot, task, sc.contacts, **kw)
    other = make_contact_controllers(["ideal"], robot, task, sc.contacts, **{**kw, "null_stiffness": 5.0})
    moved = make_contact_controllers(
        ["ideal"],
        robot,
        task,
        sc.contacts,
        **{**kw, "posture": pin.integrate(robot.model, q0, 0.01 * np.ones(robot.nv))},
    )
    rng = np.random.default_rng(4)
    q = pin.integrate(robot.model, q0, rng.normal(scale=0.05, size=robot.nv))
    v = rng.normal(size=robot.nv)

    def alone(ctrl):  # the posture torques at fresh terms of the same state
        return ctrl.tau0(TaskTerms(robot, q, task, v), v)

    terms = TaskTerms(robot, q, task, v)
    a = both["ideal"].tau0(terms, v)
    b = both["qp"].tau0(terms, v)
    assert np.array_equal(a, b) and a is not b
    assert np.array_equal(b, alone(both["qp"]))
    for ctrl in (other["ideal"], moved["ideal"]):
        shared = ctrl.tau0(terms, v)  # same terms, other gains or posture: not the cached ones
        assert np.array_equal(shared, alone(ctrl)) and not np.allclose(shared, a)
    both["ideal"].tau0(terms, v)  # cached again with these gains, this posture and v
    v2 = v + 0.1  # another velocity: not the cached torques
    assert np.array_equal(both["qp"].tau0(terms, v2), alone_v(both["qp"], robot, q, task, v, v2))


def alone_v(ctrl, robot, q, task, v, v2):
    """The posture torques with the velocity v2 at fresh terms of (q, v)."""
    return ctrl.tau0(TaskTerms(robot, q, task, v), v2)
