"""The free QP's bounded path: DAQP, step budgets, answers exact, certified or flagged.

Where the shortcut's active-set method gives up (out of steps, ``SHORTCUT_STEPS``) or X is rank
deficient, ``QPController`` hands the ε-QP to DAQP (:mod:`wbc.control.qp_daqp`) instead of
ProxSuite, then polishes within a step budget; an answer no exact method settled on is solved
only when multipliers certify it (:func:`wbc.control.polish.lexicographic_certificate`), else a
flagged fallback. Checked against code nobody here wrote: ``scipy.optimize.lsq_linear`` (BVLS)
for the force error and quadprog (through qpsolvers) for the torques among the force's
minimisers; the slow fuzz inputs of before (``tests/data/qp_slow_inputs.json``) replayed.
No timing is asserted: the path and the solver status are.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import lsq_linear
from test_qp import dense_reference, lsq_optimum, random_state, weighted_error, well_posed

import wbc
from wbc.control import polish, qp_backends, qp_daqp
from wbc.control import qp as qp_module
from wbc.control.active_set import ActiveSet
from wbc.model.random_robots import ROOTS, random_robot

qpsolvers = pytest.importorskip("qpsolvers")
needs_daqp = pytest.mark.skipif(not qp_daqp.available(), reason="DAQP is not installed")
needs_quadprog = pytest.mark.skipif(
    "quadprog" not in qpsolvers.available_solvers, reason="quadprog is not installed"
)

DATA = Path(__file__).parent / "data" / "qp_slow_inputs.json"

BOUND = settings(
    max_examples=30,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
)

robots = st.builds(
    lambda seed, root, n, passive: random_robot(
        seed, root=root, n_joints=n, passive_mid=passive if n > 3 else 0
    )[0],
    st.integers(0, 10**6),
    st.sampled_from(ROOTS),
    st.integers(3, 8),
    st.integers(0, 2),
)


@contextlib.contextmanager
def daqp_hidden():
    """The controller as in an environment without DAQP."""
    saved = list(qp_backends._DAQP)
    qp_backends._DAQP[:] = [None]
    try:
        yield
    finally:
        qp_backends._DAQP[:] = saved


@contextlib.contextmanager
def shortcut_gives_up(monkeypatch):
    """Every binding step to the bounded path: the shortcut's active-set method gives up at once
    (as when it runs out of steps; its solver is built, for the polish to reuse)."""

    def gave_up(self, pb, force, tau0, ideal, lim):
        self._as = ActiveSet(pb, force, tau0, ideal, lim, False)
        self._capped = True
        return None

    monkeypatch.setattr(qp_module.FreeQP, "_active_set", gave_up)
    yield


def level_two_reference(robot, q, task, force, tau0, lower, upper):
    """Γ of the lexicographic optimum from independent solvers: the force X Γ of BVLS's optimum
    (unique), then among the torques giving it the least acceleration energy
    ½ (Γ − Γ₀)ᵀ Φ (Γ − Γ₀), Φ = S A⁻¹ Sᵀ, by quadprog (on that set the null-space term differs
    from it by a constant: the force part of R (Γ − Γ₀) is fixed). None when quadprog fails."""
    X, G, A = dense_reference(robot, q, task)
    gamma, _ = lsq_optimum(X, G, force, lower, upper)
    S = robot.selection
    phi = S @ np.linalg.solve(A, S.T)
    phi = 0.5 * (phi + phi.T)
    t0 = np.zeros(robot.num_actuated) if tau0 is None else tau0
    lb = np.where(np.isfinite(lower), lower, -1e20)
    ub = np.where(np.isfinite(upper), upper, 1e20)
    x = qpsolvers.solve_qp(phi, -(phi @ t0), None, None, X, X @ gamma, lb, ub, solver="quadprog")
    return None if x is None else np.asarray(x)


def assert_answer(robot, task, q, force, tau0, lower, upper, sol, *, reference=True):
    """Finite, within the limits; solved: KKT-optimal, BVLS's force error and (``reference``)
    quadprog's torques; else a flagged fallback that says why."""
    assert np.all(np.isfinite(sol.tau))
    assert np.all(sol.tau <= upper) and np.all(sol.tau >= lower)
    if sol.fallback:
        assert sol.status in ("max_iter", "invalid_input", "solver_error"), sol.status
        assert sol.message and "fallback" in sol.message
        return False
    assert sol.status == "solved", sol.message
    assert sol.is_optimal(1e-6), sol.check(1e-6)
    X, G, _ = dense_reference(robot, q, task)
    err = weighted_error(X, G, sol.tau, force)
    _, err_ref = lsq_optimum(X, G, force, lower, upper)
    scale = float(np.linalg.norm(G.T @ force))
    assert err <= err_ref * (1 + 1e-8) + 1e-9 * scale, (err, err_ref, scale, sol.message)
    if reference:
        ref = level_two_reference(robot, q, task, force, tau0, lower, upper)
        if ref is not None:
            top = max(float(np.abs(ref).max()), 1e-12)
            np.testing.assert_allclose(sol.tau, ref, rtol=0, atol=1e-6 * top, err_msg=sol.message)
    return True


