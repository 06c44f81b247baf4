"""The QP with contact forces: equals the contact ideal when nothing binds, keeps the limits and
the cones when they bind, is optimal (against an independent solver), fails safely."""

from __future__ import annotations

import importlib.util
import sys
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import qpsolvers
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import wbc
from wbc.control.contact_mappings import contact_ideal_torques
from wbc.control.qp import ContactQPController
from wbc.control.solution import ContactSolution
from wbc.dynamics.contact_terms import RedundantContactsError, compute_contact_terms
from wbc.model.contacts import Contact
from wbc.model.random_robots import random_robot

sys.path.insert(0, str(Path(__file__).parent))
from test_contact_terms import FEET, constrained_dynamics, crouched, load_humanoid, random_state  # noqa: E402

#: the reference solver of the optimality checks: DAQP (the ``[solvers]`` extra) through qpsolvers
needs_daqp = pytest.mark.skipif(
    importlib.util.find_spec("daqp") is None,
    reason="needs daqp, the reference QP solver: pip install -e '.[solvers]' (or pip install daqp)",
)


def reference(mats) -> np.ndarray:
    """The same QP solved by DAQP (an exact dual active-set solver) through qpsolvers, on the
    Jacobi-scaled problem (unit-diagonal Hessian), independently of the controller's code."""
    d = 1.0 / np.sqrt(mats.H.diagonal())
    c = max(1.0, float(np.abs(mats.ideal / d).max()))
    sd = c * d
    hs = mats.H * d * d[:, None]
    gs = mats.g * d / c
    kw = {}
    if mats.G.shape[0]:
        gm = mats.G * sd
        norms = np.linalg.norm(gm, axis=1)
        norms[norms == 0] = 1.0
        kw = {"G": gm / norms[:, None], "h": mats.u / norms}
    lb = np.where(np.isfinite(mats.lower), mats.lower / sd, -1e20)
    ub = np.where(np.isfinite(mats.upper), mats.upper / sd, 1e20)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        z = qpsolvers.solve_qp(hs, gs, lb=lb, ub=ub, solver="daqp", **kw)
    return None if z is None else z * sd


def feet(mu=0.7, **kw):
    return tuple(
        Contact(c.frame, "surface", friction=mu, half_length=0.12, half_width=0.05, **kw) for c in FEET
    )


@pytest.fixture(scope="module")
def humanoid():
    robot = load_humanoid()
    return robot, crouched(robot)


TASK = wbc.Task("right_palm")


def check_solution(sol: ContactSolution, qp: ContactQPController, ct):
    """Torques finite, in the box; contact forces those of the torques; cones kept (if solved)."""
    assert np.isfinite(sol.tau).all()
    assert (sol.tau >= qp.torque_lower).all() and (sol.tau <= qp.torque_upper).all()
    assert np.allclose(sol.contact_forces, ct.contact_forces(sol.tau), rtol=1e-12, atol=1e-9)
    scale = max(1.0, float(np.abs(sol.contact_forces).max()))
    if sol.success:
        assert sol.cone_margin >= -1e-9 * scale
        for c, f in sol.forces_by_contact().items():
            assert next(x for x in qp.contacts if x.frame == c).violation(f) <= 1e-9 * scale


