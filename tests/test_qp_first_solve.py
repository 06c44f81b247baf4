"""The first solve of a new state with binding torque limits (``QPController``, compiled path).

A state unrelated to the controller's previous one gets its working set from the ε-QP, solved by
the compiled box-QP active-set method, and the exact lexicographic optimum on that working set,
KKT-verified (:func:`wbc.control.active_set.first_solve`, :func:`wbc._fused.lexicographic_box`).
Checked here against code nobody here wrote: ``scipy.optimize.lsq_linear`` (BVLS) for the force
error, and the box QP itself against a bounded least-squares solve of the same problem.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import lsq_linear
from test_qp import dense_reference, lsq_optimum, random_state, shipped, weighted_error, well_posed

import wbc
from wbc._native import _fused
from wbc.control import active_set
from wbc.control import qp as qp_module
from wbc.control.qp import QPController
from wbc.model.random_robots import ROOTS, random_robot

compiled = pytest.mark.skipif(_fused is None, reason="the compiled core wbc._fused is not built")

FIRST = settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


class Counter:
    """Wraps ``first_solve`` in :mod:`wbc.control.qp`: how often it answered with a verified Γ."""

    def __init__(self, monkeypatch):
        self.calls = self.verified = 0
        real = qp_module.first_solve

        def counted(*args):
            out = real(*args)
            self.calls += 1
            self.verified += out[0] is not None
            return out

        monkeypatch.setattr(qp_module, "first_solve", counted)


def binding_case(robot, task, rng, magnitude):
    """(q, v, force, tau0, lower, upper) with the ideal torques beyond the random limits (by
    ``magnitude`` without Γ₀), or None when X is not well conditioned at the drawn q."""
    k = robot.num_actuated
    q, v = random_state(robot, rng)
    if not well_posed(robot, q, task):
        return None
    lower = -rng.uniform(0.2, 3.0, k)
    upper = rng.uniform(0.2, 3.0, k)
    force = rng.normal(size=task.dim)
    ideal = wbc.ideal_torques(robot, q, task, force)
    worst = max(float(np.max(ideal / upper)), float(np.max(ideal / lower)), 1e-12)
    force = force * magnitude / worst
    tau0 = rng.normal(scale=0.3, size=k) if rng.random() < 0.5 else None
    ideal = wbc.ideal_torques(robot, q, task, force, tau0)
    if not (np.any(ideal > upper) or np.any(ideal < lower)):
        tau0 = None  # (Γ₀ brought the ideal torques back within the limits)
        ideal = wbc.ideal_torques(robot, q, task, force)
    inside = np.flatnonzero((ideal < upper) & (ideal > lower))
    if inside.size and rng.random() < 0.3:  # an infinite limit on a torque the ideal keeps within
        j = int(rng.choice(inside))
        if rng.random() < 0.5:
            upper[j] = np.inf
        else:
            lower[j] = -np.inf
    return q, v, force, tau0, lower, upper


def assert_exact(robot, task, q, force, lower, upper, sol):
    """Level 1 equal to the bounded least-squares optimum (BVLS), KKT-optimal at 1e-6."""
    assert sol.status == "solved" and not sol.fallback, sol.message
    assert np.all(sol.tau <= upper) and np.all(sol.tau >= lower)
    X, G, _ = dense_reference(robot, q, task)
    err = weighted_error(X, G, sol.tau, force)
    _, err_ref = lsq_optimum(X, G, force, lower, upper)
    scale = float(np.linalg.norm(G.T @ force))
    assert err <= err_ref * (1 + 1e-8) + 1e-10 * scale, (err, err_ref, scale)
    assert sol.is_optimal(1e-6), sol.check(1e-6)


# ---------------------------------------------------------------------- the compiled box QP
@compiled
@pytest.mark.parametrize("seed", range(6))
def test_box_qp_is_the_bounded_least_squares_optimum(seed):
    """min ½‖A z − b‖² over a box is a box QP with H = AᵀA, g = −Aᵀb: lsq_linear's answer."""
    rng = np.random.default_rng(seed)
    for _ in range(40):
        n = int(rng.integers(1, 32))
        A = rng.normal(size=(n + int(rng.integers(0, 4)), n))
        b = rng.normal(size=A.shape[0]) * 3.0
        lb, ub = -rng.uniform(0.05, 1.0, n), rng.uniform(0.05, 1.0, n)
        if n > 1:
            ub[0] = np.inf  # an unbounded side
        side = np.zeros(n, np.int8)
        z, solves, converged = _fused.box_qp(A.T @ A, -(A.T @ b), lb, ub, side, 8, 3 * n + 10)
        assert converged and solves >= 1
        ref = lsq_linear(A, b, bounds=(lb, ub), method="bvls", tol=1e-14, max_iter=10000).x
        cost = 0.5 * float(np.sum((A @ z - b) ** 2))
        cost_ref = 0.5 * float(np.sum((A @ ref - b) ** 2))
        assert np.all(z >= lb - 1e-12) and np.all(z <= ub + 1e-12)
        assert cost <= cost_ref * (1 + 1e-9) + 1e-12
        np.testing.assert_allclose(z, ref, atol=1e-7 * max(1.0, float(abs(ref).max())))
        held = np.flatnonzero(side)
        assert np.all(np.where(side[held] > 0, z[held] == ub[held], z[held] == lb[held]))