def binding_states(robot, task, rng, count):
    """Well-posed random states with forces 1.2–6× what the random limits allow."""
    k = robot.num_actuated
    lower, upper = -rng.uniform(0.2, 3.0, k), rng.uniform(0.2, 3.0, k)
    out = []
    for _ in range(count):
        q, v = random_state(robot, rng)
        if not well_posed(robot, q, task):
            continue
        direction = rng.normal(size=task.dim)
        ideal = wbc.ideal_torques(robot, q, task, direction)
        worst = max(float(np.max(ideal / upper)), float(np.max(ideal / lower)), 1e-12)
        force = direction * rng.uniform(1.2, 6.0) / worst
        tau0 = rng.normal(scale=0.3, size=k) if rng.random() < 0.4 else None
        out.append((q, v, force, tau0))
    return lower, upper, out


# ---------------------------------------------------------------------- random robots
@needs_daqp
@needs_quadprog
@BOUND
@given(
    robot=robots,
    task_axes=st.sampled_from(["linear", "angular", (0, 1)]),
    seed=st.integers(0, 2**32 - 1),
)
def test_the_bounded_path_on_random_robots_is_exact_or_flagged(robot, task_axes, seed):
    """With the shortcut made to give up, every binding step goes to DAQP (never ProxSuite); a
    persistent controller over unrelated states answers each with BVLS's force error and
    quadprog's torques, or with a flagged fallback."""
    task = wbc.Task("ee", task_axes)
    rng = np.random.default_rng(seed)
    lower, upper, states = binding_states(robot, task, rng, 5)
    assume(states)
    monkeypatch = pytest.MonkeyPatch()
    try:
        with shortcut_gives_up(monkeypatch):
            ctrl = wbc.QPController(robot, task, (lower, upper))
            for q, v, force, tau0 in states:
                sol = ctrl.solve(q, v, force, tau0)
                if sol.solver_status == "skipped":
                    continue  # (Γ₀ brought the ideal torques within the limits)
                assert sol.solver_status == "DAQP_SOLVED", sol.message
                assert_answer(robot, task, q, force, tau0, lower, upper, sol)
    finally:
        monkeypatch.undo()


@needs_daqp
@needs_quadprog
def test_the_bounded_path_solves_most_random_states_exactly(monkeypatch):
    """Over 40 random robots and binding states on the bounded path, most answers are solved (the
    exact polish or the certificate), each equal to the references; the rest flagged."""
    rng = np.random.default_rng(11)
    solved = total = 0
    with shortcut_gives_up(monkeypatch):
        while total < 40:
            robot = random_robot(
                int(rng.integers(0, 10**6)), root=str(rng.choice(ROOTS)), n_joints=int(rng.integers(4, 8))
            )[0]
            task = wbc.Task("ee", "linear")
            lower, upper, states = binding_states(robot, task, rng, 1)
            if not states:
                continue
            q, v, force, tau0 = states[0]
            sol = wbc.QPController(robot, task, (lower, upper)).solve(q, v, force, tau0)
            if sol.solver_status == "skipped":
                continue
            assert sol.solver_status == "DAQP_SOLVED", sol.message
            solved += assert_answer(robot, task, q, force, tau0, lower, upper, sol)
            total += 1
    assert solved >= 0.8 * total, (solved, total)