# ---------------------------------------------------------------- nothing binds: the ideal
def test_equals_the_contact_ideal_when_nothing_binds(humanoid):
    robot, q = humanoid
    rng = np.random.default_rng(0)
    qp = ContactQPController(robot, TASK, FEET)
    for _ in range(3):
        v = rng.normal(scale=0.2, size=robot.nv)
        force = rng.normal(scale=10.0, size=3)
        # (Γ₀ of 1 N·m per joint: its null-space part then keeps the soles inside their cones;
        # 5 N·m per joint asks 2e2 N of the hand, whose removal moves the whole body, C13)
        tau0 = rng.normal(scale=1.0, size=robot.num_actuated)
        sol = qp.solve(q, v, force, tau0)
        expected = contact_ideal_torques(robot, q, TASK, FEET, force, tau0, v=v)
        assert sol.solver_status == "skipped" and sol.success
        assert np.array_equal(sol.tau, expected)
        assert np.allclose(sol.force, force, rtol=1e-9, atol=1e-9)
        assert sol.cone_margin > 0
    # hold=False: X_c Γ = F
    free = ContactQPController(robot, TASK, FEET, hold=False, torque_limits=1e4)
    v = np.zeros(robot.nv)
    wbc_force = np.array([5.0, 0.0, 0.0])
    sol = free.solve(q, v, wbc_force)
    expected = contact_ideal_torques(robot, q, TASK, FEET, wbc_force, hold=False, v=v)
    if sol.solver_status == "skipped":
        assert np.array_equal(sol.tau, expected)
    assert np.allclose(sol.force, wbc_force, atol=1e-6)


# ---------------------------------------------------------------- binding cones and limits
@needs_daqp
@pytest.mark.parametrize(
    "mu, force, limit",
    [
        (0.002, [100.0, 0.0, 0.0], 1e4),  # friction binds (internal forces redistribute λ)
        (0.05, [0.0, 300.0, 0.0], 1e4),
        (0.7, [600.0, 0.0, 0.0], None),  # a big push: torque limits and CoP bind
        (0.7, [0.0, 0.0, -400.0], None),
        (0.3, [300.0, 200.0, -100.0], None),
    ],
)
def test_binding_cones_and_limits_are_kept_and_optimal(humanoid, mu, force, limit):
    robot, q = humanoid
    cs = feet(mu)
    qp = ContactQPController(robot, TASK, cs, torque_limits=limit)
    v = np.zeros(robot.nv)
    force = np.array(force)
    sol = qp.solve(q, v, force)
    assert sol.success and sol.solver_status in ("PROXQP_SOLVED", "active_set") and sol.polished
    # ProxSuite (+ polish) and the active-set method alone give the same torques
    prox = ContactQPController(robot, TASK, cs, torque_limits=limit, shortcut=False).solve(q, v, force)
    assert prox.solver_status == "PROXQP_SOLVED" and prox.polished and prox.iterations > 0
    # (1e-8: H has eigenvalues ~1e-8 of its largest along the internal-force torques, which only
    # the ε-term fixes; every solver's answer is that accurate along them, module doc)
    assert np.abs(prox.tau - sol.tau).max() <= 1e-8 * np.abs(sol.tau).max()
    ct = compute_contact_terms(robot, q, TASK, cs, v)
    check_solution(sol, qp, ct)
    ideal = contact_ideal_torques(robot, q, TASK, cs, force, terms=ct)
    mats = qp.matrices(ct, force)
    assert mats.violation(ideal) > 0  # something does bind
    ref = reference(mats)
    assert ref is not None
    scale = abs(float(mats.g @ ref)) + abs(float(ref @ mats.H @ ref)) + 1e-300
    assert mats.objective(sol.tau) <= mats.objective(ref) + 1e-10 * scale
    assert np.abs(sol.tau - ref).max() <= 1e-8 * np.abs(ref).max()  # unique: the same torques
    # the torques through Pinocchio's constrained dynamics cause the reported contact forces
    _, lam = constrained_dynamics(robot, cs, q, v, sol.tau)
    assert np.allclose(lam, sol.contact_forces, rtol=1e-9, atol=1e-7)


