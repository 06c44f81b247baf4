"""The contact QP's bounded path: the shortcut (DAQP's dual active set when installed, else the
primal rounds capped at 12) and the capped ProxSuite path give the optimum that independent solvers
find, or a flagged fallback — never an unflagged wrong answer; the fuzz's slow inputs take the
bounded path. (Times are measured by ``wbc bench --fuzz``, not asserted here.)"""

from __future__ import annotations

import contextlib
import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import qpsolvers
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import wbc
from wbc.bench import fuzz
from wbc.control import contact_daqp, qp_backends
from wbc.control.contact_mappings import contact_ideal_torques
from wbc.control.contact_qp import COLD_ROUNDS, SHORTCUT_ROUNDS
from wbc.dynamics.contact_terms import compute_contact_terms
from wbc.model.contacts import Contact
from wbc.model.random_robots import random_robot

sys.path.insert(0, str(Path(__file__).parent))
from test_contact_qp import check_solution, needs_daqp, reference  # noqa: E402
from test_contact_terms import random_state  # noqa: E402

SLOW_INPUTS = Path(__file__).parent / "data" / "contact_qp_slow_inputs.json"

#: the paths that never run ProxSuite: the ideal torques, the shortcut, the immediate fallbacks
BOUNDED = ("skipped", "active_set", "DAQP_INFEASIBLE", "not_run")


@contextlib.contextmanager
def daqp_hidden(hidden: bool):
    """The controller as without DAQP installed (``hidden``), restored after the block."""
    saved = list(qp_backends._DAQP)
    if hidden:
        qp_backends._DAQP[:] = [None]
    try:
        yield
    finally:
        qp_backends._DAQP[:] = saved


def quadprog_reference(mats):
    """The same QP by quadprog (Goldfarb–Idnani's dual active set, another exact method) through
    qpsolvers, on the problem as given (no scaling of ours); None when it finds no solution."""
    if "quadprog" not in qpsolvers.available_solvers:
        return None
    kw = {"G": mats.G, "h": mats.u} if mats.G.shape[0] else {}
    lb = np.where(np.isfinite(mats.lower), mats.lower, -1e20)
    ub = np.where(np.isfinite(mats.upper), mats.upper, 1e20)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return qpsolvers.solve_qp(mats.H, mats.g, lb=lb, ub=ub, solver="quadprog", **kw)
        except Exception:  # noqa: BLE001 - quadprog's own errors: no reference
            return None


def feasible_references(mats) -> list[np.ndarray]:
    """The answers of DAQP (through qpsolvers, on the Jacobi-scaled problem) and quadprog that
    satisfy the constraints (1e-7 relative: either can return a point that violates them, e.g.
    DAQP's default primal tolerance on a badly scaled row), best objective first."""
    out = []
    for x in (reference(mats), quadprog_reference(mats)):
        if x is None or not np.isfinite(x).all():
            continue
        tol = 1e-7 * max(1.0, float(np.abs(x).max()), float(np.abs(mats.u).max(initial=0.0)))
        if mats.violation(x) <= tol:
            out.append(x)
    return sorted(out, key=mats.objective)


def assert_exact_or_flagged(sol, mats, ct, qp, *, ideal=None):
    """A success is the unique optimum that DAQP and quadprog find on the same matrices; a failure
    is a flagged fallback, and "infeasible" only where neither finds a feasible point."""
    check_solution(sol, qp, ct)
    if sol.solver_status == "skipped":
        assert ideal is not None and np.array_equal(sol.tau, ideal)
        return
    refs = feasible_references(mats)
    if not sol.success:
        assert sol.fallback and sol.status in ("infeasible", "max_iter", "solver_error", "invalid_input")
        if sol.status == "infeasible":
            assert not refs, "reported infeasible where an independent solver finds a feasible point"
        return
    assert not sol.fallback and sol.is_optimal()
    assert refs, "reported solved where no independent solver finds a feasible point"
    best = refs[0]
    top = float(np.abs(best).max())
    scale = abs(float(mats.g @ best)) + abs(float(best @ mats.H @ best)) + 1e-300
    assert mats.objective(sol.tau) <= mats.objective(best) + 1e-9 * scale
    # unique optimum (H positive definite): the same torques, also along the flat ε-directions
    assert np.abs(sol.tau - best).max() <= 1e-6 * top


