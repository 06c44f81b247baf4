"""Reliability: properties over random robots, bad input on the command line,
numerical faults, a full disk, determinism of the numeric records.

Property tests count the examples they ran and print the counts (``pytest -s`` shows them); the
numbers are in docs/reliability.md. Already covered elsewhere and not repeated here: SIGINT and
SIGKILL of a real run, an output path under a file, same-seed determinism of ``wbc run``
(tests/test_data_safety.py); truncated and bit-flipped files at the reader level
(tests/test_recording.py); fuzzing of ``wbc inspect`` (tests/test_fuzz_recordings.py).
"""

from __future__ import annotations

import collections
import math
import os
import re
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import wbc
from wbc.cli.app import main
from wbc.control.controllers import make_controller
from wbc.control.qp import QPController
from wbc.control.solution import SOLVED, STATUSES
from wbc.dynamics.terms import compute_terms
from wbc.exceptions import (
    InvalidInputError,
    ModelError,
    ModelWarning,
    RankDeficientError,
    UndefinedMappingError,
    WbcError,
)
from wbc.logs.reader import read_recording
from wbc.model.random_robots import random_robot
from wbc.util.outputs import partial_path

ROOT = Path(__file__).resolve().parent.parent
ROBOTS = ROOT / "wbc" / "data" / "robots"
ROOTS = ("free_flyer", "prismatic", "planar", "fixed")
CONTROLLERS = ("generalized_transpose", "ideal", "qp")


def _report(name: str, counts: collections.Counter) -> None:
    print(f"\n[reliability] {name}: " + ", ".join(f"{k}={v}" for k, v in sorted(counts.items())))


def _check_error(exc: WbcError, robot: wbc.Robot | None = None) -> str:
    """A project error: one line that says what was wrong."""
    msg = str(exc)
    assert msg and "\n" not in msg, repr(msg)
    if isinstance(exc, RankDeficientError):
        assert "rank" in msg and "condition number" in msg
        if msg.startswith("J A⁻¹ Jᵀ"):
            # known bug in wbc/terms.py (TaskTerms.task_inertia): an ill-conditioned but
            # full-rank J A⁻¹ Jᵀ reports "rank m < task dimension m"
            # (tests/test_reliability_pending.py); its condition number is right
            assert exc.rank <= exc.required and exc.condition_number > 1e6
        else:
            assert exc.rank < exc.required
        return "rank_deficient"
    if isinstance(exc, UndefinedMappingError):
        assert robot is not None and any(repr(j) in msg for j in robot.passive_joints), msg
        return "undefined_mapping"
    return type(exc).__name__


# ------------------------------------------------------------------ random robots and states
@st.composite
def robots(draw, *, tiny_masses: bool = True):
    """A random robot: root, tree, passive mid-chain joints, mass ratio up to 1e6, and sometimes
    one body scaled to a near-zero mass (1e-6 .. 1e-12 of its own)."""
    root = draw(st.sampled_from(ROOTS))
    n = draw(st.integers(1, 8))
    passive_mid = draw(st.integers(0, min(2, n - 1)))
    ratio = draw(st.sampled_from([1.0, 100.0, 1e6]))
    seed = draw(st.integers(0, 2**31 - 1))
    robot, _ = random_robot(seed, root=root, n_joints=n, passive_mid=passive_mid, mass_ratio=ratio)
    if tiny_masses and draw(st.integers(0, 3)) == 0:
        model = pin.Model(robot.model)
        j = draw(st.integers(1, model.njoints - 1))
        s = 10.0 ** -draw(st.integers(6, 12))
        inertia = model.inertias[j]
        model.inertias[j] = pin.Inertia(inertia.mass * s, inertia.lever, inertia.inertia * s)
        try:
            robot = wbc.Robot.from_model(
                model, unactuated=robot.passive_joints, torque_limits=robot.torque_limits
            )
            robot.name += f"_tiny{s:.0e}"
        except ModelError as exc:  # a singular inertia is refused with the joint named
            _check_error(exc)
            assert repr(model.names[j]) in str(exc) or "joint" in str(exc)
            return None
    return robot


AXES = st.sampled_from(["linear", "angular", "full", (0,), (2,), (0, 1), (3, 5), (0, 4, 5)])


def configuration(robot: wbc.Robot, kind: str, rng: np.random.Generator) -> np.ndarray:
    """random; neutral (often a singular stretched chain); neutral ± 1e-3 .. 1e-9."""
    if kind == "random":
        return robot.random_configuration(rng)
    q = robot.neutral()
    if kind == "neutral":
        return q
    dq = np.zeros(robot.nv)
    dq[robot.actuated_dofs] = rng.normal(size=robot.num_actuated) * 10.0 ** -rng.integers(3, 10)
    return pin.integrate(robot.model, q, dq)


def vector(rng: np.random.Generator, n: int, exponent: float) -> np.ndarray:
    """A random direction times 10**exponent (zero for exponent None)."""
    x = rng.normal(size=n)
    return x / max(np.linalg.norm(x), 1e-300) * 10.0**exponent