@pytest.mark.slow
@needs_daqp
@settings(max_examples=25)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(8, 12),
    mu=st.floats(0.05, 1.0),
    limit=st.floats(5.0, 200.0),
    data=st.data(),
)
def test_random_robots_against_an_independent_solver(seed, n, mu, limit, data):
    robot, _ = random_robot(seed, n_joints=n, gravity=True, torque_limit=limit)
    count = data.draw(st.integers(1, 2))
    bodies = data.draw(st.lists(st.integers(0, n - 1), min_size=count, max_size=count, unique=True))
    contacts = tuple(
        Contact(f"body{b}", data.draw(st.sampled_from(["point", "surface", "grasp"])), friction=mu)
        for b in bodies
    )
    rng = np.random.default_rng(seed)
    q, v = random_state(robot, rng)
    v *= 0.1
    task = wbc.Task("ee")
    try:
        ct = compute_contact_terms(robot, q, task, contacts, v)
        ct.check_rank()
    except wbc.RankDeficientError:
        assume(False)
    assume(float(np.linalg.cond(ct.actuated_task_map)) < 1e5)
    force = rng.normal(scale=20.0, size=3)
    qp = ContactQPController(robot, task, contacts)
    sol = qp.solve(q, v, force, terms=ct)
    check_solution(sol, qp, ct)
    mats = qp.matrices(ct, force)
    if sol.solver_status == "skipped":
        assert np.array_equal(sol.tau, contact_ideal_torques(robot, q, task, contacts, force, terms=ct))
        return
    ref = reference(mats)
    if not sol.success:
        # flagged fallback: the independent solver must not find a feasible point either
        assert sol.fallback and sol.status in ("infeasible", "max_iter", "solver_error")
        if ref is not None and sol.status == "infeasible":
            tol = 1e-6 * max(1.0, float(np.abs(mats.u).max()), float(np.abs(ref).max()))
            assert mats.violation(ref) > tol
        return
    assert ref is not None
    scale = abs(float(mats.g @ ref)) + abs(float(ref @ mats.H @ ref)) + 1e-300
    assert mats.objective(sol.tau) <= mats.objective(ref) + 1e-8 * scale
    assert np.abs(sol.tau - ref).max() <= 1e-6 * np.abs(ref).max()  # unique: the same torques


def test_warm_started_sequence_equals_fresh_solves(humanoid):
    robot, q = humanoid
    cs = feet(0.05)
    qp = ContactQPController(robot, TASK, cs, torque_limits=1e4)
    v = np.zeros(robot.nv)
    prox = ContactQPController(robot, TASK, cs, torque_limits=1e4, shortcut=False)
    statuses = []
    for fx in (300.0, 320.0, 340.0, 360.0):
        force = np.array([fx, 50.0, 0.0])
        a = qp.solve(q, v, force)
        b = ContactQPController(robot, TASK, cs, torque_limits=1e4).solve(q, v, force)
        c = prox.solve(q, v, force)  # persistent ProxSuite problem, updated and warm-started
        assert a.success and b.success and c.success and c.solver_status == "PROXQP_SOLVED"
        assert np.abs(a.tau - b.tau).max() <= 1e-8 * np.abs(b.tau).max()
        assert np.abs(c.tau - b.tau).max() <= 1e-7 * np.abs(b.tau).max()
        statuses.append(a.solver_status)
    assert statuses[1:] == ["active_set"] * 3  # warm-started from the previous working set


