"""The compiled per-step core (:mod:`wbc._fused`) against the pure-Python terms and dense
formulas: the same terms, torques, forces and saturation to rounding, on many random robots
(trees with floating, prismatic, planar and fixed bases, every task axis set); memory-safe
refusals of bad arguments. No timing is asserted (see ``wbc bench``)."""

from __future__ import annotations

import os

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import wbc
from wbc.control.controllers import make_controller
from wbc.dynamics import task_terms as terms_module
from wbc.dynamics.terms import compute_terms
from wbc.model.random_robots import random_robot

fused = terms_module._fused
needs_compiled = pytest.mark.skipif(fused is None, reason="WBC_PURE_PYTHON=1: no compiled core to compare")

AXES = st.sampled_from(["linear", "angular", "full", (0,), (0, 2), (3, 1, 5), (5, 4, 3, 2, 1)])
ROOTS = st.sampled_from(["free_flyer", "prismatic", "planar", "fixed"])


def test_the_compiled_core_is_built():
    """The extension builds with the package (pip install -e . compiles it): without it every
    control step silently takes the slower pure-Python path. WBC_PURE_PYTHON=1 turns it off on
    purpose, and only then may it be missing."""
    if os.environ.get("WBC_PURE_PYTHON", "") not in ("", "0"):
        assert not terms_module.COMPILED
        return
    assert terms_module.COMPILED, "wbc._fused did not build: reinstall with a C compiler (pip install -e .)"
    robot, _ = random_robot(1, root="free_flyer", n_joints=4)
    t = compute_terms(robot, robot.random_configuration(np.random.default_rng(0)), wbc.Task("ee"))
    t._core()
    assert t._compiled and "_fused" in t.__dict__


class _NoCore:
    """Stands in for the compiled core: any call to it fails the test."""

    def __getattr__(self, name):
        def fail(*args, **kwargs):
            raise AssertionError(f"the compiled core ({name}) was called inside Robot.pure_python()")

        return fail


@needs_compiled
def test_pure_python_switches_the_compiled_core_off_for_the_block_only(monkeypatch):
    """Inside ``robot.pure_python()`` the terms come from the pure-Python code (the compiled core
    is never called) and equal the compiled ones to rounding; after it, also after an exception,
    the robot uses the compiled core again and no terms of the other path are served from the
    cache. Another robot keeps the compiled core throughout."""
    from wbc.dynamics import contact_terms
    from wbc.model.catalog import robot_spec
    from wbc.model.contacts import Contact

    robot = wbc.Robot.from_urdf(robot_spec("humanoid").urdf, free_flyer=True)
    other, _ = random_robot(5, root="free_flyer", n_joints=4)
    task = wbc.Task("right_palm", "full")
    feet = (Contact("left_sole"), Contact("right_sole"))
    q, v, _ = _state(robot, 3)
    force = np.array([1.0, -2.0, 0.5, 0.1, 0.0, -0.3])
    t = compute_terms(robot, q, task, v)
    t._core()
    ct = wbc.compute_contact_terms(robot, q, task, feet, v, terms=t)
    assert robot.uses_compiled_core and t._compiled and "_cfused" in ct.__dict__
    tau = wbc.ideal_torques(robot, q, task, force, v=v, terms=t, compensate=True)
    tau_c = wbc.contact_ideal_torques(robot, q, task, feet, force, v=v, terms=ct)
    with robot.pure_python():
        assert not robot.uses_compiled_core and other.uses_compiled_core
        with monkeypatch.context() as m:
            m.setattr(terms_module, "_fused", _NoCore())
            m.setattr(contact_terms, "_CONTACT_CORE", _NoCore().contact_core)
            p = compute_terms(robot, q, task, v)
            p._core()
            pc = wbc.compute_contact_terms(robot, q, task, feet, v, terms=p)
            assert p is not t and not p._compiled and "_fused" not in p.__dict__
            assert pc is not ct and "_cfused" not in pc.__dict__
            for name in ("ainv_jt", "inverse_task_inertia", "_dtd"):
                _close(getattr(p, name), getattr(t, name), 1e-12, name)
            for name in ("contact_force_map", "contact_force_bias", "holding_torques", "torque_to_force"):
                _close(getattr(pc, name), getattr(ct, name), 1e-12, name)
            _close(
                wbc.ideal_torques(robot, q, task, force, v=v, terms=p, compensate=True),
                tau,
                1e-12,
                "ideal torques",
            )
            _close(
                wbc.contact_ideal_torques(robot, q, task, feet, force, v=v, terms=pc),
                tau_c,
                1e-12,
                "contact ideal torques",
            )
    assert robot.uses_compiled_core
    again = compute_terms(robot, q, task, v)
    assert again is not p and again._compiled  # the pure terms are not served from the cache
    with pytest.raises(RuntimeError, match="inside"):
        with robot.pure_python():
            with robot.pure_python():  # nested: the inner block restores what the outer set
                pass
            assert not robot.uses_compiled_core
            raise RuntimeError("inside")
    assert robot.uses_compiled_core
    cached = compute_terms(robot, q, task, v)
    with robot.pure_python(False):  # disabled: nothing changes, not even the cache
        assert robot.uses_compiled_core and compute_terms(robot, q, task, v) is cached