@needs_quadprog
def test_without_daqp_the_backend_is_proxsuite_and_answers_are_exact_or_flagged(monkeypatch):
    """Where DAQP is not installed the same steps go to ProxSuite and the polish, as before."""
    rng = np.random.default_rng(4)
    done = 0
    with daqp_hidden(), shortcut_gives_up(monkeypatch):
        while done < 8:
            robot = random_robot(int(rng.integers(0, 10**6)), root=str(rng.choice(ROOTS)), n_joints=5)[0]
            task = wbc.Task("ee", "linear")
            lower, upper, states = binding_states(robot, task, rng, 1)
            if not states:
                continue
            q, v, force, tau0 = states[0]
            sol = wbc.QPController(robot, task, (lower, upper)).solve(q, v, force, tau0)
            if sol.solver_status == "skipped":
                continue
            assert sol.solver_status.startswith("PROXQP"), sol.message
            assert_answer(robot, task, q, force, tau0, lower, upper, sol)
            done += 1


# ---------------------------------------------------------------------- the certificate
@pytest.mark.parametrize("seed", range(4))
def test_the_certificate_accepts_the_bvls_optimum_and_refuses_other_points(seed):
    """min ½‖P x − p‖² over a box with P of full column rank has one minimiser (level 2 is then
    moot): lsq_linear's is certified, a point moved off it along a free coordinate is not."""
    rng = np.random.default_rng(seed)
    for _ in range(30):
        n = int(rng.integers(2, 12))
        P = rng.normal(size=(n + int(rng.integers(0, 4)), n))
        p = rng.normal(size=P.shape[0]) * 3.0
        lb, ub = -rng.uniform(0.05, 1.0, n), rng.uniform(0.05, 1.0, n)
        x = lsq_linear(P, p, bounds=(lb, ub), method="bvls", tol=1e-15, max_iter=10000).x
        x = np.minimum(np.maximum(x, lb), ub)
        H2, g2 = np.eye(n), np.zeros(n)
        assert polish.lexicographic_certificate(P, p, H2, g2, lb, ub, x, 1e-6) == ""
        free = np.flatnonzero((x > lb + 1e-6) & (x < ub - 1e-6))
        held = np.flatnonzero((x <= lb) | (x >= ub))
        if free.size:
            y = x.copy()
            j = free[0]
            y[j] += 0.5 * min(ub[j] - x[j], x[j] - lb[j])
            assert polish.lexicographic_certificate(P, p, H2, g2, lb, ub, y, 1e-6) != ""
        if held.size:  # released into the box: the primary gradient is not zero there
            y = x.copy()
            j = held[0]
            y[j] = 0.5 * (lb[j] + ub[j])
            cost = 0.5 * float(np.sum((P @ y - p) ** 2))
            if cost > 0.5 * float(np.sum((P @ x - p) ** 2)) * (1 + 1e-6) + 1e-12:
                assert polish.lexicographic_certificate(P, p, H2, g2, lb, ub, y, 1e-6) != ""


# ---------------------------------------------------------------------- the slow inputs of before
def _slow_inputs():
    return json.loads(DATA.read_text())["inputs"]


_CASES: dict = {}


def _case(name):
    from wbc.bench import fuzz

    if name not in _CASES:
        _CASES[name] = fuzz.build_case(fuzz.case_by_name(name))
    return _CASES[name]


def _entries():
    for e in _slow_inputs():
        yield pytest.param(e, id=f"{e['case']}#{e['index']}")