STATE = dict(
    kind=st.sampled_from(["random", "random", "neutral", "near"]),
    state_seed=st.integers(0, 2**31 - 1),
    f_exp=st.floats(-12, 12),
)


# ------------------------------------------------------------------ properties: mappings
@pytest.mark.slow
def test_mappings_are_finite_or_raise_project_errors():
    """Every mapping, on random robots / configurations / forces: a finite result, or a project
    error (one line, naming the rank and condition number or the offending joints)."""
    counts: collections.Counter = collections.Counter()

    @settings(max_examples=400)
    @given(
        robot=robots(),
        axes=AXES,
        tau0_exp=st.one_of(st.none(), st.floats(-6, 6)),
        damping=st.sampled_from([1e-6, 1e-3, 0.1]),
        **STATE,
    )
    def prop(robot, axes, tau0_exp, damping, kind, state_seed, f_exp):
        if robot is None:
            counts["refused_singular_model"] += 1
            return
        counts["examples"] += 1
        counts["near_zero_mass_robots"] += "_tiny" in robot.name
        counts["mass_ratio_1e6_robots"] += robot.mass > 1e6
        task = wbc.Task("ee", axes)
        rng = np.random.default_rng(state_seed)
        q = configuration(robot, kind, rng)
        force = vector(rng, task.dim, f_exp)
        tau0 = None if tau0_exp is None else vector(rng, robot.num_actuated, tau0_exp)
        calls = {
            "generalized_jacobian": lambda: wbc.generalized_jacobian(robot, q, task),
            "generalized_transpose": lambda: wbc.generalized_transpose_torques(robot, q, task, force),
            "ideal": lambda: wbc.ideal_torques(robot, q, task, force, tau0),
            "ideal_damped": lambda: wbc.ideal_torques(robot, q, task, force, tau0, damping=damping),
            "achieved_force": lambda: wbc.achieved_force(
                robot, q, task, vector(rng, robot.num_actuated, f_exp)
            ),
        }
        for name, call in calls.items():
            try:
                out = call()
            except WbcError as exc:
                counts[f"{name}:{_check_error(exc, robot)}"] += 1
                continue
            assert np.all(np.isfinite(out)), (name, out)
            counts[f"{name}:finite"] += 1
        # the damped variant exists wherever the terms do (it is the controllers' fallback)
        assert (
            counts["ideal_damped:finite"]
            + counts["ideal_damped:rank_deficient"]
            + counts["ideal_damped:ModelError"]
            == counts["examples"]
        )

    prop()
    _report("mappings", counts)
    assert counts["examples"] >= 350
    assert counts["ideal:rank_deficient"] > 0 and counts["ideal:finite"] > 50


# ------------------------------------------------------------------ properties: controllers
LIMIT_VALUES = st.sampled_from([0.0, 1e-6, 1.0, 100.0, 1e4, math.inf])


@pytest.mark.slow
def test_controllers_are_finite_and_the_qp_never_exceeds_a_limit():
    """The three controllers with random limits (zero on some joints, asymmetric, infinite):
    finite commands, applied torques within the limits, the QP's own torques within the limits,
    and a fallback always says why."""
    counts: collections.Counter = collections.Counter()

    @settings(max_examples=300)
    @given(
        robot=robots(),
        axes=AXES,
        v_exp=st.one_of(st.none(), st.floats(-3, 2)),
        null_damping=st.sampled_from([0.0, 5.0]),
        limits=st.data(),
        **STATE,
    )
    def prop(robot, axes, v_exp, null_damping, limits, kind, state_seed, f_exp):
        if robot is None:
            return
        counts["examples"] += 1
        counts["near_zero_mass_robots"] += "_tiny" in robot.name
        k = robot.num_actuated
        upper = np.array(limits.draw(st.lists(LIMIT_VALUES, min_size=k, max_size=k)))
        lower = -upper
        if limits.draw(st.booleans()):  # asymmetric: lower in [-upper, 0]
            frac = np.array(limits.draw(st.lists(st.floats(0, 1), min_size=k, max_size=k)))
            with np.errstate(invalid="ignore"):
                lower = np.where(frac > 0, -upper * frac, 0.0)
        counts["zero_limit_joints"] += int((upper == 0).sum())
        robot.set_torque_limits((lower, upper))
        task = wbc.Task("ee", axes)
        rng = np.random.default_rng(state_seed)
        q = configuration(robot, kind, rng)
        v = np.zeros(robot.nv) if v_exp is None else vector(rng, robot.nv, v_exp)
        force = vector(rng, task.dim, min(f_exp, 8.0))
        terms = compute_terms(robot, q, task, v)
        for name in CONTROLLERS:
            try:
                ctrl = make_controller(name, robot, task, null_damping)
                cmd = ctrl.command(terms, v, force)
            except WbcError as exc:
                counts[f"{name}:{_check_error(exc, robot)}"] += 1
                continue
            for arr in (cmd.tau_applied, cmd.force):
                assert np.all(np.isfinite(arr)), (name, cmd)
            assert np.all(cmd.tau_applied <= upper) and np.all(cmd.tau_applied >= lower)
            if name == "qp":
                assert np.all(np.isfinite(cmd.tau))
                assert np.all(cmd.tau <= upper) and np.all(cmd.tau >= lower), (cmd.tau, lower, upper)
                assert cmd.status in STATUSES
                assert cmd.fallback == (cmd.status != SOLVED) or not cmd.fallback
            else:
                assert np.all(~np.isnan(cmd.tau))  # inf torques only where the limit is inf
            counts[
                f"{name}:{cmd.status.split(':')[0]}{':damped' if cmd.damped else ''}"
                f"{':fallback' if cmd.fallback else ''}"
            ] += 1
        # the QP alone (its own terms; never raises for a rank-deficient state)
        sol = QPController(robot, task).solve(q, v, force)
        assert np.all(np.isfinite(sol.tau))
        assert np.all(sol.tau <= upper) and np.all(sol.tau >= lower)
        assert sol.status in STATUSES
        if sol.fallback or sol.status != SOLVED:
            assert sol.fallback and sol.message, sol
        counts[f"QPController.solve:{sol.status}{':damped' if sol.damped else ''}"] += 1

    prop()
    _report("controllers", counts)
    assert counts["examples"] >= 280
    assert counts["zero_limit_joints"] > 50
    assert counts["qp:solved"] + counts["qp:solved:damped"] > 50


