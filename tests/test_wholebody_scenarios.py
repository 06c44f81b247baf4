"""Scenarios of the whole-body controller: parsing of [[tasks]] / [wholebody] / joint_limits, and
the shipped closed-loop scenarios checked from their recordings."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

import wbc
from wbc.exceptions import ScenarioError
from wbc.logs.reader import read_recording
from wbc.sim.plant import build_robot
from wbc.sim.run import prepare, simulate
from wbc.sim.scenario import load_scenario, parse_scenario

BASE = """
name = "t"
robot = "fixed_arm"
controllers = ["ideal", "wholebody"]
[task]
frame = "ee"
"""
TOP = 'controllers = ["ideal", "wholebody"]\n'  # top-level keys go before the first table


def test_tasks_are_parsed_into_levels():
    sc = parse_scenario(
        BASE.replace(TOP, TOP + "joint_limits = true\n")
        + """
[wholebody]
compensate = true
torque_rate = 500.0
[[tasks]]
type = "posture"
level = 3
kp = 20.0
[[tasks]]
type = "force"
frame = "link3"
force = [0.0, 0.0, 5.0]
"""
    )
    spec = sc.wholebody
    assert spec.joint_limits and spec.settings.compensate and spec.settings.torque_rate == 500.0
    assert [t.type for t in spec.tasks] == ["posture", "force"]
    assert spec.tasks[0].level == 3 and spec.tasks[1].level == 2
    setup = prepare(sc)
    from wbc.sim.wholebody_spec import build_wholebody

    adapter = build_wholebody(setup.robot, sc, setup.task, setup.robot.neutral())
    names = [[t.name for t in lv] for lv in adapter.controller.levels]
    assert names == [["main"], ["force:link3"], ["posture"]]
    kinds = sorted(type(c).__name__ for c in adapter.controller.constraints)
    assert kinds == ["JointLimits", "TorqueLimits", "TorqueRateLimit"]


@pytest.mark.parametrize(
    "extra,key,match",
    [
        ('[[tasks]]\ntype = "hover"\n', "tasks[0].type", "must be one of"),
        ('[[tasks]]\ntype = "force"\nframe = "ee"\n', "tasks[0].force", "either force"),
        ('[[tasks]]\ntype = "force"\nframe = "ee"\nforce = [1.0]\n', "tasks[0].force", "3 values"),
        ('[[tasks]]\ntype = "com"\nframe = "ee"\n', "tasks[0].frame", "no frame"),
        ('[[tasks]]\ntype = "posture"\nlevel = 0\n', "tasks[0].level", "1..100"),
        ('[[tasks]]\ntype = "posture"\nstiffness = 3.0\n', "tasks[0].stiffness", "unknown key"),
        ("[wholebody]\nbraking = -1.0\n", "wholebody.braking", "> 0"),
    ],
)
def test_bad_task_entries_name_the_key_and_line(extra, key, match):
    with pytest.raises(ScenarioError, match=match) as info:
        parse_scenario(BASE + extra)
    assert info.value.key == key
    assert info.value.line is not None


@pytest.mark.parametrize(
    "array,entry,key,line,words",
    [
        (
            "tasks",
            'type = "posture"\nweight = "heavy"\n',
            "tasks[1].weight",
            12,
            ["must be a number", "'heavy'"],
        ),
        ("tasks", 'type = "force"\naxes = 3\n', "tasks[1].axes", 12, ["must be a string or array"]),
        (
            "tasks",
            'type = "posture"\nstiffness = 3.0\n',
            "tasks[1].stiffness",
            12,
            ["valid keys of [[tasks]]"],
        ),
        (
            "contacts",
            'frame = "link3"\nfriction = "high"\n',
            "contacts[1].friction",
            12,
            ["must be a number"],
        ),
        ("contacts", 'frame = "link3"\nsize = 3.0\n', "contacts[1].size", 12, ["valid keys of [[contacts]]"]),
    ],
)
def test_arrays_of_tables_are_checked_alike(array, entry, key, line, words):
    """[[tasks]] and [[contacts]] are parsed by the one checker of arrays of tables: the same
    messages, the dotted key with the entry's index, and the line of the key in its own entry (the
    second one here, line 12), not of the same key in the first."""
    first = 'type = "posture"\nweight = 2.0\n' if array == "tasks" else 'frame = "link2"\nfriction = 0.5\n'
    text = BASE + f"[[{array}]]\n{first}[[{array}]]\n{entry}"
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text)
    err = info.value
    assert err.key == key and err.line == line, str(err)
    for word in words:
        assert word in str(err)


def test_an_inline_array_of_tasks_names_its_line():
    text = BASE.replace(TOP, TOP + 'tasks = [{ type = "hover" }]\n')
    with pytest.raises(ScenarioError, match="must be one of") as info:
        parse_scenario(text)
    assert info.value.key == "tasks[0].type" and info.value.line == 5
    with pytest.raises(ScenarioError, match=r"must be a table \(write \[\[tasks\]\] entries\)") as info:
        parse_scenario(BASE.replace(TOP, TOP + "tasks = [3]\n"))
    assert info.value.key == "tasks[0]" and info.value.line == 5


def test_wholebody_keys_need_the_wholebody_controller():
    text = BASE.replace(TOP, 'controllers = ["ideal"]\njoint_limits = true\n')
    with pytest.raises(ScenarioError, match="wholebody"):
        parse_scenario(text)


def test_unknown_task_frame_is_a_scenario_error():
    sc = parse_scenario(BASE + '[[tasks]]\ntype = "force"\nframe = "nope"\nforce = [0.0, 0.0, 1.0]\n')
    with pytest.raises(ScenarioError, match="tasks\\[0\\]"):
        prepare(sc)


def test_wholebody_with_only_the_main_task_is_the_ideal_controller():
    """No [[tasks]], no compensation, nothing binding: the same torques as ``ideal`` at every step
    (the run's metrics coincide)."""
    sc = load_scenario("fixed_arm_reach").with_duration(0.3)
    from dataclasses import replace

    sc = replace(sc, controllers=("ideal", "wholebody"))
    setup = prepare(sc)
    a = simulate(setup, "ideal")
    b = simulate(setup, "wholebody")
    assert a.final_error == b.final_error
    assert a.rms_error == b.rms_error


def _record(tmp_path, name: str, duration: float):
    out = tmp_path / f"{name}.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "wbc", "run", name, "--duration", str(duration), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    rec = read_recording(out)
    assert rec.complete
    return rec, next(iter(rec.runs.values()))


@pytest.mark.slow
def test_fixed_arm_under_gravity_holds_and_stops_at_its_joint_limit(tmp_path):
    """From the recording (2 s): every joint inside its URDF limits, joint4 driven to its upper
    limit (it binds), the flange reaches the target, the commanded force is produced."""
    rec, run = _record(tmp_path, "fixed_arm_gravity_limits", 2.0)
    sc = load_scenario("fixed_arm_gravity_limits")
    robot = build_robot(sc)
    model = robot.model
    q = run.plant["q"]
    for j in range(1, model.njoints):
        iq = model.idx_qs[j]
        assert q[:, iq].max() <= model.upperPositionLimit[iq] + 1e-3, model.names[j]
        assert q[:, iq].min() >= model.lowerPositionLimit[iq] - 1e-3, model.names[j]
    iq4 = model.idx_qs[model.getJointId("joint4")]
    assert q[:, iq4].max() >= model.upperPositionLimit[iq4] - 1e-2  # the limit binds
    assert run.plant["tracking_error"][-1] < 0.02
    wb = run.controllers["wholebody"]
    fd = np.maximum(np.linalg.norm(wb["force_desired"], axis=1), 1e-9)
    ratio = np.linalg.norm(wb["force"], axis=1) / fd
    assert np.median(ratio) == pytest.approx(1.0, abs=1e-6)


@pytest.mark.slow
def test_dual_arm_capture_brings_both_hands_to_their_grasp_points(tmp_path):
    """From the recording (3 s): the left hand (the main task) and the right hand (a second force
    task, computed here from the recorded q) both end within 2 cm of their grasp points."""
    rec, run = _record(tmp_path, "dual_arm_satellite_capture", 3.0)
    sc = load_scenario("dual_arm_satellite_capture")
    robot = build_robot(sc)
    model, data = robot.model, robot.data
    q = run.plant["q"]
    fid = model.getFrameId("right_ee")

    def right(qi):
        pin.forwardKinematics(model, data, qi)
        return pin.updateFramePlacement(model, data, fid).translation.copy()

    target = right(q[0]) + np.array(sc.wholebody.tasks[0].offset)
    start_gap = np.linalg.norm(right(q[0]) - target)
    end_gap = np.linalg.norm(right(q[-1]) - target)
    assert run.plant["tracking_error"][-1] < 0.02
    assert end_gap < 0.02 < start_gap


@pytest.mark.slow
def test_humanoid_levels_stand_push_and_keep_the_soles(tmp_path):
    """From the recording (1 s): the hand force as asked, the soles inside their friction pyramids
    and CoP rectangles, the centre of mass within 1 cm of where it started."""
    rec, run = _record(tmp_path, "humanoid_standing_levels", 1.0)
    sc = load_scenario("humanoid_standing_levels")
    robot = build_robot(sc)
    q = run.plant["q"]
    wb = run.controllers["wholebody"]
    assert np.nanmax(wb["cone_violation"]) < 1e-6
    fd, f = wb["force_desired"], wb["force"]
    assert np.abs(f - fd).max() < 1e-6 * (1 + np.abs(fd).max())
    c0 = pin.centerOfMass(robot.model, robot.data, q[0]).copy()
    c1 = pin.centerOfMass(robot.model, robot.data, q[-1]).copy()
    assert np.linalg.norm(c1 - c0) < 0.01


def test_wbc_exports_the_whole_body_names():
    for name in ("WholeBodyController", "ForceTask", "ComTask", "PostureTask", "JointLimits", "TaskStack"):
        assert hasattr(wbc, name)