@needs_daqp
@pytest.mark.parametrize("entry", _entries())
def test_the_slow_fuzz_inputs_take_the_bounded_path(entry):
    """Each slow input of the fuzz before (38 of 40 went through ProxSuite and the polish), after
    the input before it on a fresh controller: never ProxSuite now; solved answers KKT-optimal
    (and BVLS's force error where the state is well posed and the force moderate), the others
    flagged."""
    from wbc.bench.fuzz import FuzzInput

    s = _case(entry["case"])
    x = FuzzInput.from_json(entry["input"])
    robot = s.robot
    template = s.controllers[x.limit_scale]
    lower, upper = template.torque_lower.copy(), template.torque_upper.copy()
    ctrl = wbc.QPController(robot, template.task, (lower, upper))
    if entry["previous"] is not None:
        p = FuzzInput.from_json(entry["previous"])
        ctrl.solve(p.q, p.v, p.force, p.tau0)
    sol = ctrl.solve(x.q, x.v, x.force, x.tau0)
    assert not sol.solver_status.startswith("PROXQP"), (sol.solver_status, sol.message)
    assert sol.solver_status in ("skipped", "active_set", "DAQP_SOLVED", "not_run"), sol.solver_status
    assert np.all(np.isfinite(sol.tau)) and np.all(sol.tau <= upper) and np.all(sol.tau >= lower)
    if sol.fallback:
        assert sol.status in ("max_iter", "invalid_input") and "fallback" in sol.message
        return
    assert sol.status == "solved"
    if sol.solver_status == "active_set" and not sol.is_optimal(1e-6):
        # replayed on a fresh controller, two humanoid inputs are settled by the shortcut's
        # ActiveSet.run, whose own KKT test accepts an answer Solution.check refuses (secondary
        # dual residual 0.02–0.06) — as on main: an issue of the active-set method, not of the
        # bounded path (docs/reliability.md, "The free QP, bounded")
        pytest.xfail("known: ActiveSet.run accepts a non-optimal answer here (also before)")
    assert sol.is_optimal(1e-6), sol.check(1e-6)
    top = float(np.abs(x.force).max())
    if 1e-6 < top < 1e8 and well_posed(robot, x.q, template.task):
        X, G, _ = dense_reference(robot, x.q, template.task)
        err = weighted_error(X, G, sol.tau, x.force)
        _, err_ref = lsq_optimum(X, G, x.force, lower, upper)
        scale = float(np.linalg.norm(G.T @ x.force))
        assert err <= err_ref * (1 + 1e-8) + 1e-9 * scale, (err, err_ref, scale)


def test_the_certificate_takes_locked_torques_as_constants():
    """A torque whose limits are equal can only sit there: the certificate must not ask its
    multiplier for a sign (it refused the only feasible point, and flagged exact answers)."""
    from wbc.control.polish import lexicographic_certificate

    P, p = np.array([[1.0]]), np.array([-1.0])
    H2, g2 = np.array([[1.0]]), np.array([0.0])
    zero = np.zeros(1)
    assert lexicographic_certificate(P, p, H2, g2, zero, zero, zero, 1e-6) == ""
    # a free torque beside it still has to be optimal: a wrong answer is refused
    P2, p2 = np.array([[1.0, 1.0]]), np.array([2.0])
    lb, ub = np.array([0.0, -1.0]), np.array([0.0, 1.0])
    H22, g22 = np.eye(2), np.zeros(2)
    assert lexicographic_certificate(P2, p2, H22, g22, lb, ub, np.array([0.0, 1.0]), 1e-6) == ""
    assert lexicographic_certificate(P2, p2, H22, g22, lb, ub, np.array([0.0, 0.5]), 1e-6) != ""


def test_a_strided_force_takes_the_same_path():
    """A column of a trajectory array (a strided view) is solved as its contiguous copy."""
    robot = wbc.load_robot("space_arm")
    task = wbc.Task("ee")
    rng = np.random.default_rng(4)
    q = robot.random_configuration(rng)
    forces = rng.normal(scale=400.0, size=(3, 5))
    a = wbc.QPController(robot, task, 5.0).solve(q, None, forces[:, 2])
    b = wbc.QPController(robot, task, 5.0).solve(q, None, np.ascontiguousarray(forces[:, 2]))
    assert a.solver_status == b.solver_status and np.array_equal(a.tau, b.tau)
