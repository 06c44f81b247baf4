"""The torque-limited QP controller: ideal torques when no limit binds, the bounded
least-squares optimum when limits bind, finite fallbacks on failure, every installed backend.

Every check uses an independent dense computation of the paper's quantities (explicit A⁻¹, no
Cholesky/QR of wbc.dynamics.terms): X = Λ J A⁻¹ Sᵀ (Eq. 23), Λ⁻¹ = J A⁻¹ Jᵀ, and the force error in the
dynamically consistent metric ‖X Γ − F‖_{Λ⁻¹} = ‖Gᵀ (X Γ − F)‖ with Λ⁻¹ = G Gᵀ.
"""

from __future__ import annotations

import functools
import sys

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import lsq_linear

import wbc
from wbc.control.qp import QPController
from wbc.control.qp_backends import PIP_PACKAGES
from wbc.control.solution import STATUSES, Solution
from wbc.exceptions import InvalidInputError, RankDeficientError, SolverError, UnknownFrameError
from wbc.model.catalog import robot_spec
from wbc.model.examples import two_mass_robot
from wbc.model.random_robots import ROOTS, random_robot

HYP = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

QPSOLVERS_BACKENDS = ("osqp", "daqp", "quadprog", "clarabel", "proxqp")


def _installed(name: str) -> bool:
    try:
        import qpsolvers
    except ImportError:
        return False
    return name in qpsolvers.available_solvers


# ---------------------------------------------------------------------- independent references
def dense_reference(robot: wbc.Robot, q: np.ndarray, task: wbc.Task):
    """X (m × k), G (m × m, Λ⁻¹ = G Gᵀ), A, J from explicit inverses (no wbc.dynamics.terms code)."""
    model = robot.model
    data = model.createData()
    A = pin.crba(model, data, q)
    A = np.triu(A) + np.triu(A, 1).T
    fid = model.getFrameId(task.frame)
    J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[list(task.rows)]
    Ainv = np.linalg.inv(A)
    lam_inv = J @ Ainv @ J.T
    X = np.linalg.solve(lam_inv, J @ Ainv @ robot.selection.T)
    G = np.linalg.cholesky(0.5 * (lam_inv + lam_inv.T))
    return X, G, A


def weighted_error(X, G, tau, force) -> float:
    """‖X Γ − F‖ in the Λ⁻¹ metric (the QP's primary objective, square-rooted)."""
    return float(np.linalg.norm(G.T @ (X @ tau - force)))


def lsq_optimum(X, G, force, lower, upper) -> tuple[np.ndarray, float]:
    """The bounded least-squares optimum min ‖Gᵀ (X Γ − F)‖, lower ≤ Γ ≤ upper (scipy BVLS)."""
    res = lsq_linear(G.T @ X, G.T @ force, bounds=(lower, upper), method="bvls", tol=1e-15, max_iter=10000)
    return res.x, weighted_error(X, G, res.x, force)


def scaled(tau, lower, upper):
    """The ideal torques scaled uniformly into the limits (independent implementation)."""
    alpha = 1.0
    for t, lo, hi in zip(tau, lower, upper, strict=True):
        if t > hi:
            alpha = min(alpha, hi / t)
        elif t < lo:
            alpha = min(alpha, lo / t)
    return alpha * tau


@functools.cache
def shipped(name: str, gravity: bool) -> tuple[wbc.Robot, wbc.Task]:
    spec = robot_spec(name)
    robot = wbc.Robot.from_urdf(
        spec.urdf, free_flyer=spec.free_flyer, unactuated=spec.unactuated, gravity=gravity
    )
    return robot, wbc.Task(spec.end_effector, spec.task_axes)


def random_state(robot: wbc.Robot, rng: np.random.Generator):
    q = robot.random_configuration(rng)
    v = rng.normal(scale=2.0, size=robot.nv)
    return q, v


robots = st.builds(
    lambda seed, root, n, passive, gravity: random_robot(
        seed, root=root, n_joints=n, passive_mid=passive if n > 3 else 0, gravity=gravity
    )[0],
    st.integers(0, 10**6),
    st.sampled_from(ROOTS),
    st.integers(3, 9),
    st.integers(0, 2),
    st.booleans(),
)
axes = st.sampled_from(["linear", "angular", "full", (0, 1), (0, 2, 4)])


def well_posed(robot, q, task, max_cond=1e5) -> bool:
    """X of full rank with a moderate condition number (the ideal mapping is then exact)."""
    t = wbc.compute_terms(robot, q, task)
    try:
        t.check_rank()
        t.task_inertia  # noqa: B018  (J A⁻¹ Jᵀ invertible)
    except RankDeficientError:
        return False
    return t.condition_number() < max_cond