# ------------------------------------------------------------------ properties: bad arguments
GARBAGE = st.one_of(
    st.just(None),
    st.just("1.0"),
    st.just(b"\x00"),
    st.just({"x": 1}),
    st.just(object()),
    st.just([[1.0, 2.0]]),
    st.just(10**400),
    st.just([10**400]),
    st.just([1j]),
    st.just(float("nan")),
    st.just([float("inf")]),
    st.just(()),
    st.just(np.zeros((2, 2))),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=9),
    st.text(max_size=8),
)


def test_bad_arguments_raise_project_errors_naming_them():
    """Garbage for one argument of a mapping, of the QP or of the model: a project error whose
    message names the argument (never a TypeError, AttributeError, OverflowError, ...)."""
    counts: collections.Counter = collections.Counter()
    arm = wbc.Robot.from_urdf(ROBOTS / "space_arm.urdf", free_flyer=True, gravity=False)
    task = wbc.Task("ee")
    q0 = arm.neutral()
    q0[7:] = 0.4
    force = np.array([1.0, 2.0, 3.0])
    qp = QPController(arm, task)

    cases = {
        "q": (lambda x: wbc.ideal_torques(arm, x, task, force), "q (configuration)"),
        "force": (lambda x: wbc.ideal_torques(arm, q0, task, x), "force"),
        "force_gt": (lambda x: wbc.generalized_transpose_torques(arm, q0, task, x), "force"),
        "tau0": (lambda x: wbc.ideal_torques(arm, q0, task, force, x), "tau0"),
        "tau": (lambda x: wbc.achieved_force(arm, q0, task, x), "tau"),
        "damping": (lambda x: wbc.ideal_torques(arm, q0, task, force, damping=x), "damping"),
        "rcond": (lambda x: wbc.ideal_torques(arm, q0, task, force, rcond=x), "rcond"),
        "axes": (lambda x: wbc.Task("ee", x), "task axes"),
        "frame": (
            lambda x: wbc.ideal_torques(arm, q0, wbc.Task(str(x) + "_", "linear"), force),
            "unknown frame",
        ),
        "torque_limits": (lambda x: arm.set_torque_limits(x), "torque limits"),
        "qp_limits": (lambda x: QPController(arm, task, torque_limits=x), "torque limits"),
        "unactuated": (
            lambda x: wbc.Robot.from_urdf(ROBOTS / "two_mass.urdf", unactuated=x),
            ("unactuated", "unknown joint"),
        ),
        "qp_force": (lambda x: qp.solve(q0, None, x), "force_desired"),
        "qp_tau0": (lambda x: qp.solve(q0, None, force, x), "tau0"),
        "random_robot": (lambda x: random_robot(0, n_joints=x), "n_joints"),
    }

    # derandomized: the same draws on every run, so the counts below cannot vary from run to run
    @settings(max_examples=500, derandomize=True, database=None)
    @given(which=st.sampled_from(sorted(cases)), value=GARBAGE)
    def prop(which, value):
        call, needles = cases[which]
        needles = (needles,) if isinstance(needles, str) else needles
        counts["examples"] += 1  # values beyond float range included: the QP handles them too
        try:
            out = call(value)
        except WbcError as exc:
            assert any(n in str(exc) for n in needles), (which, value, str(exc))
            assert "\n" not in str(exc)
            counts[f"{which}:raised"] += 1
            return
        if isinstance(out, wbc.Solution) and (out.fallback or out.status != SOLVED):
            # non-finite entries are a run-time fault: a fallback that names the argument
            assert out.fallback and out.message, out
            if out.status == "invalid_input":
                assert needles[0] in out.message, out
            assert np.all(np.isfinite(out.tau))
            counts[f"{which}:fallback"] += 1
        else:
            counts[f"{which}:accepted"] += 1  # a valid value drawn by chance (e.g. a limit list)

    prop()
    arm.set_torque_limits(np.full(arm.num_actuated, 100.0))
    _report("bad arguments", counts)
    assert counts["examples"] >= 450
    assert sum(v for k, v in counts.items() if k.endswith(":raised")) >= 350


