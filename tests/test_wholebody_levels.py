"""The whole-body controller's levels are exact: on the standing humanoid (hand force, CoM, posture,
then the acceleration energy and the internal forces, under friction and CoP rows that bind), every
backend gives the same torques, and they are those of an independent lexicographic solve."""

from __future__ import annotations

import importlib.util
import warnings

import numpy as np
import pytest
import qpsolvers

import wbc
from wbc.sim.contact_plant import contact_initial_state
from wbc.sim.plant import build_robot
from wbc.sim.scenario import load_scenario

needs_clarabel = pytest.mark.skipif(
    importlib.util.find_spec("clarabel") is None,
    reason="needs clarabel, the reference solver: pip install clarabel",
)


@pytest.fixture(scope="module")
def standing():
    sc = load_scenario("humanoid_standing_levels")
    robot = build_robot(sc)
    q, v = contact_initial_state(robot, sc)
    rng = np.random.default_rng(0)
    states = []
    for _ in range(8):
        qq = q.copy()
        qq[7:] += rng.normal(scale=0.01, size=robot.nq - 7)
        states.append(qq)
    return robot, q, v, list(sc.contacts), states


def controller(robot, q, contacts, solver="proxsuite"):
    levels = [
        wbc.ForceTask("right_palm", force=[30.0, 0.0, 0.0]),
        wbc.ComTask(kp=50.0),
        wbc.PostureTask(robot, q, kp=25.0),
    ]
    return wbc.WholeBodyController(robot, levels, contacts=contacts, compensate=True, solver=solver)


def _clarabel(R, r, G, h, A, b):
    k = R.shape[1]
    s = max(float(np.sum(R * R)), 1e-300)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        x = qpsolvers.solve_qp(
            R.T @ R / s + 1e-14 * np.eye(k),
            -R.T @ r / s,
            G,
            h,
            A if A.shape[0] else None,
            b if b.size else None,
            solver="clarabel",
            tol_gap_abs=1e-12,
            tol_gap_rel=1e-12,
            tol_feas=1e-12,
            max_iter=500,
        )
    assert x is not None
    return x


def _inequalities(problem):
    C, lo, hi = problem.constraint_matrix, problem.lower, problem.upper
    fu, fl = np.isfinite(hi), np.isfinite(lo)
    return np.vstack([C[fu], -C[fl]]), np.concatenate([hi[fu], -lo[fl]])


def reference(problem: wbc.WholeBodyProblem) -> np.ndarray:
    """The lexicographic solve without the controller's null spaces, folding or active sets: level
    by level Clarabel (an interior-point solver) on the torques themselves, every level above held
    by the equality R_j Γ = R_j Γ_j* (its residual is unique), all constraint rows as inequalities."""
    G, h = _inequalities(problem)
    k = G.shape[1]
    A, b, x = np.zeros((0, k)), np.zeros(0), None
    for R, r, _ in problem.levels:
        x = _clarabel(R, r, G, h, A, b)
        A, b = np.vstack([A, R]), np.concatenate([b, R @ x])
    return x


def best_given_above(problem: wbc.WholeBodyProblem, tau: np.ndarray) -> list[float]:
    """Per level, the least cost Clarabel finds with the levels above held where ``tau`` has them."""
    G, h = _inequalities(problem)
    k = G.shape[1]
    A, costs = np.zeros((0, k)), []
    for R, r, _ in problem.levels:
        x = _clarabel(R, r, G, h, A, A @ tau)
        costs.append(float(np.sum((R @ x - r) ** 2)))
        A = np.vstack([A, R])
    return costs