def _compiled_terms(seed, n_joints, state_seed):
    """A random floating-base robot and its terms at a random state, from the compiled core."""
    robot, _ = random_robot(seed, root="free_flyer", n_joints=n_joints)
    q = robot.random_configuration(np.random.default_rng(state_seed))
    t = compute_terms(robot, q, wbc.Task("ee"))
    t._core()
    return robot, t


def _state(robot, seed):
    rng = np.random.default_rng(seed)
    return robot.random_configuration(rng, position_range=0.5), rng.normal(size=robot.nv), rng


def _close(a, b, rtol=1e-9, what=""):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = max(1.0, float(np.abs(b).max(initial=0.0)))
    err = float(np.abs(a - b).max(initial=0.0))
    assert err <= rtol * scale, f"{what}: |Δ| = {err:.3g} (scale {scale:.3g})"


def _dense_reference(robot, q, task):
    """Y = A⁻¹Jᵀ, Λ⁻¹, Ĵᵀ = (J_a − J_b A_bb⁻¹ A_ba)ᵀ and G = Ĵ Y_a by dense NumPy inverses."""
    A = pin.crba(robot.model, robot.data, q).copy()
    A = np.triu(A) + np.triu(A, 1).T
    fid = robot.model.getFrameId(task.frame)
    J = np.asarray(pin.computeFrameJacobian(robot.model, robot.data, q, fid, pin.LOCAL_WORLD_ALIGNED))
    J = J.reshape(6, robot.nv)[list(task.rows)]
    nb = robot.passive_dofs.size
    Y = np.linalg.solve(A, J.T)
    jhat_t = J[:, nb:].T
    if nb:
        jhat_t = jhat_t - A[nb:, :nb] @ np.linalg.solve(A[:nb, :nb], J[:, :nb].T)
    M = A[nb:, nb:] - (A[nb:, :nb] @ np.linalg.solve(A[:nb, :nb], A[:nb, nb:]) if nb else 0.0)
    return A, J, Y, jhat_t, M