def test_non_finite_state_in_the_qp_is_a_fallback_naming_the_argument():
    arm = wbc.Robot.from_urdf(ROBOTS / "space_arm.urdf", free_flyer=True, gravity=False)
    qp = QPController(arm, wbc.Task("ee"))
    q = arm.neutral()
    q[8] = np.nan
    sol = qp.solve(q, None, [1.0, 0.0, 0.0])
    assert sol.fallback and sol.status == "invalid_input" and "q is not finite at indices [8]" in sol.message
    assert np.all(sol.tau == 0)


def test_huge_but_finite_forces_are_mapped_or_refused_never_inf():
    robot = wbc.Robot.from_urdf(ROBOTS / "two_mass.urdf", unactuated=("q1",), gravity=False)
    task = wbc.Task("ee", (0,))
    q = robot.neutral()
    # F = 1.7e308: Λ⁻¹ F overflows inside the computation; the mapping is linear, so it is
    # solved at unit scale instead (was: [inf])
    np.testing.assert_allclose(wbc.ideal_torques(robot, q, task, [1.7e308]), [1.7e308])
    np.testing.assert_allclose(wbc.ideal_torques(robot, q, task, [1.0], tau0=[1.7e308]), [1.0])
    arm = wbc.Robot.from_urdf(ROBOTS / "space_arm.urdf", free_flyer=True, gravity=False)
    qa = arm.neutral()
    qa[7:] = 0.5
    with pytest.raises(InvalidInputError, match=r"overflow float64 \(max \|force\| = 1\.7e\+308"):
        wbc.ideal_torques(arm, qa, wbc.Task("ee", "full"), [1.7e308] * 6)


# ------------------------------------------------------------------ the command line: bad input
def _two_mass(**edits: str) -> str:
    text = (ROBOTS / "two_mass.urdf").read_text()
    for old, new in edits.items():
        assert old in text, old
        text = text.replace(old, new)
    return text


Q2_LIMIT = '<limit lower="-0.45" upper="2" effort="100" velocity="5"/>'
M2_INERTIAL = '<mass value="1"/>\n      <inertia ixx="0.001"'
FORCE_TASK = '[task]\nframe = "ee"\naxes = [0]\n[target]\ntype = "force"\nforce = [1.0]\n'


def _urdf_scenario(urdf: str | None, extra: str = "") -> dict[str, str]:
    files = {"bad.toml": f'robot = "r.urdf"\npassive = ["q1"]\nduration = 0.01\n{extra}{FORCE_TASK}'}
    if urdf is not None:
        files["r.urdf"] = urdf
    return files


def _arm(body: str) -> dict[str, str]:
    return {"bad.toml": 'robot = "space_arm"\nduration = 0.01\n' + body}