# ---------------------------------------------------------------------- no limit binds → ideal
@pytest.mark.slow
@HYP
@given(
    robot=robots,
    task_axes=axes,
    seed=st.integers(0, 2**32 - 1),
    use_tau0=st.booleans(),
    infinite=st.booleans(),
    shortcut=st.booleans(),
)
def test_unconstrained_equals_ideal_on_random_robots(robot, task_axes, seed, use_tau0, infinite, shortcut):
    task = wbc.Task("ee", task_axes)
    rng = np.random.default_rng(seed)
    q, v = random_state(robot, rng)
    assume(well_posed(robot, q, task))
    force = rng.normal(scale=20.0, size=task.dim)
    tau0 = rng.normal(scale=5.0, size=robot.num_actuated) if use_tau0 else None
    ideal = wbc.ideal_torques(robot, q, task, force, tau0)
    limit = np.inf if infinite else 10.0 * float(np.abs(ideal).max()) + 1.0
    ctrl = QPController(robot, task, torque_limits=np.full(robot.num_actuated, limit), shortcut=shortcut)
    sol = ctrl.solve(q, v, force, tau0)
    assert sol.status == "solved" and not sol.fallback and sol.success
    assert (sol.solver_status == "skipped") == shortcut
    assert sol.active_limits.size == 0
    assert np.linalg.norm(sol.tau - ideal) <= 1e-6 * np.linalg.norm(ideal) + 1e-12
    X, _, _ = dense_reference(robot, q, task)
    np.testing.assert_allclose(sol.force, X @ sol.tau, rtol=1e-6, atol=1e-8 * np.abs(force).max())
    np.testing.assert_allclose(sol.force, force, rtol=1e-6, atol=1e-6 * np.abs(force).max())


@pytest.mark.parametrize("name", ["space_arm", "humanoid", "two_mass", "planar_space_robot"])
@pytest.mark.parametrize("gravity", [False, True])
def test_unconstrained_equals_ideal_on_shipped_robots(name, gravity):
    robot, task = shipped(name, gravity)
    rng = np.random.default_rng(7)
    limits = np.full(robot.num_actuated, np.inf)
    solvers = [
        QPController(robot, task, torque_limits=limits, shortcut=False),
        QPController(robot, task, torque_limits=limits, shortcut=False, polish=False),
        QPController(robot, task, torque_limits=limits),
    ]
    for _ in range(4):
        q, v = random_state(robot, rng)
        force = rng.normal(scale=30.0, size=task.dim)
        tau0 = rng.normal(scale=2.0, size=robot.num_actuated)
        for t0 in (None, tau0):
            ideal = wbc.ideal_torques(robot, q, task, force, t0)
            for ctrl in solvers:
                sol = ctrl.solve(q, v, force, t0)
                assert sol.status == "solved" and not sol.fallback
                assert np.linalg.norm(sol.tau - ideal) <= 1e-6 * np.linalg.norm(ideal)


def test_two_mass_paper_example():
    """Eq. 30: Γ₂ = F_desired; with a 100 N limit and 150 N asked, 100 N is the optimum."""
    robot = two_mass_robot()
    task = wbc.Task("ee", (0,))
    ctrl = QPController(robot, task)
    q = np.array([0.3, -0.2])
    sol = ctrl.solve(q, np.array([0.5, -1.0]), [40.0])
    np.testing.assert_allclose(sol.tau, [40.0], rtol=1e-12)
    np.testing.assert_allclose(sol.force, [40.0], rtol=1e-12)
    sol = ctrl.solve(q, np.zeros(2), [150.0])
    np.testing.assert_allclose(sol.tau, [100.0])
    np.testing.assert_allclose(sol.force, [100.0])
    assert sol.active_limits.tolist() == [0] and sol.status == "solved"


# ---------------------------------------------------------------------- limits bind → optimum
def check_constrained_optimum(robot, task, q, v, force, tau0, lower, upper, sol):
    assert sol.status == "solved" and not sol.fallback, sol.message
    assert np.all(np.isfinite(sol.tau))
    assert np.all(sol.tau <= upper + 1e-9) and np.all(sol.tau >= lower - 1e-9)
    X, G, _ = dense_reference(robot, q, task)
    err = weighted_error(X, G, sol.tau, force)
    _, err_ref = lsq_optimum(X, G, force, lower, upper)
    scale = float(np.linalg.norm(G.T @ force))
    # within 0.1 % of the bounded least-squares optimum (absolute floor 1e-6 ‖F‖ for F reachable)
    assert err <= err_ref * (1 + 1e-3) + 1e-6 * scale, (err, err_ref, scale)
    ideal = wbc.ideal_torques(robot, q, task, force, tau0)
    for other in (np.clip(ideal, lower, upper), scaled(ideal, lower, upper)):
        assert err <= weighted_error(X, G, other, force) * (1 + 1e-9) + 1e-9 * scale
    # active_limits are exactly the torques at a limit
    at = np.flatnonzero(
        (np.abs(sol.tau - lower) <= 1e-9 * np.maximum(1, np.abs(lower)))
        | (np.abs(sol.tau - upper) <= 1e-9 * np.maximum(1, np.abs(upper)))
    )
    assert sol.active_limits.tolist() == at.tolist()
    np.testing.assert_allclose(sol.force, X @ sol.tau, rtol=1e-7, atol=1e-9 * scale)
    return err, err_ref


@pytest.mark.slow
@HYP
@given(
    robot=robots,
    task_axes=axes,
    seed=st.integers(0, 2**32 - 1),
    use_tau0=st.booleans(),
    magnitude=st.floats(0.5, 4.0),
)
def test_binding_limits_give_the_bounded_least_squares_optimum(robot, task_axes, seed, use_tau0, magnitude):
    task = wbc.Task("ee", task_axes)
    rng = np.random.default_rng(seed)
    q, v = random_state(robot, rng)
    assume(well_posed(robot, q, task))
    k = robot.num_actuated
    lower = -rng.uniform(0.5, 5.0, k)
    upper = rng.uniform(0.5, 5.0, k)
    force = rng.normal(size=task.dim)
    tau0 = rng.normal(scale=2.0, size=k) if use_tau0 else None
    ideal = wbc.ideal_torques(robot, q, task, force, tau0)
    # scale the force so that the ideal torques exceed the limits by `magnitude`
    worst = max(float(np.max(ideal / upper)), float(np.max(ideal / lower)), 1e-12)
    force = force * magnitude / worst
    ctrl = QPController(robot, task, torque_limits=(lower, upper))
    sol = ctrl.solve(q, v, force, tau0)
    check_constrained_optimum(robot, task, q, v, force, tau0, lower, upper, sol)