@pytest.mark.slow
@needs_compiled
@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), root=ROOTS, n=st.integers(1, 12), axes=AXES)
def test_compiled_terms_equal_the_python_terms_and_dense_formulas(seed, root, n, axes):
    robot, _ = random_robot(seed % 10_000, root=root, n_joints=n)
    task = wbc.Task("ee", axes)
    q, v, _ = _state(robot, seed)
    t = compute_terms(robot, q, task, v)
    t._core()
    assert t._compiled and "_fused" in t.__dict__
    with robot.pure_python():
        p = compute_terms(robot, q, task, v)
        p._core()
        assert not p._compiled and "_fused" not in p.__dict__
    A, J, Y, jhat_t, M = _dense_reference(robot, q, task)
    nb = robot.passive_dofs.size
    for name in ("ainv_jt", "_ya", "_jhat_t", "_dtd", "inverse_task_inertia"):
        _close(t.__dict__[name], p.__dict__[name], 1e-7, name)
    _close(t.ainv_jt, Y, 1e-7, "Y against a dense solve")
    _close(t._jhat_t, jhat_t, 1e-7, "Ĵᵀ against the dense elimination")
    _close(t._dtd, jhat_t.T @ Y[nb:], 1e-7, "G = Ĵ Y_a")
    _close(t._dtd, t._dtd.T, 0.0, "G symmetric")
    _close(t.inverse_task_inertia, t.inverse_task_inertia.T, 0.0, "Λ⁻¹ symmetric")
    # the factors: L Lᵀ reproduces the matrix
    for key, mat, py_key in (("_gram", t._dtd, "_gram"),):
        lg, rc = t.__dict__[key]
        lg_p, rc_p = p.__dict__[py_key]
        # at a singular state one factorization may fail where the other gets a tiny pivot:
        # both count as rank deficient (a factor with rcond below DEFAULT_RCOND is not used)
        usable = lg is not None and rc >= terms_module.DEFAULT_RCOND
        usable_p = lg_p is not None and rc_p >= terms_module.DEFAULT_RCOND
        if usable != usable_p:
            assert min(rc, rc_p) < 10 * terms_module.DEFAULT_RCOND, (rc, rc_p)
        if lg is not None:
            _close(lg @ lg.T, mat, 1e-12, "L_G L_Gᵀ = G")
            assert np.all(np.triu(lg, 1) == 0)
            # the rcond is LAPACK's estimate, as on the pure path (the same rank decisions): equal
            # to rounding, and never below the exact 1-norm value (it bounds ‖L⁻¹‖₁ from below)
            exact = 1.0 / (np.linalg.norm(lg, 1) * np.linalg.norm(np.linalg.inv(lg), 1))
            assert rc >= exact * (1 - 1e-9)
            if lg_p is not None and rc_p > 1e-5:  # (near singular, the factors' rounding shows)
                assert rc == pytest.approx(rc_p, rel=1e-6)
    lf = t._lambda_inv_factor
    if lf is not None:
        _close(lf @ lf.T, t.inverse_task_inertia, 1e-12, "L_Λ L_Λᵀ = Λ⁻¹")
    # M v_a by the sparse product and the passive block, against the dense Schur complement
    v_a = v[nb:]
    _close(t.inertia_times(v_a), M @ v_a, 1e-9, "M v_a")
    # the terms read off the dense factor, on demand, agree with the compiled ones
    _close(t.actuated_task_map.T @ t.actuated_task_map, t._dtd, 1e-7, "DᵀD = G")
    _close(t.actuated_inertia_cholesky @ t.actuated_task_map, t._jhat_t, 1e-7, "L_M D = Ĵᵀ")


@pytest.mark.slow
@needs_compiled
@settings(max_examples=120, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    root=ROOTS,
    n=st.integers(1, 10),
    axes=AXES,
    damping=st.sampled_from([0.0, 4.0]),
    scale=st.floats(1e-3, 1e3),
)
def test_compiled_commands_equal_the_python_commands(seed, root, n, axes, damping, scale):
    """Every controller's Command (torques, applied torques, produced force, limits hit) from
    the compiled core equals the pure-Python one to rounding, inside and beyond the limits."""
    robot, _ = random_robot(seed % 10_000, root=root, n_joints=n, torque_limit=5.0)
    task = wbc.Task("ee", axes)
    q, v, rng = _state(robot, seed)
    force = scale * rng.normal(size=task.dim)
    names = ["ideal", "qp", "generalized_transpose"]  # (random_robot's passive joints: the root)
    for name in names:
        ctrl = make_controller(name, robot, task, damping)
        robot.state_cache.clear()
        a = ctrl.command(compute_terms(robot, q, task, v), v, force)
        with robot.pure_python():
            pure = make_controller(name, robot, task, damping)
            b = pure.command(compute_terms(robot, q, task, v), v, force)
        assert a.status.split(":")[0] == b.status.split(":")[0], name
        if a.damped or b.damped:
            continue  # a rank-deficient state: both damp (the rcond tests differ only in estimate)
        _close(a.tau, b.tau, 1e-6, f"{name} tau")
        _close(a.tau_applied, b.tau_applied, 1e-6, f"{name} tau_applied")
        _close(a.force, b.force, 1e-6, f"{name} force")
        # a limit hit within rounding of its threshold may differ; none other
        far = np.abs(b.tau - np.clip(b.tau, ctrl.lower, ctrl.upper)) > 1e-6 * np.maximum(1, np.abs(b.tau))
        hit_a, hit_b = set(a.limits_hit.tolist()), set(b.limits_hit.tolist())
        assert set(np.flatnonzero(far)) <= hit_a & hit_b, name