BAD_INPUTS = {
    # robots
    "malformed_urdf": (
        _urdf_scenario((ROBOTS / "two_mass.urdf").read_text()[:2500]),
        [],
        ["cannot parse URDF", "r.urdf"],
    ),
    "missing_urdf": (_urdf_scenario(None), [], ["'r.urdf' is neither a shipped robot"]),
    "not_a_urdf": (_urdf_scenario("just some text"), [], ["not a URDF file"]),
    "joint_without_limit": (
        _urdf_scenario(_two_mass(**{Q2_LIMIT: ""})),
        [],
        ["cannot parse URDF", "[q2]", "without limits"],
    ),
    "limit_without_effort": (
        _urdf_scenario(_two_mass(**{Q2_LIMIT: Q2_LIMIT.replace('effort="100" ', "")})),
        [],
        ["[q2]", "effort"],
    ),
    "unparsable_mass": (
        _urdf_scenario(_two_mass(**{'<mass value="1"/>': '<mass value="1 kg"/>'})),
        [],
        ["mass [1 kg] is not a float", "[m2]"],
    ),
    "zero_mass": (
        _urdf_scenario(_two_mass(**{'<mass value="1"/>': '<mass value="0"/>'})),
        [],
        ["joint 'q2' moves no mass"],
    ),
    "negative_mass": (
        _urdf_scenario(_two_mass(**{'<mass value="1"/>': '<mass value="-1"/>'})),
        [],
        ["'q2'", "invalid mass -1.0 kg"],
    ),
    "negative_inertia": (
        _urdf_scenario(_two_mass(**{M2_INERTIAL: M2_INERTIAL.replace("0.001", "-0.5")})),
        [],
        ["'q2'", "rotational inertia"],
    ),
    "unknown_frame": (_arm('[task]\nframe = "tool0"\n'), [], ["unknown frame 'tool0'", "'ee'"]),
    "passive_unknown_joint": (_arm('passive = ["joint9"]\n'), [], ["unknown joint 'joint9'", "'joint7'"]),
    "passive_fixed_joint": (_arm('passive = ["ee_joint"]\n'), [], ["'ee_joint'", "fixed joint"]),
    "task_more_rows_than_actuators": (
        {"bad.toml": 'robot = "planar_space_robot"\nduration = 0.01\n[task]\naxes = "full"\n'},
        [],
        ["task has 6 rows but the robot has only 3 actuated joints"],
    ),
    # scenario files
    "typo_top_level_key": (_arm('controlers = ["qp"]\n'), [], ["bad.toml:3: controlers: unknown key"]),
    "typo_table": (_arm("[gain]\nkp = 1.0\n"), [], ["gain: unknown key", "gains"]),
    "negative_duration": (
        {"bad.toml": 'robot = "space_arm"\nduration = -2.0\n'},
        [],
        ["bad.toml:2: duration", "got -2.0"],
    ),
    "dt_zero": (_arm("dt = 0\n"), [], ["bad.toml:3: dt", "> 0", "got 0"]),
    "dt_negative": (_arm("dt = -0.001\n"), [], ["bad.toml:3: dt"]),
    "duration_nan": ({"bad.toml": 'robot = "space_arm"\nduration = nan\n'}, [], ["duration", "nan"]),
    "duration_as_text": (
        {"bad.toml": 'robot = "space_arm"\nduration = "5 s"\n'},
        [],
        ["duration: must be a float, got str '5 s'"],
    ),
    "too_many_steps": (
        {"bad.toml": 'robot = "space_arm"\ndt = 1e-9\nduration = 100.0\n'},
        [],
        ["bad.toml:3: duration", "1e+11 steps"],
    ),
    "duration_below_dt": (
        {"bad.toml": 'robot = "space_arm"\ndt = 0.01\nduration = 0.001\n'},
        [],
        ["at least one time step"],
    ),
    "cli_duration_inf": (_arm(""), ["--duration", "inf"], ["duration", "inf"]),
    "cli_duration_too_many_steps": (_arm(""), ["--duration", "999999"], ["steps"]),
    "gains_wrong_length": (_arm("[gains]\nkp = [1.0, 2.0]\n"), [], ["bad.toml:4: gains.kp", "3 numbers"]),
    "force_wrong_length": (
        _arm('[target]\ntype = "force"\nforce = [1.0]\n'),
        [],
        ["bad.toml:5: target.force", "must have 3 values"],
    ),
    "circle_zero_normal": (
        _arm('[target]\ntype = "circle"\nnormal = [0, 0, 0]\n'),
        [],
        ["target.normal", "zero vector"],
    ),
    "initial_joint_inf": (
        _arm("[initial]\njoints = { joint2 = inf }\n"),
        [],
        ["initial.joints", "'joint2'", "finite"],
    ),
    "initial_joint_unknown": (
        _arm("[initial]\njoints = { joint22 = 0.1 }\n"),
        [],
        ["unknown joint 'joint22'"],
    ),
    "initial_q_length": (_arm("[initial]\nq = [0.0, 0.0]\n"), [], ["q (configuration)", "(14,)"]),
    "torque_limits_count": (_arm("[limits]\ntorque = [1.0, 2.0]\n"), [], ["limits.torque", "7 actuated"]),
    "name_with_path": ({"bad.toml": 'name = "../../x"\nrobot = "space_arm"\n'}, [], ["name", "path"]),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_robots_and_scenarios_give_one_error_line_and_write_nothing(case, tmp_path, capfd):
    files, extra_args, needles = BAD_INPUTS[case]
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    out = tmp_path / "out" / "never.mcap"
    code = main(["run", str(tmp_path / "bad.toml"), "--out", str(out), "--quiet", *extra_args])
    captured = capfd.readouterr()  # file-descriptor level: native (urdfdom) output too
    assert code == 2, captured
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("wbc: error: "), captured.err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    assert captured.out == ""
    assert not out.exists() and not out.parent.exists()  # nothing written, not even the folder


def _cli(*args: str, cwd: Path | None = None, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "wbc", *args], capture_output=True, text=True, timeout=120, cwd=cwd, env=env
    )


@pytest.mark.slow
def test_bad_urdf_in_a_subprocess_one_line_and_debug_traceback(tmp_path):
    for name, text in _urdf_scenario(_two_mass(**{Q2_LIMIT: ""})).items():
        (tmp_path / name).write_text(text)
    res = _cli("run", "bad.toml", "--out", "x.mcap", cwd=tmp_path)
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("wbc: error: cannot parse URDF")
    assert "Traceback" not in res.stderr and not (tmp_path / "x.mcap").exists()
    res = _cli("--debug", "run", "bad.toml", "--out", "x.mcap", cwd=tmp_path)
    assert res.returncode != 0 and "Traceback" in res.stderr and "ModelError" in res.stderr