@pytest.mark.parametrize("name", ["space_arm", "humanoid", "dual_arm_satellite"])
def test_binding_limits_on_shipped_robots(name):
    robot, task = shipped(name, True)
    rng = np.random.default_rng(11)
    ctrl = QPController(robot, task)  # the robot's URDF effort limits
    lower, upper = robot.torque_lower, robot.torque_upper
    bound = 0
    for _ in range(6):
        q, v = random_state(robot, rng)
        force = rng.normal(size=3) * rng.uniform(200, 3000)
        tau0 = rng.normal(scale=5.0, size=robot.num_actuated)
        sol = ctrl.solve(q, v, force, tau0)
        check_constrained_optimum(robot, task, q, v, force, tau0, lower, upper, sol)
        bound += sol.active_limits.size > 0
    assert bound >= 3  # the test exercised binding limits


@pytest.mark.parametrize("name", ["space_arm", "humanoid"])
def test_unpolished_qp_at_tight_tolerance_is_within_a_tenth_of_a_percent(name):
    """The ε-QP as ProxSuite solves it (no polish) with eps_abs = 1e-9 already meets the 0.1 %
    bound: ε = 1e-8 (relative to the primary's scale) perturbs the optimum by less."""
    robot, task = shipped(name, True)
    rng = np.random.default_rng(13)
    raw = QPController(robot, task, polish=False, shortcut=False, eps_abs=1e-9)
    for _ in range(6):
        q, v = random_state(robot, rng)
        force = rng.normal(size=3) * rng.uniform(200, 3000)
        tau0 = rng.normal(scale=5.0, size=robot.num_actuated)
        sol = raw.solve(q, v, force, tau0)
        assert sol.status == "solved" and not sol.polished
        assert np.all(sol.tau <= robot.torque_upper + 1e-9)
        assert np.all(sol.tau >= robot.torque_lower - 1e-9)
        X, G, _ = dense_reference(robot, q, task)
        _, err_ref = lsq_optimum(X, G, force, robot.torque_lower, robot.torque_upper)
        err = weighted_error(X, G, sol.tau, force)
        assert err <= err_ref * (1 + 1e-3) + 1e-3 * np.linalg.norm(G.T @ force)


def test_polished_answer_does_not_depend_on_epsilon():
    """The polish returns the lexicographic optimum (the limit ε → 0): ε only shapes the
    backend's problem."""
    robot, task = shipped("humanoid", True)
    rng = np.random.default_rng(17)
    controllers = [QPController(robot, task, secondary_weight=w) for w in (1e-8, 1e-5, 1e-2)]
    for _ in range(5):
        q, v = random_state(robot, rng)
        force = rng.normal(size=3) * 400.0
        tau0 = rng.normal(scale=3.0, size=robot.num_actuated)
        taus = [c.solve(q, v, force, tau0).tau for c in controllers]
        for tau in taus[1:]:
            np.testing.assert_allclose(tau, taus[0], rtol=0, atol=1e-7 * np.abs(taus[0]).max())


def test_torques_do_not_depend_on_velocity_or_gravity():
    """h(q, v) drops out of F(Γ) (module docstring): same torques at any v, gravity on or off."""
    with_g, task = shipped("space_arm", True)
    without_g, _ = shipped("space_arm", False)
    rng = np.random.default_rng(19)
    a, b = QPController(with_g, task), QPController(without_g, task)
    for _ in range(4):
        q, _ = random_state(with_g, rng)
        force = rng.normal(size=3) * 2000.0
        ref = b.solve(q, np.zeros(with_g.nv), force)
        for v in (rng.normal(scale=3.0, size=with_g.nv), np.zeros(with_g.nv)):
            sol = a.solve(q, v, force)
            np.testing.assert_allclose(sol.tau, ref.tau, rtol=1e-9, atol=1e-9)
            assert not np.allclose(sol.acceleration, ref.acceleration)  # q̈ does depend on h


def test_reachable_force_under_binding_limits_is_exact():
    """Limits bind on the ideal torques but another torque vector still makes F exactly."""
    robot, task = shipped("humanoid", True)
    rng = np.random.default_rng(5)
    ctrl = QPController(robot, task)
    hits = 0
    for _ in range(20):
        q, v = random_state(robot, rng)
        force = rng.normal(size=3) * 150.0
        ideal = wbc.ideal_torques(robot, q, task, force)
        sol = ctrl.solve(q, v, force)
        X, G, _ = dense_reference(robot, q, task)
        _, err_ref = lsq_optimum(X, G, force, robot.torque_lower, robot.torque_upper)
        if np.any(ideal > robot.torque_upper) or np.any(ideal < robot.torque_lower):
            if err_ref < 1e-9 * np.linalg.norm(G.T @ force):
                hits += 1
                np.testing.assert_allclose(sol.force, force, rtol=1e-8, atol=1e-8)
    assert hits >= 2