@needs_compiled
def test_compiled_ideal_torques_produce_the_force_against_pinocchio():
    """Independent of both implementations: the ideal torques of the compiled core, applied to
    the robot at rest without gravity, give the task acceleration Λ⁻¹F that F applied at the
    frame gives (Pinocchio's forward dynamics, Eq. 23)."""
    for seed, root in ((1, "free_flyer"), (2, "planar"), (3, "fixed"), (4, "prismatic")):
        robot, _ = random_robot(seed, root=root, n_joints=9)
        task = wbc.Task("ee", "full")
        q, _, rng = _state(robot, seed)
        force = rng.normal(size=6) * 10
        tau = wbc.ideal_torques(robot, q, task, force)
        assert "_fused" in compute_terms(robot, q, task).__dict__
        model, data = robot.model, robot.data
        fid = model.getFrameId("ee")
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        full = np.zeros(robot.nv)
        full[robot.actuated_dofs] = tau
        zero = np.zeros(robot.nv)
        model.gravity.linear[:] = 0.0
        qdd_tau = pin.aba(model, data, q, zero, full)
        qdd_f = pin.aba(model, data, q, zero, J.T @ force)
        np.testing.assert_allclose(J @ qdd_tau, J @ qdd_f, rtol=1e-8, atol=1e-8)


@needs_compiled
def test_a_singular_inertia_is_a_model_error_on_the_compiled_path():
    """A coordinate that moves no mass makes A singular: the tree factorization stops there
    with the project's ModelError, never a NaN."""
    robot, _ = random_robot(7, root="free_flyer", n_joints=5)
    q = robot.random_configuration(np.random.default_rng(0))
    t = compute_terms(robot, q, wbc.Task("ee"))
    a = t._a_upper.copy()
    a[-1, -1] = 0.0  # the last coordinate: no inertia
    a[:, -1] = 0.0
    info = fused.core(a, t.jacobian, robot._dof_tree, robot._nb, {}, 1e-7)
    assert info == robot.nv
    t._a_upper = a
    with pytest.raises(wbc.ModelError, match="not positive definite"):
        t._core()


@needs_compiled
def test_tree_segments_follow_the_parents():
    robot, _ = random_robot(11, root="free_flyer", n_joints=12)
    tree = robot._dof_tree
    parents = np.array(robot.data.parents_fromRow)
    for c in range(robot.nv):
        chain, i = [c], parents[c]
        while i >= 0:
            chain.append(i)
            i = parents[i]
        seg = tree.ancestors[tree.offsets[c] : tree.offsets[c + 1]]
        assert seg.tolist() == chain
    assert tree.size == tree.offsets[-1]


@needs_compiled
def test_bad_arguments_are_refused_not_read_out_of_bounds():
    robot, t = _compiled_terms(2, 4, 0)
    core = t._fused
    tree = robot._dof_tree
    with pytest.raises(ValueError):
        fused.core(t._a_upper[:-1], t.jacobian, tree, robot._nb, {}, 1e-7)
    with pytest.raises(ValueError):
        fused.core(t._a_upper.astype(np.float32), t.jacobian, tree, robot._nb, {}, 1e-7)
    with pytest.raises(ValueError):
        fused.core(t._a_upper, np.zeros((7, robot.nv)), tree, robot._nb, {}, 1e-7)
    with pytest.raises(ValueError):
        fused.core(t._a_upper, t.jacobian, tree, robot.nv, {}, 1e-7)
    with pytest.raises(ValueError):
        fused.Tree([0, 0])  # a coordinate cannot be its own parent
    with pytest.raises(ValueError):
        core.ideal(np.zeros(2))
    with pytest.raises(ValueError):
        core.ideal(np.zeros(3), np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError):
        core.inertia_times(np.zeros(robot.nv))
    with pytest.raises(ValueError):
        core.finish(np.zeros(core.k), fused.Limits(np.zeros(2), np.ones(2), np.zeros(2), np.ones(2)))
    with pytest.raises(ValueError):
        fused.Limits(np.zeros(2), np.ones(3), np.zeros(2), np.ones(2))