@pytest.mark.slow
@needs_daqp
@pytest.mark.parametrize("hidden", [False, True], ids=["daqp", "without-daqp"])
@settings(max_examples=60)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(8, 12),
    mu=st.floats(0.05, 1.0),
    limit=st.floats(2.0, 200.0),
    data=st.data(),
)
def test_random_robots_a_sequence_of_steps_is_exact_or_flagged(hidden, seed, n, mu, limit, data):
    """A persistent controller (its working set carried from step to step, as in a control loop)
    on random robots with contacts and random states, forces from 1 N to 10 kN: every answer is
    DAQP's and quadprog's optimum or a flagged fallback; with DAQP no step runs ProxSuite."""
    robot, _ = random_robot(seed, n_joints=n, gravity=True, torque_limit=limit)
    count = data.draw(st.integers(1, 2))
    bodies = data.draw(st.lists(st.integers(0, n - 1), min_size=count, max_size=count, unique=True))
    contacts = tuple(
        Contact(f"body{b}", data.draw(st.sampled_from(["point", "surface", "grasp"])), friction=mu)
        for b in bodies
    )
    task = wbc.Task("ee")
    rng = np.random.default_rng(seed)
    with daqp_hidden(hidden):
        qp = wbc.QPController(robot, task, contacts=contacts)
        solved = 0
        for _ in range(6):
            q, v = random_state(robot, rng)
            v *= 0.1
            try:
                ct = compute_contact_terms(robot, q, task, contacts, v)
                ct.check_rank()
            except wbc.RankDeficientError:
                continue
            if float(np.linalg.cond(ct.actuated_task_map)) > 1e5:
                continue
            force = rng.normal(size=3) * 10.0 ** rng.uniform(0, 3.5)
            sol = qp.solve(q, v, force, terms=ct)
            mats = qp.matrices(ct, force)
            ideal = contact_ideal_torques(robot, q, task, contacts, force, terms=ct)
            assert_exact_or_flagged(sol, mats, ct, qp, ideal=ideal)
            if not hidden:
                assert sol.solver_status in BOUNDED or sol.solver_status.startswith("DAQP")
            elif sol.solver_status == "active_set":  # the primal rounds, capped
                cap = SHORTCUT_ROUNDS if "previous step's" in sol.message else COLD_ROUNDS
                assert sol.iterations <= cap
            solved += sol.solver_status != "skipped"
        assume(solved > 0)


@needs_daqp
@pytest.mark.parametrize("case", fuzz.CONTACT_SCENARIOS)
def test_the_fuzz_slow_inputs_take_the_bounded_path_and_are_exact(case):
    """The inputs on which ``wbc bench --fuzz`` found the contact QP slow (tests/data, each after
    the input before it, as ``--fuzz-replay`` does): with DAQP none runs ProxSuite, DAQP's
    iterations stay under its cap, and every answer is the optimum of the independent solvers or a
    flagged fallback ("infeasible" only where they find no feasible point)."""
    doc = json.loads(SLOW_INPUTS.read_text())
    (entry,) = [r for r in doc["results"] if r["case"] == f"contact_qp:{case}"]
    try:
        setup = fuzz.build_case(fuzz.case_by_name(entry["case"]))
    except wbc.WbcError as exc:  # example-robot-data missing
        pytest.skip(str(exc).splitlines()[0])
    assert entry["worst"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for w in entry["worst"]:
            ctrl = fuzz.build_case(fuzz.case_by_name(entry["case"])).controllers[w["input"]["limit_scale"]]
            if w["previous"] is not None:
                p = fuzz.FuzzInput.from_json(w["previous"])
                ctrl.solve(p.q, p.v, p.force, p.tau0)
            x = fuzz.FuzzInput.from_json(w["input"])
            sol = ctrl.solve(x.q, x.v, x.force, x.tau0)
            assert sol.solver_status in BOUNDED, (w["index"], sol.solver_status, sol.message)
            assert sol.iterations <= 2 * contact_daqp.ITER_LIMIT
            if sol.status == "invalid_input":
                continue
            ct = compute_contact_terms(setup.robot, x.q, ctrl.task, ctrl.contacts, x.v)
            mats = ctrl.matrices(ct, x.force, x.tau0)
            ideal = ctrl._ideal(ct, x.force, x.tau0)[0]
            assert_exact_or_flagged(sol, mats, ct, ctrl, ideal=ideal)
