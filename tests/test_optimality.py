"""The KKT check of the QP controllers' results (``Solution.check`` / ``is_optimal``): it accepts
the controllers' optima and rejects perturbed, non-optimal torques, on small problems with known
optima and on the controllers' own answers."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

import wbc
from wbc.control.optimality import lexicographic_kkt, qp_kkt
from wbc.control.qp import ContactQPController, QPController
from wbc.control.solution import ContactSolution, Solution, SolutionBase
from wbc.model.catalog import robot_spec
from wbc.model.contacts import Contact

sys.path.insert(0, str(Path(__file__).parent))
from test_contact_terms import FEET, crouched, load_humanoid  # noqa: E402

TOL = 1e-6
NONE = np.zeros((0, 2)), np.zeros(0)


# ---------------------------------------------------------------- small problems, known optima
def test_box_qp_optimum_passes_and_moved_points_fail():
    """min ½‖x‖² − 2 x₁ − ½ x₂ over [−1, 1]²: the optimum is (1, 0.5), x₁ held by its limit."""
    H, g = np.eye(2), np.array([-2.0, -0.5])
    lo, hi = -np.ones(2), np.ones(2)
    ok = qp_kkt(H, g, *NONE, lo, hi, np.array([1.0, 0.5]), TOL)
    assert (
        ok.optimal and ok.reason == "" and max(ok.primal_residual, ok.dual_residual, ok.duality_gap) < 1e-12
    )
    inside = qp_kkt(H, g, *NONE, lo, hi, np.array([0.99, 0.5]), TOL)  # off the limit it holds
    assert not inside.optimal and inside.duality_gap > TOL
    free = qp_kkt(H, g, *NONE, lo, hi, np.array([1.0, 0.49]), TOL)  # the free coordinate moved
    assert not free.optimal and free.dual_residual > TOL
    wrong = qp_kkt(H, -g, *NONE, lo, hi, np.array([1.0, 0.5]), TOL)  # a limit that pushes the wrong way
    assert not wrong.optimal and wrong.dual_residual > 0.1
    out = qp_kkt(H, g, *NONE, lo, hi, np.array([1.01, 0.5]), TOL)  # beyond the limit
    assert not out.optimal and out.primal_residual > TOL and out.limit_violation == pytest.approx(0.01)


def test_inequality_rows_count_in_the_check():
    """min ½‖x‖² − x₁ − x₂ s.t. x₁ + x₂ ≤ 1: the optimum is (0.5, 0.5)."""
    H, g = np.eye(2), -np.ones(2)
    G, u = np.ones((1, 2)), np.ones(1)
    inf = np.full(2, np.inf)
    assert qp_kkt(H, g, G, u, -inf, inf, np.array([0.5, 0.5]), TOL).optimal
    along = qp_kkt(H, g, G, u, -inf, inf, np.array([0.4, 0.6]), TOL)  # on the row, not optimal
    assert not along.optimal and along.dual_residual > TOL
    beyond = qp_kkt(H, g, G, u, -inf, inf, np.array([0.6, 0.6]), TOL)
    assert not beyond.optimal and beyond.cone_violation == pytest.approx(0.2)


def test_lexicographic_second_level_decides_among_the_force_optima():
    """min (x₁ + x₂ − 1)² then ‖x‖²: every point of x₁ + x₂ = 1 is primary-optimal, (0.5, 0.5)
    alone is optimal; with x₁ ≤ 0.2 the optimum is (0.2, 0.8), held by the secondary term only."""
    P, p = np.ones((1, 2)), np.ones(1)
    H2, g2 = np.eye(2), np.zeros(2)
    lo, hi = np.full(2, -10.0), np.full(2, 10.0)
    assert lexicographic_kkt(P, p, H2, g2, lo, hi, np.array([0.5, 0.5]), TOL).optimal
    tie = lexicographic_kkt(P, p, H2, g2, lo, hi, np.array([0.3, 0.7]), TOL)
    assert not tie.optimal and "secondary" in tie.reason and "primary" not in tie.reason
    short = lexicographic_kkt(P, p, H2, g2, lo, hi, np.array([0.45, 0.45]), TOL)
    assert not short.optimal and "primary" in short.reason
    hi = np.array([0.2, 10.0])
    assert lexicographic_kkt(P, p, H2, g2, lo, hi, np.array([0.2, 0.8]), TOL).optimal
    assert not lexicographic_kkt(P, p, H2, g2, lo, hi, np.array([0.1, 0.9]), TOL).optimal
    # exact: P x = p is a constraint; a point off it fails on the primal residual
    exact = lexicographic_kkt(P, p, H2, g2, lo, hi, np.array([0.2, 0.7]), TOL, exact=True)
    assert not exact.optimal and exact.primal_residual > TOL


# ---------------------------------------------------------------- the controllers' answers
def _perturbed(sol: SolutionBase, rng, size: float) -> SolutionBase:
    """The same result with torques moved by ``size`` (relative) in a random direction, kept
    within the limits."""
    lo, hi = sol._problem.lower, sol._problem.upper
    step = rng.normal(size=sol.tau.size)
    step *= size * max(1.0, float(np.abs(sol.tau).max())) / np.abs(step).max()
    return dataclasses.replace(sol, tau=np.clip(sol.tau + step, lo, hi))


@pytest.fixture(scope="module")
def humanoid_qp():
    spec = robot_spec("humanoid")
    robot = wbc.Robot.from_urdf(spec.urdf, free_flyer=spec.free_flyer, unactuated=spec.unactuated)
    return robot, wbc.Task(spec.end_effector, spec.task_axes)


@pytest.mark.parametrize("shortcut", [True, False])
def test_qp_optima_pass_and_perturbed_torques_fail(humanoid_qp, shortcut):
    robot, task = humanoid_qp
    rng = np.random.default_rng(3)
    ctrl = QPController(robot, task, torque_limits=np.full(robot.num_actuated, 15.0), shortcut=shortcut)
    bound = 0
    for i in range(6):
        q = robot.random_configuration(rng)
        tau0 = rng.normal(scale=3.0, size=robot.num_actuated) if i % 2 else None
        sol = ctrl.solve(q, None, rng.normal(scale=200.0, size=task.dim), tau0)
        assert isinstance(sol, Solution) and sol.success and sol.polished, sol.message
        check = sol.check()
        assert check.optimal and sol.is_optimal(), check
        assert check.limit_violation == 0.0 and sol.limit_violation == 0.0
        assert check.force_residual == pytest.approx(sol.force_error)
        bound += sol.active_limits.size > 0
        moved = _perturbed(sol, rng, 1e-3)
        if not np.array_equal(moved.tau, sol.tau):
            assert not moved.is_optimal() and moved.check().reason
    assert bound >= 3  # the check saw binding limits, not only the ideal torques


def test_qp_null_space_perturbation_fails_on_the_secondary_level(humanoid_qp):
    """Torques moved along the force null space keep the force and the limits; only the
    secondary level can reject them."""
    robot, task = humanoid_qp
    rng = np.random.default_rng(5)
    ctrl = QPController(robot, task)
    q = robot.random_configuration(rng)
    sol = ctrl.solve(q, None, np.array([5.0, -3.0, 2.0]))
    assert sol.solver_status == "skipped" and sol.is_optimal()
    t = wbc.compute_terms(robot, q, task)
    null = np.linalg.svd(t.torque_to_force)[2][task.dim :].T  # orthonormal basis of the null space of X
    moved = dataclasses.replace(sol, tau=sol.tau + 1e-2 * null @ rng.normal(size=null.shape[1]))
    check = moved.check()
    assert not check.optimal and "secondary" in check.reason and "primary" not in check.reason


def test_qp_unpolished_and_fallback_results_are_checked_honestly(humanoid_qp):
    robot, task = humanoid_qp
    rng = np.random.default_rng(2)
    q = robot.random_configuration(rng)
    force = rng.normal(size=3) * 10.0
    exact = QPController(robot, task, exact_force=True)
    assert exact.solve(q, None, force).is_optimal()
    infeasible = exact.solve(q, None, force / np.linalg.norm(force) * 1e5)
    assert infeasible.status == "infeasible" and infeasible.fallback
    check = infeasible.check()
    assert not check.optimal and check.primal_residual > TOL and "force equality" in check.reason
    bad = exact.solve(q, None, [np.nan, 0.0, 0.0])
    check = bad.check()
    assert bad.status == "invalid_input" and not check.optimal and np.isnan(check.dual_residual)
    assert "not finite" in check.reason and check.limit_violation == 0.0


# ---------------------------------------------------------------- the contact QP
@pytest.fixture(scope="module")
def standing():
    robot = load_humanoid()
    return robot, crouched(robot)


def _feet(mu):
    return tuple(Contact(c.frame, "surface", friction=mu, half_length=0.12, half_width=0.05) for c in FEET)


@pytest.mark.parametrize(
    "mu, force, limit, shortcut",
    [
        (0.05, [0.0, 300.0, 0.0], 1e4, True),  # friction binds
        (0.7, [600.0, 0.0, 0.0], None, True),  # torque limits and CoP bind
        (0.7, [600.0, 0.0, 0.0], None, False),  # ProxSuite + polish
        (0.7, [5.0, 0.0, 0.0], None, True),  # nothing binds: the contact ideal
    ],
)
def test_contact_qp_optima_pass_and_perturbed_torques_fail(standing, mu, force, limit, shortcut):
    robot, q = standing
    task = wbc.Task("right_palm")
    ctrl = ContactQPController(robot, task, _feet(mu), torque_limits=limit, shortcut=shortcut)
    sol = ctrl.solve(q, np.zeros(robot.nv), np.array(force))
    assert isinstance(sol, ContactSolution) and sol.success
    check = sol.check()
    assert check.optimal and sol.is_optimal(), check
    assert check.limit_violation == 0.0 and check.cone_violation <= 1e-9 * np.abs(sol.contact_forces).max()
    rng = np.random.default_rng(0)
    for _ in range(3):
        assert not _perturbed(sol, rng, 1e-3).is_optimal()


def test_contact_qp_invalid_input_is_not_checkable(standing):
    robot, q = standing
    ctrl = ContactQPController(robot, wbc.Task("right_palm"), _feet(0.7))
    sol = ctrl.solve(q, np.zeros(robot.nv), [np.inf, 0.0, 0.0])
    check = sol.check()
    assert sol.status == "invalid_input" and not check.optimal and np.isnan(check.primal_residual)
    assert "not finite" in check.reason


def test_a_torque_at_a_zero_limit_is_checked_optimal():
    """τ = 0 at an upper limit of 0 with the force asking for more: the optimum, and the check says
    so (a rounding-level multiplier of the far lower limit made the relative gap 1 before)."""
    robot = wbc.load_robot("two_mass")
    task = wbc.Task(robot.model.frames[-1].name)
    q = robot.random_configuration(np.random.default_rng(0))
    k = robot.num_actuated
    ctrl = wbc.QPController(robot, task, (np.full(k, -1.0), np.zeros(k)))
    sol = ctrl.solve(q, None, np.full(task.dim, 5.0))
    assert np.array_equal(sol.tau, np.zeros(k)) and sol.success
    assert sol.check().optimal, sol.check()
    # and a wrong answer at the same place is still caught: the lower limit instead
    sol.tau = np.full(k, -1.0)
    assert not sol.check().optimal