@needs_compiled
def test_strided_inputs_are_read_by_their_strides():
    """Forces and torques that are views (a column of a matrix) give the contiguous answer."""
    robot, t = _compiled_terms(5, 6, 1)
    core = t._fused
    forces = np.random.default_rng(2).normal(size=(3, 4))
    taus = np.random.default_rng(3).normal(size=(core.k, 2))
    assert np.array_equal(
        core.ideal(forces[:, 1], taus[:, 0]), core.ideal(forces[:, 1].copy(), taus[:, 0].copy())
    )
    assert np.array_equal(core.produced_force(taus[:, 1]), core.produced_force(taus[:, 1].copy()))


@needs_compiled
def test_used_robots_terms_and_controllers_copy_and_pickle():
    """The compiled core holds raw buffers: a robot whose terms came from it, the terms
    themselves and a closed-form controller still deep-copy and pickle (multiprocessing), and
    the copies give the same torques. (The QP controllers hold their ProxSuite problem and do
    not copy, on either path.)"""
    import copy
    import pickle

    robot, _ = random_robot(3, root="free_flyer", n_joints=6)
    task = wbc.Task("ee")
    q, v, _ = _state(robot, 3)
    force = np.array([1.0, -2.0, 0.5])
    tau = wbc.ideal_torques(robot, q, task, force)
    terms = compute_terms(robot, q, task, v)
    ctrl = make_controller("qp", robot, task, 2.0)
    cmd = ctrl.command(terms, v, force)
    for clone in (copy.deepcopy(robot), pickle.loads(pickle.dumps(robot))):
        assert np.allclose(wbc.ideal_torques(clone, q, task, force), tau, rtol=1e-12, atol=1e-12)
    t2 = pickle.loads(pickle.dumps(terms))
    assert "_fused" not in t2.__dict__
    _close(t2.produced_force(cmd.tau_applied), cmd.force, 1e-10, "produced force after pickling")
    ideal = make_controller("ideal", robot, task, 2.0)  # (holds the compiled Limits)
    first = ideal.command(compute_terms(robot, q, task, v), v, force)
    c2 = copy.deepcopy(ideal)
    # (the copy's cached terms of this state lost their compiled core: equal to rounding)
    _close(c2.command(compute_terms(c2.robot, q, task, v), v, force).tau, first.tau, 1e-10, "copy")


@needs_compiled
def test_rank_decisions_match_the_pure_python_path():
    """Both paths estimate the rcond of the Gram factor with LAPACK's dtrcon: a state whose exact
    1-norm rcond is below a user's threshold but whose estimate is above it is decided the same
    way on both (found by review: seed 2796, 8 joints, full task, rcond 0.0024)."""
    robot, _ = random_robot(2796, root="free_flyer", n_joints=8)
    task = wbc.Task("ee", "full")
    rng = np.random.default_rng(0)
    for _ in range(40):
        q = robot.random_configuration(rng, position_range=0.5)
        force = rng.normal(size=6)
        outcomes = []
        for pure in (False, True):
            with robot.pure_python(pure):
                robot.state_cache.clear()
                try:
                    outcomes.append(wbc.ideal_torques(robot, q, task, force, rcond=0.0024))
                except wbc.RankDeficientError:
                    outcomes.append(None)
        assert (outcomes[0] is None) == (outcomes[1] is None)
        if outcomes[0] is not None:
            _close(outcomes[0], outcomes[1], 1e-6, "ideal torques")