# ------------------------------------------------------------------ URDF without effort limits
CONTINUOUS_ARM = """<?xml version="1.0"?>
<robot name="planar_continuous">
  <link name="base"/>
  <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/></joint>
  <link name="l1"><inertial><origin xyz="0.25 0 0"/><mass value="2"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.5 0 0"/><axis xyz="0 0 1"/></joint>
  <link name="l2"><inertial><origin xyz="0.2 0 0"/><mass value="1"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.005"/></inertial></link>
  <joint name="ee_joint" type="fixed"><parent link="l2"/><child link="ee"/>
    <origin xyz="0.4 0 0"/></joint>
  <link name="ee"/>
</robot>
"""


def test_urdf_without_effort_limits_is_unlimited_with_a_warning(tmp_path):
    """Decision (docs/reliability.md): a joint without an effort limit (a continuous joint with
    no <limit>) is unlimited. The mappings need no limit and say nothing; the first use of the
    limits (a controller, the QP) issues one ModelWarning naming the joints; limits set before
    that (torque_limits=, set_torque_limits, a scenario's [limits] torque) silence it."""
    path = tmp_path / "arm.urdf"
    path.write_text(CONTINUOUS_ARM)
    task = wbc.Task("ee", (0, 1))
    q = np.array([np.cos(0.3), np.sin(0.3), np.cos(1.1), np.sin(1.1)])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        robot = wbc.Robot.from_urdf(path)
        tau = wbc.ideal_torques(robot, q, task, [3.0, -1.0])
        wbc.generalized_transpose_torques(robot, q, task, [3.0, -1.0])
    qp = QPController(robot, task)
    with pytest.warns(ModelWarning, match=r"\['j1', 'j2'\] have no effort limit.*<limit effort="):
        sol = qp.solve(q, None, [3.0, -1.0])
    assert sol.success and np.allclose(sol.tau, tau)
    assert np.all(np.isinf(robot.torque_upper)) and np.all(np.isinf(robot.torque_lower))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        qp.solve(q, None, [3.0, -1.0])  # once only
        limited = wbc.Robot.from_urdf(path, torque_limits=[5.0, 2.0])
        assert np.all(QPController(limited, task).solve(q, None, [3e3, 0]).tau <= [5.0, 2.0])
        later = wbc.Robot.from_urdf(path)
        later.set_torque_limits([5.0, 2.0])
        make_controller("ideal", later, task)


@pytest.mark.slow
def test_run_without_effort_limits_warns_and_limits_from_the_scenario_silence_it(tmp_path):
    (tmp_path / "arm.urdf").write_text(CONTINUOUS_ARM)
    base = (
        'robot = "arm.urdf"\nduration = 0.02\n[initial]\nq = [0.8, 0.6, 0.6, 0.8]\n'
        '[task]\nframe = "ee"\naxes = [0, 1]\n'
        '[target]\ntype = "point"\noffset = [0.1, 0.1, 0.0]\n'
    )
    (tmp_path / "a.toml").write_text(base)
    res = _cli("run", "a.toml", "--out", "a.mcap", "--quiet", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "ModelWarning" in res.stderr and "['j1', 'j2'] have no effort limit" in res.stderr
    run = read_recording(tmp_path / "a.mcap").runs["ideal"]
    assert np.all(np.isinf(run.controllers["qp"]["tau_upper"]))
    for data in run.controllers.values():
        assert np.all(np.isfinite(data["tau"])) and np.all(np.isfinite(data["force"]))
    (tmp_path / "b.toml").write_text(base + "[limits]\ntorque = [20.0, 10.0]\n")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["run", str(tmp_path / "b.toml"), "--out", str(tmp_path / "b.mcap"), "--quiet"]) == 0
    assert not [w for w in caught if issubclass(w.category, ModelWarning)]
    qp = read_recording(tmp_path / "b.mcap").runs["ideal"].controllers["qp"]
    assert np.all(qp["tau_upper"] == [20.0, 10.0])


# ------------------------------------------------------------------ numerical faults, closed loop
def _run(tmp_path: Path, toml: str, *files: tuple[str, str], args=()) -> wbc.logs.reader.Recording:
    for name, text in files:
        (tmp_path / name).write_text(text)
    (tmp_path / "s.toml").write_text(toml)
    out = tmp_path / "s.mcap"
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(out), "--quiet", *args]) == 0
    rec = read_recording(out)
    assert rec.complete
    return rec


def _assert_finite_records(run) -> None:
    for name, data in run.controllers.items():
        for key in ("tau", "force", "force_desired", "tau_lower", "tau_upper"):
            assert not np.any(np.isnan(data[key])), (name, key)
        assert np.all(np.isfinite(data["tau"])) and np.all(np.isfinite(data["force"])), name
        assert np.all(data["tau"] <= data["tau_upper"]) and np.all(data["tau"] >= data["tau_lower"])
    for key, value in run.plant.items():
        assert np.all(np.isfinite(value)), key