def test_accelerations_satisfy_the_dynamics():
    robot, task = shipped("space_arm", True)
    rng = np.random.default_rng(3)
    ctrl = QPController(robot, task)
    for _ in range(3):
        q, v = random_state(robot, rng)
        sol = ctrl.solve(q, v, rng.normal(size=3) * 500.0)
        _, _, A = dense_reference(robot, q, task)
        h = pin.nonLinearEffects(robot.model, robot.model.createData(), q, v)
        np.testing.assert_allclose(
            A @ sol.acceleration + h, robot.full_torque(sol.tau), atol=1e-8 * (1 + np.abs(h).max())
        )


# ---------------------------------------------------------------------- exact-force mode
def test_exact_force_mode():
    robot, task = shipped("humanoid", True)
    rng = np.random.default_rng(2)
    ctrl = QPController(robot, task, exact_force=True)
    q, v = random_state(robot, rng)
    force = rng.normal(size=3) * 10.0
    sol = ctrl.solve(q, v, force)
    np.testing.assert_allclose(sol.tau, wbc.ideal_torques(robot, q, task, force), rtol=1e-6)
    # unreachable: infeasible, reported, finite fallback = the scaled ideal torques
    force = force / np.linalg.norm(force) * 1e5
    sol = ctrl.solve(q, v, force)
    assert sol.status == "infeasible" and sol.fallback and not sol.success
    assert "PRIMAL_INFEASIBLE" in sol.solver_status
    ideal = wbc.ideal_torques(robot, q, task, force)
    np.testing.assert_allclose(sol.tau, scaled(ideal, robot.torque_lower, robot.torque_upper), rtol=1e-12)
    # the controller recovers at the next step
    assert ctrl.solve(q, v, force * 1e-4).status == "solved"


def test_exact_force_under_binding_limits():
    robot, task = shipped("humanoid", False)
    rng = np.random.default_rng(9)
    ctrl = QPController(robot, task, exact_force=True)
    soft = QPController(robot, task)
    done = active_set = 0
    for _ in range(20):
        q, v = random_state(robot, rng)
        force = rng.normal(size=3) * 150.0
        ideal = wbc.ideal_torques(robot, q, task, force)
        if not (np.any(ideal > robot.torque_upper) or np.any(ideal < robot.torque_lower)):
            continue
        sol = ctrl.solve(q, v, force)
        if sol.status != "solved":
            assert sol.status == "infeasible" and sol.fallback
            continue
        done += 1
        np.testing.assert_allclose(sol.force, force, rtol=1e-7, atol=1e-7)
        assert np.all(np.abs(sol.tau) <= robot.torque_upper + 1e-9)
        np.testing.assert_allclose(soft.solve(q, v, force).tau, sol.tau, rtol=1e-6, atol=1e-6)
        via_backend = QPController(robot, task, exact_force=True, shortcut=False).solve(q, v, force)
        np.testing.assert_allclose(via_backend.tau, sol.tau, rtol=0, atol=1e-7 * np.abs(sol.tau).max())
        active_set += sol.solver_status == "active_set"
    assert done >= 2 and active_set >= 1


# ---------------------------------------------------------------------- failures → fallbacks
@pytest.fixture
def arm():
    robot, task = shipped("space_arm", True)
    rng = np.random.default_rng(1)
    q, v = random_state(robot, rng)
    return robot, task, q, v


def assert_fallback(sol: Solution, robot, status: str):
    assert isinstance(sol, Solution)
    assert sol.status == status and sol.fallback and not sol.success
    assert np.all(np.isfinite(sol.tau))
    assert np.all(sol.tau <= robot.torque_upper + 1e-12)
    assert np.all(sol.tau >= robot.torque_lower - 1e-12)