@needs_compiled
def test_the_compiled_objects_refuse_misuse():
    robot, t = _compiled_terms(2, 4, 0)
    core, k = t._fused, t._fused.k
    with pytest.raises(TypeError):
        core.finish(np.zeros(k), None)
    with pytest.raises(TypeError):
        core.within(np.zeros(k), None)
    with pytest.raises(TypeError):
        fused.core(t._a_upper, t.jacobian, None, robot._nb, {}, 1e-7)
    with pytest.raises(TypeError):
        fused.FusedCore()
    bare = fused.FusedCore.__new__(fused.FusedCore)
    with pytest.raises(ValueError, match="not built"):
        bare.inertia_times(np.zeros(0))
    tree = robot._dof_tree
    with pytest.raises(TypeError, match="immutable"):
        tree.__init__([-1] * robot.nv)
    with pytest.raises(ValueError):
        tree.parents[0] = 3  # read-only
    tree.ancestors[:] = 10**8  # a copy: the tree is unchanged
    assert tree.ancestors.max() < robot.nv
    with pytest.raises(ValueError, match="byte order"):
        core.ideal(np.zeros(3).astype(">f8"))
    with pytest.raises(ValueError, match="byte order"):
        fused.core(t._a_upper.astype(">f8"), t.jacobian, tree, robot._nb, {}, 1e-7)
    # τ·τ overflows with infinite limits: not "within" (as the pure path's finiteness test)
    inf = np.full(k, np.inf)
    assert not core.within(np.full(k, 1e200), fused.Limits(-inf, inf, -inf, inf))
    assert core.within(np.full(k, 1.0), fused.Limits(-inf, inf, -inf, inf))


@pytest.mark.parametrize("name", ["ideal", "qp", "generalized_transpose"])
def test_commands_validate_a_velocity_that_is_not_the_terms_own(name):
    """On both paths: a wrong-sized or non-finite v is the project's InvalidInputError (was a raw
    NumPy error, a silent truncation or a false 'overflow'); None is zero velocity."""
    robot, _ = random_robot(4, root="free_flyer", n_joints=5)
    task = wbc.Task("ee")
    q, v, _ = _state(robot, 4)
    force = np.array([0.5, 0.0, -1.0])
    for pure in (False, True):
        with robot.pure_python(pure):
            ctrl = make_controller(name, robot, task, 3.0)
            terms = compute_terms(robot, q, task, v)
            for bad in (v[:-1], np.append(v, 0.0), np.where(np.arange(robot.nv) == 2, np.nan, v)):
                with pytest.raises(wbc.InvalidInputError, match="v"):
                    ctrl.command(terms, bad, force)
            zero = ctrl.command(terms, None, force)
            same = ctrl.command(terms, np.zeros(robot.nv), force)
            assert np.array_equal(zero.tau, same.tau)


def test_controller_limits_are_read_only():
    robot, _ = random_robot(4, root="free_flyer", n_joints=5)
    ctrl = make_controller("ideal", robot, wbc.Task("ee"))
    with pytest.raises(AttributeError):
        ctrl.lower = np.zeros(robot.num_actuated)
    with pytest.raises(ValueError):
        ctrl.upper[0] = 0.0


@needs_compiled
def test_the_rcond_estimate_is_lapacks():
    """The compiled rcond of a Gram or Λ⁻¹ factor is LAPACK's dtrcon('1', 'L') estimate (Hager–
    Higham), recomputed: the rank decisions of both paths are the same, not just close. 20 000
    random lower triangular matrices of size 1–6, condition numbers up to ~1e12."""
    from scipy.linalg.lapack import dtrcon

    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(20_000):
        n = int(rng.integers(1, 7))
        L = np.tril(rng.normal(size=(n, n)) * np.exp(rng.normal(size=(n, n)) * rng.uniform(0, 6)))
        d = np.abs(np.diag(L)) * np.exp(-rng.uniform(0, 25) * (rng.random(n) < 0.3)) + 1e-300
        L[np.diag_indices(n)] = d
        ref, _ = dtrcon(L, "1", "L")
        worst = max(worst, abs(fused.trcon(L) - ref) / max(ref, 1e-300))
    assert worst < 1e-10