@compiled
def test_box_qp_rejects_bad_arrays():
    H, g = np.eye(3), np.zeros(3)
    lb, ub = -np.ones(3), np.ones(3)
    with pytest.raises(ValueError, match="side"):
        _fused.box_qp(H, g, lb, ub, np.zeros(3, np.int64), 8, 10)
    with pytest.raises(ValueError, match="square"):
        _fused.box_qp(np.eye(3)[:, :2], g, lb, ub, np.zeros(3, np.int8), 8, 10)
    with pytest.raises(ValueError, match="g"):
        _fused.box_qp(H, np.zeros(4), lb, ub, np.zeros(3, np.int8), 8, 10)


# ---------------------------------------------------------------------- the controller
robots = st.builds(
    lambda seed, root, n, passive: random_robot(
        seed, root=root, n_joints=n, passive_mid=passive if n > 3 else 0
    )[0],
    st.integers(0, 10**6),
    st.sampled_from(ROOTS),
    st.integers(3, 9),
    st.integers(0, 2),
)


@FIRST
@given(
    robot=robots,
    task_axes=st.sampled_from(["linear", "angular", "full", (0, 1)]),
    seed=st.integers(0, 2**32 - 1),
    magnitude=st.floats(1.2, 6.0),
)
def test_first_solves_of_random_states_are_exact(robot, task_axes, seed, magnitude):
    """A fresh controller per state and a controller run over unrelated states (its warm start
    from another state) both give the BVLS force error and a KKT-optimal answer, by the
    active-set path (no backend) — the compiled first solve answering in most states."""
    task = wbc.Task("ee", task_axes)
    rng = np.random.default_rng(seed)
    cases = []
    for _ in range(4):
        case = binding_case(robot, task, rng, magnitude)
        if case is not None:
            cases.append(case)
    assume(cases)
    monkeypatch = pytest.MonkeyPatch()
    try:
        counter = Counter(monkeypatch)
        runs = QPController(robot, task)
        for q, v, force, tau0, lower, upper in cases:
            runs.set_torque_limits((lower, upper))
            for ctrl in (runs, QPController(robot, task, torque_limits=(lower, upper))):
                sol = ctrl.solve(q, v, force, tau0)
                assert sol.solver_status == "active_set", sol.message
                assert_exact(robot, task, q, force, lower, upper, sol)
    finally:
        monkeypatch.undo()
    if robot.uses_compiled_core:  # the compiled first solve ran (it answers or hands over)
        assert counter.calls >= len(cases)


@compiled
def test_the_compiled_first_solve_answers_most_random_states(monkeypatch):
    """Over random robots and binding states, the compiled first solve verifies its own answer in
    most cases (else :class:`ActiveSet` finishes from its working set), every answer exact."""
    counter = Counter(monkeypatch)
    rng = np.random.default_rng(5)
    cases = 0
    while cases < 60:
        robot = random_robot(
            int(rng.integers(0, 10**6)), root=str(rng.choice(ROOTS)), n_joints=int(rng.integers(4, 9))
        )[0]
        task = wbc.Task("ee", "linear")
        case = binding_case(robot, task, rng, float(rng.uniform(1.2, 6.0)))
        if case is None:
            continue
        q, v, force, tau0, lower, upper = case
        sol = QPController(robot, task, torque_limits=(lower, upper)).solve(q, v, force, tau0)
        assert sol.solver_status == "active_set", sol.message
        assert_exact(robot, task, q, force, lower, upper, sol)
        cases += 1
    assert counter.calls == cases
    assert counter.verified >= 0.7 * cases, (counter.verified, cases)


@pytest.mark.parametrize("name, fraction", [("humanoid", 0.005), ("space_arm", 0.05)])
def test_shipped_robots_with_tight_limits_first_solves(name, fraction):
    """The issue's setting: limits at a small fraction of the URDF efforts, random states, one
    controller over all of them; the same answers on the pure-Python path."""
    robot, task = shipped(name, False)
    lower, upper = fraction * robot.torque_lower, fraction * robot.torque_upper
    rng = np.random.default_rng(3)
    ctrl = QPController(robot, task, torque_limits=(lower, upper))
    states = []
    for _ in range(8):
        q = robot.random_configuration(rng)
        direction = rng.normal(size=task.dim)
        ideal = wbc.ideal_torques(robot, q, task, direction)
        force = direction * rng.uniform(1.2, 4.0) / float(np.maximum(ideal / upper, ideal / lower).max())
        sol = ctrl.solve(q, None, force)
        assert sol.solver_status == "active_set", sol.message
        assert_exact(robot, task, q, force, lower, upper, sol)
        states.append((q, force, sol.tau))
    pure = QPController(robot, task, torque_limits=(lower, upper))
    with robot.pure_python():
        for q, force, tau in states:
            sol = pure.solve(q, None, force)
            assert sol.solver_status == "active_set"
            np.testing.assert_allclose(sol.tau, tau, rtol=0, atol=1e-8 * np.abs(tau).max())


def test_without_the_compiled_core_the_method_is_unchanged(monkeypatch):
    """With no compiled core (``first_solve`` has nothing) the Python active-set method alone
    solves a new state, to the same optimum."""
    robot, task = shipped("space_arm", False)
    rng = np.random.default_rng(8)
    q, v = random_state(robot, rng)
    force = np.array([3000.0, -1500.0, 800.0])
    ref = QPController(robot, task).solve(q, v, force)
    monkeypatch.setattr(active_set, "_fused", None)
    sol = QPController(robot, task).solve(q, v, force)
    assert sol.solver_status == "active_set"
    np.testing.assert_allclose(sol.tau, ref.tau, rtol=0, atol=1e-9 * np.abs(ref.tau).max())