def test_singular_configuration_is_damped_and_flagged_in_solution_and_recording(tmp_path, capsys):
    """space_arm at q = neutral: the arm is stretched, X = J̄ᵀSᵀ has rank 1 < 3."""
    arm = wbc.Robot.from_urdf(ROBOTS / "space_arm.urdf", free_flyer=True, gravity=False)
    task = wbc.Task("ee")
    with pytest.raises(RankDeficientError, match="rank 1 < task dimension 3"):
        wbc.ideal_torques(arm, arm.neutral(), task, [10.0, 0, 0])
    sol = QPController(arm, task).solve(arm.neutral(), None, [10.0, 0, 0])
    assert sol.damped and np.all(np.isfinite(sol.tau)) and "rank 1 < 3" in sol.message
    rec = _run(
        tmp_path,
        'robot = "space_arm"\nduration = 0.05\n[target]\noffset = [0.2, 0, -0.2]\n'
        "[gains]\nkp = 100.0\nkd = 20.0\n",
    )
    run = rec.runs["ideal"]
    _assert_finite_records(run)
    ideal, qp = run.controllers["ideal"], run.controllers["qp"]
    assert ideal["damped"][0] and ideal["status"][0] == "damped: rank 1 < 3"
    assert qp["damped"][0]
    assert int(run.summary["damped_steps"]) >= 1


@pytest.mark.parametrize("delta", [1e-3, 1e-6, 1e-9, 1e-12])
def test_near_singular_configurations_stay_finite(delta):
    arm = wbc.Robot.from_urdf(ROBOTS / "space_arm.urdf", free_flyer=True, gravity=False)
    task = wbc.Task("ee")
    q = arm.neutral()
    q[7 + 1] = delta  # joint2 barely bent
    v = np.zeros(arm.nv)
    terms = compute_terms(arm, q, task, v)
    force = np.array([50.0, -20.0, 30.0])
    for name in CONTROLLERS:
        cmd = make_controller(name, arm, task, 5.0).command(terms, v, force)
        assert np.all(np.isfinite(cmd.tau_applied)) and np.all(np.isfinite(cmd.force)), name
        assert np.all(np.abs(cmd.tau_applied) <= arm.torque_upper)
    if terms.condition_number() > 1e7:  # beyond the rank threshold: damped, and flagged
        assert make_controller("ideal", arm, task).command(terms, v, force).damped


def _scaled_link(text: str, link: str, factor: float) -> str:
    """The URDF with ``link``'s mass and inertia multiplied by ``factor``."""
    start = text.index(f'<link name="{link}">')
    end = text.index("</link>", start)
    body = text[start:end]

    def scale(m):
        return f'{m.group(1)}="{float(m.group(2)) * factor!r}"'

    body = re.sub(r'(value|ixx|iyy|izz|ixy|ixz|iyz)="([-0-9.e+]+)"', scale, body)
    return text[:start] + body + text[end:]


@pytest.mark.parametrize(
    "what, link, factor",
    [
        ("near-zero wrist mass (5e-9 kg)", "link7", 1e-9),
        ("mass ratio 1e6 (satellite 5e6 kg, wrist 5 kg)", "base_link", 1e4),
    ],
)
def test_extreme_masses_run_without_nan(tmp_path, what, link, factor):
    urdf = _scaled_link((ROBOTS / "space_arm.urdf").read_text(), link, factor)
    toml = (
        'robot = "arm.urdf"\nfree_flyer = true\nduration = 0.05\nnull_damping = 5.0\n'
        "[initial]\njoints = { joint2 = 0.6, joint4 = 1.3, joint6 = 0.7 }\n"
        '[task]\nframe = "ee"\n[target]\noffset = [0.1, -0.1, 0.0]\n[gains]\nkp = 400.0\n'
        "kd = 150.0\n"
    )
    rec = _run(tmp_path, toml, ("arm.urdf", urdf))
    run = rec.runs["ideal"]
    _assert_finite_records(run)
    qp = run.controllers["qp"]
    assert all(s in STATUSES for s in qp["status"])
    assert np.all(qp["fallback"] == [s != SOLVED for s in qp["status"]])


def test_zero_torque_limits_on_some_joints(tmp_path):
    toml = (
        (ROOT / "wbc" / "data" / "scenarios" / "space_arm_reach.toml")
        .read_text()
        .replace("duration = 8.0", "duration = 0.05")
    )
    toml += "\n[limits]\ntorque = [0.0, 150.0, 0.0, 80.0, 0.0, 20.0, 0.0]\n"
    rec = _run(
        tmp_path,
        toml.replace('name = "space_arm_reach"', 'name = "zero_limits"'),
        args=("--controller", "qp"),
    )
    run = rec.runs["qp"]
    _assert_finite_records(run)
    zero = [0, 2, 4, 6]
    for data in run.controllers.values():
        np.testing.assert_array_equal(data["tau"][:, zero], 0.0)  # applied: exactly zero
    qp = run.controllers["qp"]
    assert np.all(qp["fallback"] == [s != SOLVED for s in qp["status"]])
    assert any(set(zero) <= set(hit) for hit in run.controllers["ideal"]["limits_hit"])