@needs_compiled
def test_closed_loop_runs_agree_on_both_paths():
    """A closed-loop run (the scenario's driver driving, every controller evaluated) follows the
    same trajectory on the compiled and the pure-Python path: measured 3e-14 in (q, v) after 3 s
    of space_arm_reach; asserted 1e-9 after 0.5 s."""
    from wbc.bench.states import _CaptureRecorder
    from wbc.sim.run import prepare, simulate
    from wbc.sim.scenario import load_scenario

    sc = load_scenario("space_arm_reach").with_duration(0.5)
    runs = []
    for pure in (False, True):
        setup = prepare(sc, seed=0)
        cap = _CaptureRecorder()
        with setup.robot.pure_python(pure):
            simulate(setup, sc.driver, recorder=cap, run_name=sc.driver)
        runs.append(np.hstack([np.array(cap.q), np.array(cap.v)]))
    assert runs[0].shape == runs[1].shape and runs[0].shape[0] == 500
    assert np.abs(runs[0] - runs[1]).max() < 1e-9


@needs_compiled
def test_dexpinv_compiled_is_the_python_one_to_the_bit():
    """The plant's RK4 (wbc.sim.plant) takes the compiled dexpinv: the same operations in the same
    order as the Python one, so the same bits, on one and two free-flyer blocks at any scale."""
    from wbc.sim import plant as plant_module

    class Lie:
        _lie = [0, 9]

    rng = np.random.default_rng(3)
    saved = plant_module._DEXPINV
    try:
        for _ in range(500):
            theta = rng.normal(size=21) * 10.0 ** rng.integers(-9, 3)
            xi = rng.normal(size=21) * 10.0 ** rng.integers(-3, 4)
            compiled = fused.dexpinv(theta, xi, Lie._lie)
            plant_module._DEXPINV = None
            python = plant_module.Plant._dexpinv(Lie(), theta, xi)
            plant_module._DEXPINV = saved
            assert np.array_equal(compiled, python)
            assert compiled is not xi and np.array_equal(compiled[6:9], xi[6:9])
    finally:
        plant_module._DEXPINV = saved
    with pytest.raises(ValueError):
        fused.dexpinv(np.zeros(5), np.zeros(5), [0])
    with pytest.raises(ValueError):
        fused.dexpinv(np.zeros(6), np.zeros(7), [0])


@needs_compiled
def test_rk4_step_compiled_is_the_python_one_to_the_bit():
    """The free-flyer RK4 step with its stages and sums in compiled code (wbc._fused.rk4_stage,
    rk4_combine) gives the same bits as the NumPy expressions, on random free-flyer robots."""
    from wbc.sim import plant as plant_module

    saved = (plant_module._DEXPINV, plant_module._RK4_STAGE, plant_module._RK4_COMBINE)
    assert saved[1] is not None and saved[2] is not None
    rng = np.random.default_rng(5)
    try:
        for seed in range(4):
            robot, _ = random_robot(seed, root="free_flyer", n_joints=5)
            plant = plant_module.Plant(robot, 1e-3, "rk4")
            assert plant._lie  # the free-flyer path
            for _ in range(5):
                q = robot.random_configuration(rng)
                v = rng.normal(size=robot.nv)
                tau = np.zeros(robot.nv)
                tau[robot.actuated_dofs] = rng.normal(size=robot.num_actuated)
                plant_module._DEXPINV, plant_module._RK4_STAGE, plant_module._RK4_COMBINE = saved
                compiled = plant.step(q, v, tau)
                plant_module._DEXPINV = plant_module._RK4_STAGE = plant_module._RK4_COMBINE = None
                python = plant.step(q, v, tau)
                assert np.array_equal(compiled[0], python[0]) and np.array_equal(compiled[1], python[1])
    finally:
        plant_module._DEXPINV, plant_module._RK4_STAGE, plant_module._RK4_COMBINE = saved
    with pytest.raises(ValueError):
        fused.rk4_combine(*([np.zeros(3)] * 7), np.zeros(4), 1.0)