@needs_daqp
def test_binding_limits_do_not_throw_the_robot_around():
    """The standing humanoid on a slippery floor asked for 250 N sideways: the torque limits bind.
    A force-only primary would reach ~225 N by accelerating the body at ~7e4 rad/s² (the force
    null space free) and load one foot with ~4900 N; the null-space motion term keeps the
    accelerations at those of the ideal torques for the same force and the weight on both feet."""
    import dataclasses

    from wbc.sim.contact_plant import contact_initial_state
    from wbc.sim.plant import build_robot, scenario_task
    from wbc.sim.scenario import load_scenario

    sc = load_scenario("humanoid_standing_push")
    robot, task = build_robot(sc), scenario_task(sc)
    q, v = contact_initial_state(robot, sc)
    slippery = [dataclasses.replace(c, friction=0.05) for c in sc.contacts]
    limits = (robot.torque_lower, robot.torque_upper)
    force = np.array([0.0, 250.0, 0.0])
    ct = compute_contact_terms(robot, q, task, slippery, v)
    qp = ContactQPController(robot, task, slippery, torque_limits=limits)
    sol = qp.solve(q, v, force, terms=ct)
    assert sol.success and sol.active_limits.size > 0
    check_solution(sol, qp, ct)
    produced = float(np.linalg.norm(sol.force))
    assert 150.0 < produced < 250.0
    # the ideal torques for the force produced (limits ignored) accelerate the robot this much
    same = contact_ideal_torques(robot, q, task, slippery, sol.force, v=v, terms=ct)
    assert np.abs(ct.acceleration(sol.tau)).max() < 1.5 * np.abs(ct.acceleration(same)).max()
    normals = sol.contact_forces[[2, 8]]
    weight = pin.computeTotalMass(robot.model) * 9.81
    # both soles loaded (122 / 643 N with the constrained weight of C11; 515 / 256 N with the
    # free-floating one before; the force-only primary: one sole at 10 N, the other 4.9 kN)
    assert normals.min() > 0.1 * weight and normals.sum() < 1.5 * weight
    # the independent solver finds the same torques on the same problem
    ref = reference(qp.matrices(ct, force))
    assert np.abs(sol.tau - ref).max() <= 1e-8 * np.abs(ref).max()
    # a smaller motion weight buys force with motion (the trade-off is monotone)
    greedy = ContactQPController(robot, task, slippery, torque_limits=limits, motion_weight=1e-4)
    more = greedy.solve(q, v, force, terms=ct)
    assert np.linalg.norm(more.force) > produced + 10.0
    assert np.abs(ct.acceleration(more.tau)).max() > 5 * np.abs(ct.acceleration(sol.tau)).max()


# ---------------------------------------------------------------- failures
def test_infeasible_gives_a_flagged_finite_fallback(humanoid):
    robot, q = humanoid
    # each foot must press 600 N (1200 N > the 754 N weight) with 5 N·m of torque: impossible
    qp = ContactQPController(robot, TASK, feet(min_normal_force=600.0), torque_limits=5.0)
    sol = qp.solve(q, np.zeros(robot.nv), np.zeros(3))
    assert sol.fallback and sol.status == "infeasible" and not sol.success
    assert "cannot hold" in sol.message
    assert np.isfinite(sol.tau).all() and np.all(np.abs(sol.tau) <= 5.0)
    assert sol.cone_margin < 0
    # the next step with a feasible problem is solved again
    ok = ContactQPController(robot, TASK, feet(), torque_limits=5.0)
    assert np.isfinite(ok.solve(q, np.zeros(robot.nv), np.zeros(3)).tau).all()


def test_bad_inputs(humanoid):
    robot, q = humanoid
    qp = ContactQPController(robot, TASK, FEET)
    v = np.zeros(robot.nv)
    with pytest.raises(wbc.InvalidInputError, match="shape"):
        qp.solve(q[:-1], v, np.zeros(3))
    with pytest.raises(wbc.InvalidInputError, match="shape"):
        qp.solve(q, v, np.zeros(4))
    with pytest.raises(wbc.InvalidInputError, match="shape"):
        qp.solve(q, v, np.zeros(3), np.zeros(3))
    with pytest.raises(wbc.InvalidInputError, match="unknown or managed ProxSuite setting"):
        ContactQPController(robot, TASK, FEET, eps_absolute=1e-9)
    with pytest.raises(wbc.InvalidInputError, match="secondary_weight"):
        ContactQPController(robot, TASK, FEET, secondary_weight=0.0)
    with pytest.raises(wbc.InvalidInputError, match="motion_weight"):
        ContactQPController(robot, TASK, FEET, motion_weight=-1.0)
    with pytest.raises(wbc.UnknownFrameError):
        ContactQPController(robot, TASK, Contact("nowhere"))
    other = compute_contact_terms(robot, q, TASK, FEET[:1])
    with pytest.raises(wbc.InvalidInputError, match="another robot, task or contacts"):
        qp.solve(q, v, np.zeros(3), terms=other)
    for bad_q, bad_v, bad_f in (
        (np.full(robot.nq, np.nan), v, np.zeros(3)),
        (q, np.full(robot.nv, np.inf), np.zeros(3)),
        (q, v, np.array([np.nan, 1.0, 0.0])),
    ):
        sol = qp.solve(bad_q, bad_v, bad_f)
        assert sol.fallback and sol.status == "invalid_input" and "not finite" in sol.message
        assert np.isfinite(sol.tau).all()
    # redundant contacts: a flagged fallback, not an exception
    red = ContactQPController(robot, TASK, (Contact("left_sole"), Contact("left_foot")))
    sol = red.solve(q, v, np.zeros(3))
    assert sol.fallback and sol.status == "solver_error" and "redundant" in sol.message
    assert np.isfinite(sol.tau).all()
    with pytest.raises(RedundantContactsError):
        compute_contact_terms(robot, q, TASK, (Contact("left_sole"), Contact("left_foot")))