@needs_clarabel
def test_every_backend_gives_the_reference_lexicographic_optimum(standing):
    robot, q, v, contacts, states = standing
    solvers = [
        s for s in ("proxsuite", "quadprog", "daqp") if s == "proxsuite" or s in qpsolvers.available_solvers
    ]
    ctrls = {s: controller(robot, q, contacts, s) for s in solvers}
    binding = 0
    for qq in states:
        problem = ctrls["proxsuite"].problem(qq, v)
        ref = reference(problem)
        sols = {s: c.solve(qq, v) for s, c in ctrls.items()}
        first = sols["proxsuite"]
        assert first.status == "solved" and not first.fallback
        binding += bool(first.active)
        scale = max(1.0, float(np.abs(ref).max()))
        for name, sol in sols.items():
            assert np.abs(sol.tau - first.tau).max() <= 1e-6 * scale, name  # backends agree
            # the reference's accuracy is that of its interior-point tolerances (~1e-4 of max |Γ|)
            assert np.abs(sol.tau - ref).max() <= 1e-3 * scale, name
        # each level is optimal given the levels above (no torque the reference finds does better)
        best = best_given_above(problem, first.tau)
        for i, (mine, theirs) in enumerate(zip(first.level_costs, best, strict=True)):
            assert mine <= theirs + 1e-7 * max(1.0, abs(theirs)), (i, mine, theirs)
        assert set(first.active) <= set(problem.labels)
    assert binding == len(states)  # the friction and CoP rows bind in every state: the QP path


def test_a_level_the_torques_cannot_move_is_skipped():
    """A CoM task on a free-floating robot without contacts: the actuated torques cannot move its
    centre of mass (the level's matrix is rounding, 1e-17). It is skipped, and the answer is that of
    the controller without it — not a rounding-driven one outside the torque box."""
    from wbc.model.random_robots import random_robot

    robot, _ = random_robot(12, root="free_flyer", n_joints=7, gravity=True, torque_limit=5.0)
    rng = np.random.default_rng(0)
    q = robot.random_configuration(rng)
    v = rng.normal(scale=0.3, size=robot.nv)
    force = wbc.ForceTask("ee", force=[3.0, -2.0, 1.0])
    posture = wbc.PostureTask(robot, robot.random_configuration(rng), kp=20.0)
    for solver in ("proxsuite", "quadprog"):
        with_com = wbc.WholeBodyController(robot, [force, wbc.ComTask(kp=50.0), posture], solver=solver)
        without = wbc.WholeBodyController(robot, [force, posture], solver=solver)
        a, b = with_com.solve(q, v), without.solve(q, v)
        assert a.status == "solved" and not a.fallback
        assert (np.abs(a.tau) <= 5.0 + 1e-9).all()
        assert np.abs(a.tau - b.tau).max() <= 1e-9 * max(1.0, float(np.abs(b.tau).max()))


def test_rows_that_stopped_binding_do_not_stay_in_the_warm_start():
    """After a step that saturates the torques, a step with nothing binding takes the shortcut again
    (the warm start keeps only rows with a positive multiplier) and equals a fresh controller's."""
    robot = wbc.load_robot("fixed_arm")
    rng = np.random.default_rng(2)
    q = robot.random_configuration(rng)
    v = np.zeros(robot.nv)
    task = wbc.ForceTask("ee", force=[1e4, 0.0, 0.0])
    ctrl = wbc.WholeBodyController(robot, [task])
    big = ctrl.solve(q, v)
    assert big.active  # the torque box binds
    task.set_target([0.1, 0.0, 0.0])
    small = ctrl.solve(q, v)  # (the warm start's guess no longer binds: the exact cascade)
    fresh = wbc.WholeBodyController(robot, [wbc.ForceTask("ee", force=[0.1, 0.0, 0.0])]).solve(q, v)
    assert fresh.solver_status == "ideal" and not small.active
    assert np.abs(small.tau - fresh.tau).max() <= 1e-9 * max(1.0, float(np.abs(fresh.tau).max()))
    again = ctrl.solve(q, v)  # nothing bound at the last step: the shortcut, bit for bit
    assert again.solver_status == "ideal" and np.array_equal(again.tau, fresh.tau)