# ------------------------------------------------------------------ a full disk
@pytest.mark.slow
def test_disk_filling_mid_run_stops_with_one_line_and_a_readable_file(tiny_fs):
    (tiny_fs / "filler").write_bytes(b"\0" * 48 * 1024)  # 16 KiB left: the run starts, then fills
    out = tiny_fs / "run.mcap"
    # the up-front free-space check would refuse this run (tests/test_reliability_regressions.py);
    # switch it off to exercise a disk that fills during the run
    res = _cli(
        "run",
        "two_mass_force",
        "--duration",
        "3",
        "--out",
        str(out),
        "--quiet",
        env={**os.environ, "WBC_SPACE_CHECK": "0"},
    )
    assert res.returncode == 2, res.stderr
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "No space left on device" in lines[0] and str(out) in lines[0], res.stderr
    assert "Traceback" not in res.stderr
    res = _cli("inspect", str(partial_path(out)))  # the data of the stopped run
    assert res.returncode == 0 and "RECOVERED" in res.stdout, res.stderr


def test_read_only_output_fails_before_the_run(readonly_tmpfs):
    res = _cli("run", "space_arm_reach", "--out", str(readonly_tmpfs / "x.mcap"), "--quiet")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.startswith("wbc: error: cannot write the recording to") and "not writable" in res.stderr


@pytest.mark.slow
def test_sigkilled_run_is_replayed_up_to_its_last_complete_chunk(tmp_path, capsys):
    """A real `wbc run` killed with SIGKILL: `wbc inspect` reports it recovered and `wbc replay`
    converts the steps of its complete chunks (tests/test_data_safety.py checks the reader and
    inspect on such a file; this adds replay)."""
    out = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "wbc",
            "run",
            "two_mass_force",
            "--duration",
            "600",
            "--out",
            str(out),
            "--quiet",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    out = partial_path(out)  # where a run's data grows until it is complete
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists() and out.stat().st_size > 150_000:  # a few data chunks
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()[1]
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.communicate()
    assert main(["inspect", str(out)]) == 0
    assert "RECOVERED" in capsys.readouterr().out
    rec = read_recording(out)
    n = rec.runs["ideal"].n_steps
    assert not rec.complete and n > 100
    rrd = tmp_path / "killed.rrd"
    assert main(["replay", str(out), "--save", str(rrd)]) == 0
    text = capsys.readouterr().out
    assert rrd.stat().st_size > 0 and f"ideal {n}" in text, text


# ------------------------------------------------------------------ determinism, byte level
def _payloads(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    from mcap.reader import make_reader

    out: dict[str, list[tuple[int, bytes]]] = collections.defaultdict(list)
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out[channel.topic].append((message.log_time, bytes(message.data)))
    return out


def _without_solve_time(data: bytes) -> bytes:
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    from wbc.logs import schema as records_schema

    fds = descriptor_pb2.FileDescriptorSet.FromString(records_schema.FILE_DESCRIPTOR_SET)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(records_schema.CONTROLLER_STEP))
    msg = cls.FromString(data)
    msg.ClearField("solve_time_s")
    return msg.SerializeToString(deterministic=True)


def test_compare_is_byte_identical_for_the_same_seed_and_differs_for_another(tmp_path):
    """Every message payload of a `wbc compare` (three runs, perturbed initial state) is byte for
    byte the same for the same seed, except the wall-clock solve time of each controller step."""
    toml = (ROOT / "wbc" / "data" / "scenarios" / "planar_space_robot_reach.toml").read_text()
    toml = toml.replace("duration = 6.0", "duration = 0.1").replace(
        "[initial]\n", "[initial]\nperturbation = 0.05\n"
    )
    (tmp_path / "p.toml").write_text(toml)
    paths = []
    for i, seed in enumerate(("3", "3", "4")):
        paths.append(tmp_path / f"c{i}.mcap")
        assert (
            main(["compare", str(tmp_path / "p.toml"), "--seed", seed, "--out", str(paths[-1]), "--quiet"])
            == 0
        )
    a, b, c = (_payloads(p) for p in paths)
    assert sorted(a) == sorted(b) and len(a) == 1 + 3 * 6  # URDF + 3 runs x (tf, js, plant, 3 ctrl)
    for topic in a:
        assert [t for t, _ in a[topic]] == [t for t, _ in b[topic]], topic
        if "/controllers/" in topic:
            assert [_without_solve_time(d) for _, d in a[topic]] == [
                _without_solve_time(d) for _, d in b[topic]
            ], topic
        else:
            assert [d for _, d in a[topic]] == [d for _, d in b[topic]], topic
    assert a["/ideal/plant"] != c["/ideal/plant"]  # the seed does reach the initial state