def test_standing_with_gravity_holds_still(humanoid):
    """hold=True, F = 0, gravity on, v = 0: the QP's torques keep the robot still (solved by the
    ideal: feet flat carry the weight inside the cones)."""
    robot, q = humanoid
    sol = ContactQPController(robot, TASK, FEET).solve(q, np.zeros(robot.nv), np.zeros(3))
    assert sol.solver_status == "skipped"
    qdd, lam = constrained_dynamics(robot, FEET, q, np.zeros(robot.nv), sol.tau)
    assert np.abs(qdd).max() < 1e-9
    assert lam[2] + lam[8] == pytest.approx(pin.computeTotalMass(robot.model) * 9.81, rel=1e-9)
    assert sol.holding_residual < 1e-9


def test_cannot_hold_and_blocked_task_are_said(humanoid):
    robot, q = humanoid
    # one point contact under a floating humanoid: it cannot be held; the solution says so
    sol = ContactQPController(robot, TASK, Contact("left_sole", "point")).solve(q, None, np.zeros(3))
    assert sol.holding_residual > 1.0 and "cannot hold the robot still" in sol.message
    assert np.isfinite(sol.tau).all()
    # a task frame on a held foot: Λ_t does not exist; flagged fallback with the holding torques
    qp = ContactQPController(robot, wbc.Task("left_foot"), FEET)
    sol = qp.solve(q, None, np.ones(3))
    assert sol.fallback and sol.status == "solver_error" and "hold some task direction" in sol.message
    ct = compute_contact_terms(robot, q, wbc.Task("left_foot"), FEET)
    held = np.clip(ct.holding_torques, qp.torque_lower, qp.torque_upper)
    assert np.array_equal(sol.tau, held) and sol.cone_margin > 0


def test_active_set_message_says_where_it_started():
    """The first binding solve starts from the rows the ideal torques violate (there is no
    previous step), the next from the previous step's active set; the message says which."""
    import dataclasses

    from wbc.sim.contact_plant import contact_initial_state
    from wbc.sim.plant import build_robot, scenario_task
    from wbc.sim.scenario import load_scenario

    sc = load_scenario("humanoid_standing_push")
    robot, task = build_robot(sc), scenario_task(sc)
    q, v = contact_initial_state(robot, sc)
    slippery = [dataclasses.replace(c, friction=0.05) for c in sc.contacts]  # the cones bind
    qp = ContactQPController(robot, task, slippery)
    first = qp.solve(q, v, np.array([0.0, 150.0, 0.0]))
    second = qp.solve(q, v, np.array([0.0, 151.0, 0.0]))
    assert first.solver_status == second.solver_status == "active_set"
    assert "rows the ideal torques violate" in first.message
    assert "previous step's active set" in second.message