@pytest.mark.parametrize("where", ["q", "v", "force", "tau0"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_input_gives_a_fallback(arm, where, bad):
    robot, task, q, v = arm
    force = np.array([3000.0, -200.0, 100.0])
    tau0 = np.ones(robot.num_actuated)
    args = {"q": q.copy(), "v": v.copy(), "force": force.copy(), "tau0": tau0.copy()}
    args[where][1] = bad
    ctrl = QPController(robot, task)
    sol = ctrl.solve(args["q"], args["v"], args["force"], args["tau0"])
    assert_fallback(sol, robot, "invalid_input")
    assert sol.solver_status == "not_run"
    name = {"q": "q", "v": "v", "force": "force_desired", "tau0": "tau0"}[where]
    assert f"{name} is not finite at indices [1]" in sol.message
    if where == "q":
        np.testing.assert_array_equal(sol.tau, 0.0)
        assert sol.acceleration is None
    else:
        clean = {"force": force, "tau0": tau0}
        f = force.copy() if where != "force" else np.where(np.isfinite(args["force"]), args["force"], 0.0)
        t0 = tau0 if where != "tau0" else np.where(np.isfinite(args["tau0"]), args["tau0"], 0.0)
        del clean
        ideal = wbc.ideal_torques(robot, q, task, f, t0)
        np.testing.assert_allclose(
            sol.tau, scaled(ideal, robot.torque_lower, robot.torque_upper), rtol=1e-9, atol=1e-12
        )
    # the next, valid, step is solved normally
    assert ctrl.solve(q, v, force).status == "solved"


def test_not_converged_gives_a_fallback(arm):
    robot, task, q, v = arm
    force = np.array([5000.0, -3000.0, 2000.0])
    # by default the active-set method solves this step without the backend
    sol = QPController(robot, task, max_iter=1).solve(q, v, force)
    assert sol.success and sol.solver_status == "active_set" and sol.active_limits.size
    ctrl = QPController(robot, task, max_iter=1, shortcut=False)  # the backend runs
    sol = ctrl.solve(q, v, force)
    assert_fallback(sol, robot, "max_iter")
    assert sol.solver_status == "PROXQP_MAX_ITER_REACHED"
    ideal = wbc.ideal_torques(robot, q, task, force)
    np.testing.assert_allclose(sol.tau, scaled(ideal, robot.torque_lower, robot.torque_upper))
    np.testing.assert_allclose(sol.force, wbc.achieved_force(robot, q, task, sol.tau), rtol=1e-9)
    assert "fallback" in sol.message


def test_backend_exception_gives_a_fallback(arm, monkeypatch):
    robot, task, q, v = arm
    ctrl = QPController(robot, task, shortcut=False)

    def boom(*args, **kwargs):
        raise RuntimeError("simulated solver crash")

    monkeypatch.setattr(ctrl, "_solve_proxsuite", boom)
    sol = ctrl.solve(q, v, [10.0, 0.0, 0.0])
    assert_fallback(sol, robot, "solver_error")
    assert "simulated solver crash" in sol.message


def test_backend_nan_answer_gives_a_fallback(arm, monkeypatch):
    robot, task, q, v = arm
    ctrl = QPController(robot, task, shortcut=False)
    real = ctrl._solve_proxsuite

    def nan_answer(*args, **kwargs):
        res = real(*args, **kwargs)
        res.x = np.full_like(res.x, np.nan)
        return res

    monkeypatch.setattr(ctrl, "_solve_proxsuite", nan_answer)
    sol = ctrl.solve(q, v, [10.0, 0.0, 0.0])
    assert_fallback(sol, robot, "solver_error")


@HYP
@given(seed=st.integers(0, 2**32 - 1), nan_mask=st.integers(0, 15))
def test_never_nan_torques(seed, nan_mask):
    robot, task = shipped("space_arm", False)
    rng = np.random.default_rng(seed)
    q, v = random_state(robot, rng)
    force = rng.normal(size=3) * 10 ** rng.uniform(-2, 5)
    tau0 = rng.normal(size=robot.num_actuated) * 10 ** rng.uniform(-2, 3)
    for i, arr in enumerate((q, v, force, tau0)):
        if nan_mask >> i & 1:
            arr[rng.integers(arr.size)] = np.nan
    sol = QPController(robot, task).solve(q, v, force, tau0)
    assert np.all(np.isfinite(sol.tau))
    assert np.all(np.abs(sol.tau) <= robot.torque_upper + 1e-9)
    assert sol.status in STATUSES
    assert sol.fallback == (nan_mask != 0)


def test_inputs_too_large_for_float64():
    """An int beyond float range raises (like a wrong shape); finite forces that overflow the
    ideal torques give a flagged fallback at the limits, not a zero "optimum"; a force 1e200
    times the limits is solved at once by the active-set method (no backend iterations)."""
    arm = wbc.Robot.from_urdf(robot_spec("space_arm").urdf, free_flyer=True, gravity=False)
    with pytest.raises(InvalidInputError, match="force_desired"):
        QPController(arm, wbc.Task("ee")).solve(arm.neutral(), None, [10**400, 0, 0])
    robot, task = two_mass_robot(), wbc.Task("ee", (0,))
    q = np.zeros(robot.nq)
    sol = QPController(robot, task).solve(q, None, [1.7e308])
    assert sol.fallback and sol.status == "invalid_input" and "overflow" in sol.message
    np.testing.assert_allclose(sol.tau, [100.0])
    ctrl = QPController(robot, task)
    ctrl.solve(q, None, [1.0])
    for force in (1e10, 1e200, -1e200):
        sol = ctrl.solve(q, None, [force])
        assert sol.success and sol.solver_status == "active_set"
        np.testing.assert_allclose(sol.tau, [np.sign(force) * 100.0])
        assert sol.total_time < 0.05


def test_bad_shapes_raise(arm):
    robot, task, q, v = arm
    ctrl = QPController(robot, task)
    with pytest.raises(InvalidInputError, match="q"):
        ctrl.solve(q[:-1], v, [1.0, 0.0, 0.0])
    with pytest.raises(InvalidInputError, match="v"):
        ctrl.solve(q, v[:-1], [1.0, 0.0, 0.0])
    with pytest.raises(InvalidInputError, match="force_desired"):
        ctrl.solve(q, v, [1.0, 0.0])
    with pytest.raises(InvalidInputError, match="tau0"):
        ctrl.solve(q, v, [1.0, 0.0, 0.0], np.zeros(3))
    with pytest.raises(InvalidInputError, match="numeric"):
        ctrl.solve(q, v, ["a", "b", "c"])
    bad = q.copy()
    bad[3:7] = [0.0, 0.0, 0.0, 2.0]  # non-unit quaternion: a programming error, raised
    with pytest.raises(InvalidInputError, match="quaternion"):
        ctrl.solve(bad, v, [1.0, 0.0, 0.0])


def test_rank_deficient_task_does_not_crash():
    """A free-floating base with 2 actuators cannot produce every 3-D force: damped, best effort."""
    robot, _ = random_robot(4, root="free_flyer", n_joints=2)
    task = wbc.Task("ee", "linear")
    rng = np.random.default_rng(0)
    q, v = random_state(robot, rng)
    with pytest.raises(RankDeficientError):
        wbc.ideal_torques(robot, q, task, [1.0, 2.0, 3.0])
    lower, upper = np.full(2, -5.0), np.full(2, 5.0)
    ctrl = QPController(robot, task, torque_limits=(lower, upper))
    for force in ([1.0, 2.0, 3.0], [1e3, -2e3, 5e2]):
        force = np.asarray(force)
        sol = ctrl.solve(q, v, force)
        assert sol.damped and sol.status == "solved" and not sol.fallback
        assert np.all(np.isfinite(sol.tau)) and np.all(np.abs(sol.tau) <= 5.0 + 1e-9)
        X, G, _ = dense_reference(robot, q, task)
        _, err_ref = lsq_optimum(X, G, force, lower, upper)
        err = weighted_error(X, G, sol.tau, force)
        assert err <= err_ref * (1 + 1e-3) + 1e-9 * np.linalg.norm(G.T @ force)
    # a singular J A⁻¹ Jᵀ (two-mass robot asked for a 3-D force): no crash, finite torques
    two = two_mass_robot()
    sol = QPController(two, wbc.Task("ee", "linear")).solve([0.1, 0.2], [0.0, 0.0], [50, 1, 2])
    assert sol.damped and np.all(np.isfinite(sol.tau)) and abs(sol.tau[0]) <= 100.0


# ---------------------------------------------------------------------- backends
@pytest.mark.parametrize("name", QPSOLVERS_BACKENDS)
def test_qpsolvers_backends_agree(name):
    if not _installed(name):
        pytest.skip(
            f"QP backend {name!r} is not installed: pip install {PIP_PACKAGES[name]} (the [solvers] extra)"
        )
    robot, task = shipped("humanoid", True)
    rng = np.random.default_rng(21)
    native = QPController(robot, task)
    other = QPController(robot, task, solver=name, shortcut=False)  # the backend every step
    raw = QPController(robot, task, solver=name, polish=False)
    for _ in range(3):
        q, v = random_state(robot, rng)
        force = rng.normal(size=3) * 400.0
        tau0 = rng.normal(size=robot.num_actuated)
        ref = native.solve(q, v, force, tau0)
        sol = other.solve(q, v, force, tau0)
        assert sol.status == "solved" and not sol.fallback and sol.solver == name
        assert sol.polished and sol.solver_status not in ("skipped", "active_set")
        np.testing.assert_allclose(sol.tau, ref.tau, rtol=0, atol=1e-6 * np.abs(ref.tau).max())
        # without polish: the backend's own answer, same force within its tolerance
        unpolished = raw.solve(q, v, force, tau0)
        assert unpolished.status == "solved" and not unpolished.polished
        assert np.all(unpolished.tau <= robot.torque_upper + 1e-9)
        assert np.all(unpolished.tau >= robot.torque_lower - 1e-9)
        np.testing.assert_allclose(unpolished.force, ref.force, rtol=1e-3, atol=1e-3 * np.abs(force).max())


def test_missing_backend_names_the_pip_install(monkeypatch):
    import qpsolvers

    robot, task = shipped("two_mass", False)
    monkeypatch.setattr(
        qpsolvers, "available_solvers", [s for s in qpsolvers.available_solvers if s != "osqp"]
    )
    with pytest.raises(SolverError, match="pip install osqp"):
        QPController(robot, task, solver="osqp")
    with pytest.raises(InvalidInputError, match="unknown QP backend 'nosuchsolver'"):
        QPController(robot, task, solver="nosuchsolver")


def test_missing_proxsuite_names_the_pip_install(monkeypatch):
    robot, task = shipped("two_mass", False)
    monkeypatch.setitem(sys.modules, "proxsuite", None)  # import proxsuite → ImportError
    with pytest.raises(SolverError, match="pip install proxsuite"):
        QPController(robot, task)


def test_missing_qpsolvers_names_the_pip_install(monkeypatch):
    robot, task = shipped("two_mass", False)
    monkeypatch.setitem(sys.modules, "qpsolvers", None)
    with pytest.raises(SolverError, match="pip install qpsolvers"):
        QPController(robot, task, solver="daqp")


# ---------------------------------------------------------------------- warm start, API
def test_warm_start_keeps_one_qp_and_matches_cold():
    robot, task = shipped("humanoid", False)
    rng = np.random.default_rng(4)
    warm = QPController(robot, task)
    cold = QPController(robot, task, warm_start=False)
    q, v = random_state(robot, rng)
    force = np.array([300.0, -100.0, 50.0])
    qp = None
    for step in range(8):
        q = pin.integrate(robot.model, q, rng.normal(scale=0.02, size=robot.nv))
        force = force + rng.normal(scale=20.0, size=3)
        a = warm.solve(q, v, force)
        b = cold.solve(q, v, force)
        if step == 0:
            qp = warm._qp
        assert warm._qp is qp  # init once, update every step
        assert cold._qp is None
        np.testing.assert_allclose(a.tau, b.tau, rtol=0, atol=1e-7 * np.abs(a.tau).max())
        assert a.iterations >= 0 and b.iterations >= 0


def test_torque_limit_forms(arm):
    robot, task, q, v = arm
    k = robot.num_actuated
    force = np.array([4000.0, 2000.0, -1000.0])
    sym = QPController(robot, task, torque_limits=np.full(k, 7.0)).solve(q, v, force)
    assert np.all(np.abs(sym.tau) <= 7.0 + 1e-12) and sym.active_limits.size
    lower, upper = np.full(k, -2.0), np.full(k, 9.0)
    pair = QPController(robot, task, torque_limits=(lower, upper)).solve(q, v, force)
    assert np.all(pair.tau >= -2.0 - 1e-12) and np.all(pair.tau <= 9.0 + 1e-12)
    default = QPController(robot, task)
    np.testing.assert_array_equal(default.torque_upper, robot.torque_upper)
    with pytest.raises(InvalidInputError):
        QPController(robot, task, torque_limits=np.ones(k + 1))
    with pytest.raises(InvalidInputError):
        QPController(robot, task, torque_limits=(np.ones(k), np.ones(k)))  # lower > 0


def test_solution_fields(arm):
    robot, task, q, v = arm
    force = np.array([2500.0, 0.0, 0.0])
    sol = QPController(robot, task).solve(q, v, force)
    assert sol.tau.shape == (robot.num_actuated,) and sol.force.shape == (3,)
    np.testing.assert_array_equal(sol.force_desired, force)
    assert sol.status in STATUSES and isinstance(sol.solver_status, str)
    assert isinstance(sol.iterations, int) and sol.solve_time >= 0 and sol.total_time >= 0
    assert isinstance(sol.fallback, bool) and isinstance(sol.damped, bool)
    assert sol.active_limits.dtype.kind == "i"
    assert sol.solver == "proxsuite" and sol.solver_status == "active_set" and sol.raw is None
    backend = QPController(robot, task, shortcut=False).solve(q, v, force)
    assert backend.raw is not None and backend.solver_status == "PROXQP_SOLVED"
    np.testing.assert_allclose(backend.tau, sol.tau, rtol=0, atol=1e-9 * np.abs(sol.tau).max())
    assert sol.acceleration.shape == (robot.nv,)
    assert sol.force_error == pytest.approx(np.linalg.norm(sol.force - force))
    force[0] = 0.0  # the solution keeps its own copy
    assert sol.force_desired[0] == 2500.0


def test_constructor_validation(arm):
    robot, task, q, v = arm
    with pytest.raises(UnknownFrameError):
        QPController(robot, wbc.Task("no_such_frame"))
    with pytest.raises(InvalidInputError, match="unknown ProxSuite setting"):
        QPController(robot, task, eps_absolute=1e-6)
    with pytest.raises(InvalidInputError, match="initial_guess"):
        QPController(robot, task, initial_guess=None)
    with pytest.raises(InvalidInputError, match="secondary_weight"):
        QPController(robot, task, secondary_weight=0.0)
    ctrl = QPController(robot, task)
    other_terms = wbc.compute_terms(robot, q, wbc.Task(task.frame, "angular"))
    with pytest.raises(InvalidInputError, match="terms"):
        ctrl.solve(q, v, [1.0, 0.0, 0.0], terms=other_terms)
    terms = wbc.compute_terms(robot, q, task)
    assert ctrl.solve(q, v, [1.0, 0.0, 0.0], terms=terms).status == "solved"


# ---------------------------------------------------------------------- the active-set method
def trajectory(robot, task, rng, steps):
    """States of a 1 kHz random walk (as tools/bench_qp.py): q, v, F (OU, sized so that the
    limits bind about half of the time), Γ₀ on half of them."""
    q, _ = random_state(robot, rng)
    v = np.zeros(robot.nv)
    ratios = []
    for _ in range(20):
        d = rng.normal(size=task.dim)
        tau = wbc.ideal_torques(robot, q, task, d / np.linalg.norm(d))
        ratios.append(float(np.max(np.maximum(tau / robot.torque_upper, tau / robot.torque_lower))))
    scale = 1.5 / np.median(ratios)
    force = rng.normal(size=task.dim) * 0.6 * scale
    out = []
    for i in range(steps):
        v = 0.995 * v + rng.normal(scale=0.5, size=robot.nv)
        q = pin.integrate(robot.model, q, v * 1e-3)
        force = 0.99 * force + rng.normal(scale=0.085 * scale, size=task.dim)
        tau0 = rng.normal(scale=2.0, size=robot.num_actuated) if i % 2 else None
        out.append((q.copy(), v.copy(), force.copy(), tau0))
    return out


@pytest.mark.parametrize("name", ["humanoid", "space_arm", "dual_arm_satellite"])
def test_active_set_along_a_trajectory_matches_the_backend(name):
    """Warm-started from step to step, the active-set method gives the backend's polished
    torques, without calling the backend."""
    robot, task = shipped(name, False)
    rng = np.random.default_rng(23)
    fast = QPController(robot, task)
    backend = QPController(robot, task, shortcut=False)
    used = {"skipped": 0, "active_set": 0}
    for q, v, force, tau0 in trajectory(robot, task, rng, steps=120):
        sol = fast.solve(q, v, force, tau0)
        ref = backend.solve(q, v, force, tau0)
        assert sol.success and ref.success and sol.polished and ref.polished
        np.testing.assert_allclose(sol.tau, ref.tau, rtol=0, atol=1e-7 * np.abs(ref.tau).max())
        np.testing.assert_array_equal(sol.active_limits, ref.active_limits)
        used[sol.solver_status] = used.get(sol.solver_status, 0) + 1
        if sol.solver_status == "active_set":
            assert sol.raw is None and sol.iterations >= 1 and sol.solve_time > 0
            assert sol.active_limits.size and "active-set" in sol.message
    assert used["active_set"] >= 10 and used["skipped"] >= 5, used
    assert set(used) == {"skipped", "active_set"}, used  # the backend was never needed


def test_active_set_warm_start_is_reused():
    robot, task = shipped("humanoid", False)
    rng = np.random.default_rng(29)
    ctrl = QPController(robot, task)
    q, v = random_state(robot, rng)
    force = np.array([900.0, -300.0, 200.0])
    first = ctrl.solve(q, v, force)
    assert first.solver_status == "active_set" and first.active_limits.size
    again = ctrl.solve(q, v, force)  # the previous active set is the optimum: one round
    assert again.iterations == 1
    np.testing.assert_allclose(again.tau, first.tau, rtol=0, atol=1e-12 * np.abs(first.tau).max())
    ctrl.reset()
    cold = ctrl.solve(q, v, force)
    np.testing.assert_allclose(cold.tau, first.tau, rtol=0, atol=1e-9 * np.abs(first.tau).max())


def test_active_set_from_a_bad_working_set_reaches_the_optimum():
    """From a bad working set (every torque at its lower limit, at its upper one, or all free)
    the primal–dual rounds alone do not converge; the primal phase then finds the optimum."""
    from wbc.control.active_set import PDAS_ROUNDS, ActiveSet, TorqueLimits
    from wbc.control.qp_problem import ReducedProblem

    robot, task = shipped("humanoid", False)
    rng = np.random.default_rng(31)
    lower, upper = robot.torque_lower, robot.torque_upper
    k = robot.num_actuated
    lim = TorqueLimits(lower, upper)
    primal = 0
    for _ in range(6):
        q, _ = random_state(robot, rng)
        force = rng.normal(size=3) * rng.uniform(300, 3000)
        t = wbc.compute_terms(robot, q, task)
        X, G, _ = dense_reference(robot, q, task)
        _, err_ref = lsq_optimum(X, G, force, lower, upper)
        scale = float(np.linalg.norm(G.T @ force))
        for side in (np.full(k, -1, np.int8), np.ones(k, np.int8), np.zeros(k, np.int8)):
            pb = ReducedProblem(t, 1e-8, wbc.dynamics.terms.DEFAULT_RCOND)
            ideal = pb.ideal(force, None, 1e-3)
            out = ActiveSet(pb, force, None, ideal, lim, False).run(side, 3 * k + 10)
            assert out is not None
            tau, _, rounds = out
            primal += rounds > PDAS_ROUNDS
            assert np.all(tau <= upper) and np.all(tau >= lower)
            assert weighted_error(X, G, tau, force) <= err_ref * (1 + 1e-9) + 1e-9 * scale
    assert primal >= 3


def test_backend_is_the_fallback_of_the_active_set_method(monkeypatch):
    from wbc.control import active_set
    from wbc.control import qp as qp_module

    robot, task = shipped("space_arm", False)
    rng = np.random.default_rng(37)
    q, v = random_state(robot, rng)
    force = np.array([3000.0, -1500.0, 800.0])
    ref = QPController(robot, task).solve(q, v, force)
    assert ref.solver_status == "active_set"
    real = active_set.ActiveSet.run
    calls = []

    def fail_first(self, side, max_steps):
        calls.append(max_steps)
        return None if len(calls) == 1 else real(self, side, max_steps)

    monkeypatch.setattr(active_set.ActiveSet, "run", fail_first)
    # (and the compiled first solve of a new state finds nothing: the method runs, and fails)
    monkeypatch.setattr(qp_module, "first_solve", lambda *args: (None, None, 0))
    sol = QPController(robot, task).solve(q, v, force)
    assert sol.success and sol.polished and sol.solver_status == "PROXQP_SOLVED"
    assert len(calls) == 2  # the backend's answer is polished by the same method
    np.testing.assert_allclose(sol.tau, ref.tau, rtol=0, atol=1e-9 * np.abs(ref.tau).max())


def test_limits_changed_in_place_are_followed(arm):
    robot, task, q, v = arm
    robot = wbc.Robot.from_urdf(robot_spec("space_arm").urdf, free_flyer=True, gravity=True)
    ctrl = QPController(robot, task)  # follows robot.torque_lower / torque_upper
    force = np.array([4000.0, 2000.0, -1000.0])
    before = ctrl.solve(q, v, force)
    robot.torque_upper[:] = 5.0  # in place: same array object
    robot.torque_lower[:] = -5.0
    after = ctrl.solve(q, v, force)
    assert np.all(np.abs(after.tau) <= 5.0 + 1e-12)
    at = np.flatnonzero(np.abs(np.abs(after.tau) - 5.0) <= 5e-9)
    assert after.active_limits.tolist() == at.tolist() and at.size
    assert not np.allclose(before.tau, after.tau)


def test_force_is_computed_when_read(arm):
    robot, task, q, v = arm
    ctrl = QPController(robot, task)
    sols = [ctrl.solve(q, v, f) for f in ([10.0, 0.0, 0.0], [4000.0, -2000.0, 900.0])]
    assert {s.solver_status for s in sols} == {"skipped", "active_set"}
    X, _, _ = dense_reference(robot, q, task)
    for s in sols:  # read after both steps: each keeps what it needs
        np.testing.assert_allclose(s.force, X @ s.tau, rtol=1e-9, atol=1e-9)
        assert s.force is s.force  # evaluated once
    assert "force=" in repr(sols[0])
