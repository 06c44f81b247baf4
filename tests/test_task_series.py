"""Per-task series and joint-limit violations in recordings.

Runs are written to temporary MCAP files by the command line (in-process ``wbc.cli.app.main``),
read back with :func:`wbc.logs.reader.read_recording`, and checked against what is computed here
from the recorded state alone: the force a task's frame feels from the recorded q, v and torques
by Pinocchio's forward dynamics (``pin.aba``; ``pin.constraintDynamics`` with contacts) and frame
Jacobians, the PD references from the recorded positions, the joint-limit violations from the
URDF limits. Files written before these fields existed still read (a stored one, and one written
with the old schema).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from test_contact_terms import constrained_dynamics  # the reference: pin.constraintDynamics
from test_recording import CONTROLLERS, chain_urdf, step_values, write_recording

from wbc.cli.app import main
from wbc.exceptions import InvalidInputError
from wbc.logs.reader import read_recording
from wbc.logs.recorder import Recorder
from wbc.logs.samples import JointLimitInfo, TaskInfo
from wbc.sim.joint_limits import POSITION_TOLERANCE, VELOCITY_TOLERANCE
from wbc.sim.plant import build_robot
from wbc.sim.scenario import load_scenario

DATA = Path(__file__).resolve().parent / "data"
LWA = pin.LOCAL_WORLD_ALIGNED


def _compare(tmp_path, capsys, scenario: str, duration: float, name: str = "rec"):
    out = tmp_path / f"{name}.mcap"
    assert main(["compare", scenario, "--duration", str(duration), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    return read_recording(out), printed, out


def _frame(model, data, fid, q, v, a=None):
    """(position, LWA linear Jacobian, linear velocity, classical linear acceleration) of a frame."""
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv) if a is None else a)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    J = pin.getFrameJacobian(model, data, fid, LWA)[:3]
    vel = pin.getFrameVelocity(model, data, fid, LWA).linear
    acc = pin.getFrameClassicalAcceleration(model, data, fid, LWA).linear
    return data.oMf[fid].translation.copy(), J.copy(), vel.copy(), acc.copy()


def _mass(model, data, q):
    m = pin.crba(model, data, q)
    return np.triu(m) + np.triu(m, 1).T


def _full_tau(robot, tau_a):
    tau = np.zeros(robot.nv)
    tau[robot.actuated_dofs] = tau_a
    return tau


# ------------------------------------------------------------------ two force tasks (dual arm)


@pytest.fixture(scope="module")
def dual_arm(tmp_path_factory):
    """``wbc compare dual_arm_satellite_capture`` for 0.1 s: (recording, printed output, path)."""
    import contextlib
    import io

    tmp = tmp_path_factory.mktemp("dual")
    buf = io.StringIO()  # capsys is function-scoped: the output is captured here
    out = tmp / "dual.mcap"
    with contextlib.redirect_stdout(buf):
        code = main(
            ["compare", "dual_arm_satellite_capture", "--duration", "0.1", "--out", str(out), "--quiet"]
        )
    assert code == 0
    return read_recording(out), buf.getvalue(), out


def test_two_force_tasks_are_recorded_with_their_layout(dual_arm):
    rec, _, _ = dual_arm
    assert list(rec.runs) == ["ideal", "wholebody"]
    for run in rec.runs.values():
        assert list(run.tasks) == ["wholebody"]  # ideal declares no tasks
        tasks = run.tasks["wholebody"]
        assert [t.name for t in tasks] == ["main", "force:right_ee"]
        assert [(t.kind, t.type, t.level, t.dim) for t in tasks] == [("force", "force", 1, 3)] * 2
        assert [(t.start, t.stop, t.index) for t in tasks] == [(0, 3, 0), (3, 6, 1)]
        assert all(t.components == ("x", "y", "z") and t.units == ("N",) * 3 for t in tasks)
        assert [t.tracking_unit for t in tasks] == ["m", "m"]
        wb = run.controllers["wholebody"]
        assert wb["task_desired"].shape == wb["task_achieved"].shape == (100, 6)
        assert wb["task_tracking_error"].shape == (100, 2)
        assert np.isfinite(wb["task_achieved"]).all() and np.isfinite(wb["task_tracking_error"]).all()
        for key in ("task_desired", "task_achieved", "task_tracking_error"):
            assert run.controllers["ideal"][key].shape == (100, 0)
        # the main task is the run's task: its series are the controller's recorded force
        main_task = run.task_series("main")
        np.testing.assert_array_equal(main_task["desired"], wb["force_desired"])
        np.testing.assert_array_equal(main_task["achieved"], wb["force"])
        np.testing.assert_array_equal(main_task["tracking_error"], run.plant["tracking_error"])
        with pytest.raises(KeyError, match="no task 'elbow'"):
            run.task_series("elbow")


def test_force_tasks_achieved_force_from_forward_dynamics(dual_arm):
    """Each hand's achieved force recomputed from the recorded q, v and the wholebody torques: the
    force the torques cause at the frame (uncompensated: F = Λ J A⁻¹ Sᵀ τ, with A⁻¹ Sᵀ τ =
    ABA(q, v, τ) − ABA(q, v, 0)), in both runs (in the ideal-driven one, what wholebody would give)."""
    rec, _, _ = dual_arm
    sc = load_scenario("dual_arm_satellite_capture")
    robot = build_robot(sc)
    model, data = robot.model, robot.model.createData()
    fids = {"main": model.getFrameId("left_ee"), "force:right_ee": model.getFrameId("right_ee")}
    for run in rec.runs.values():
        q, v = run.plant["q"], run.plant["v"]
        tau_a = run.controllers["wholebody"]["tau"]
        for i in range(0, run.n_steps, 9):
            tau = _full_tau(robot, tau_a[i])
            acc = pin.aba(model, data, q[i], v[i], tau) - pin.aba(model, data, q[i], v[i], np.zeros(robot.nv))
            minv = np.linalg.inv(_mass(model, data, q[i]))
            for name, fid in fids.items():
                _, J, _, _ = _frame(model, data, fid, q[i], v[i])
                force = np.linalg.inv(J @ minv @ J.T) @ (J @ acc)
                got = run.task_series(name)["achieved"][i]
                np.testing.assert_allclose(got, force, rtol=1e-7, atol=1e-7 * (1 + np.abs(force).max()))


def test_point_force_task_desired_and_tracking_from_the_recorded_state(dual_arm):
    """The right hand's desired force is its PD to its grasp point, F = K_p (x_t − x) − K_d ẋ, and
    its tracking error the distance ‖x_t − x‖, with x, ẋ from the recorded q, v."""
    rec, _, _ = dual_arm
    sc = load_scenario("dual_arm_satellite_capture")
    spec = sc.wholebody.tasks[0]
    robot = build_robot(sc)
    model, data = robot.model, robot.model.createData()
    fid = model.getFrameId("right_ee")
    for run in rec.runs.values():
        q, v = run.plant["q"], run.plant["v"]
        target = _frame(model, data, fid, q[0], v[0])[0] + np.array(spec.offset)
        right = run.task_series("force:right_ee")
        for i in range(0, run.n_steps, 7):
            x, J, xd, _ = _frame(model, data, fid, q[i], v[i])
            np.testing.assert_allclose(right["desired"][i], spec.kp * (target - x) - spec.kd * xd, atol=1e-9)
            assert right["tracking_error"][i] == pytest.approx(np.linalg.norm(target - x), abs=1e-12)
    # the wholebody run closes the right hand's gap, the ideal run (left hand only) does not
    ideal, wb = (rec.runs[r].task_series("force:right_ee")["tracking_error"] for r in ("ideal", "wholebody"))
    assert wb[-1] < wb[0] and wb[-1] < ideal[-1]


def test_compare_prints_the_task_table_within_100_columns(dual_arm):
    rec, printed, _ = dual_arm
    lines = printed.splitlines()
    assert max(len(line) for line in lines) <= 100, printed
    start = next(i for i, line in enumerate(lines) if line.startswith("tasks of the whole-body"))
    rows = [line.split() for line in lines[start:] if line.split()[:1] in (["ideal"], ["wholebody"])]
    assert [(r[0], r[1]) for r in rows] == [
        ("ideal", "main"),
        ("ideal", "force:right_ee"),
        ("wholebody", "main"),
        ("wholebody", "force:right_ee"),
    ]
    # the printed and the summary's figures are those of the recorded series
    for r in rows:
        run = rec.runs[r[0]]
        s = run.task_series(r[1])
        err = np.linalg.norm(s["achieved"] - s["desired"], axis=1)
        rms = math.sqrt(float(np.mean(err**2)))
        assert float(run.summary[f"task.wholebody.{r[1]}.error_rms"]) == pytest.approx(rms, rel=1e-12)
        assert float(r[4]) == pytest.approx(rms, rel=2e-3)
        assert float(r[8]) == pytest.approx(s["tracking_error"][-1], rel=2e-3)


def test_replay_logs_one_series_per_task_component(dual_arm, tmp_path):
    from rerun import escape_entity_path_part as esc
    from test_replay import _column, rrd_rows

    from wbc.viz.replay import write_rrd

    rec, _, path = dual_arm
    out = tmp_path / "dual.rrd"
    res = write_rrd(path, out)
    rows, _, _ = rrd_rows(out)
    for run in rec.runs.values():
        for task in ("main", "force:right_ee"):
            s = run.task_series(task)
            base = f"/plots/tasks/{run.name}/wholebody/{esc(task)}"
            for j, comp in enumerate("xyz"):
                for kind in ("desired", "achieved"):
                    p = f"{base}/{comp}/{kind}"
                    assert rows[p] == 100 and p in res.entity_paths
                    np.testing.assert_allclose(_column(out, p, "Scalars:scalars"), s[kind][:, j])
            p = f"/plots/task_tracking/wholebody/{esc(task)}/{run.name}"
            np.testing.assert_allclose(_column(out, p, "Scalars:scalars"), s["tracking_error"])


@pytest.mark.slow
def test_report_has_the_task_plot_and_table(dual_arm, tmp_path):
    from wbc.viz.report import write_report

    rec, _, path = dual_arm
    res = write_report(path, tmp_path / "report")
    assert "tasks" in res.images and res.images["tasks"].stat().st_size > 10_000
    text = res.markdown.read_text()
    assert "## Tasks" in text and "![tasks](tasks.png)" in text
    table = [line for line in text.splitlines() if line.startswith("| ") and "| force |" in line]
    assert len(table) == 4  # two runs × two force tasks
    err = np.linalg.norm(
        rec.runs["wholebody"].task_series("force:right_ee")["achieved"]
        - rec.runs["wholebody"].task_series("force:right_ee")["desired"],
        axis=1,
    )
    row = next(line for line in table if line.startswith("| wholebody |") and "right_ee" in line)
    assert float(row.split("|")[6]) == pytest.approx(math.sqrt(float(np.mean(err**2))), rel=1e-3)


# ------------------------------------------------------------------ compensated force and posture


def test_compensated_force_and_posture_series_from_forward_dynamics(tmp_path, capsys):
    """fixed_arm_gravity_limits (compensate = true, gravity): the main task's achieved force is
    Λ (J q̈ + J̇ v) with q̈ = ABA(q, v, τ) under gravity; the posture task's achieved value is q̈,
    its desired one K_p (q₀ ⊖ q) − K_d v, its tracking error ‖q₀ ⊖ q‖ (q₀: the first recorded q)."""
    rec, _, _ = _compare(tmp_path, capsys, "fixed_arm_gravity_limits", 0.1)
    sc = load_scenario("fixed_arm_gravity_limits")
    robot = build_robot(sc)
    model, data = robot.model, robot.model.createData()
    fid = model.getFrameId("ee")
    kp = sc.wholebody.tasks[0].kp
    kd = 2.0 * math.sqrt(kp)
    run = rec.runs["wholebody"]
    tasks = run.tasks["wholebody"]
    assert [(t.name, t.kind, t.type, t.level, t.dim) for t in tasks] == [
        ("main", "force", "force", 1, 3),
        ("posture", "motion", "posture", 2, 7),
    ]
    assert tasks[1].components == tuple(f"joint{i}" for i in range(1, 8))
    assert tasks[1].units == ("rad/s^2",) * 7 and tasks[1].tracking_unit == "rad"
    q, v = run.plant["q"], run.plant["v"]
    tau_a = run.controllers["wholebody"]["tau"]
    main_task, posture = run.task_series("main"), run.task_series("posture")
    for i in range(0, run.n_steps, 6):
        qdd = pin.aba(model, data, q[i], v[i], _full_tau(robot, tau_a[i]))
        _, J, _, xdd = _frame(model, data, fid, q[i], v[i], qdd)
        lam = np.linalg.inv(J @ np.linalg.inv(_mass(model, data, q[i])) @ J.T)
        force = lam @ xdd
        np.testing.assert_allclose(
            main_task["achieved"][i], force, rtol=1e-7, atol=1e-7 * (1 + np.abs(force).max())
        )
        np.testing.assert_allclose(posture["achieved"][i], qdd, rtol=1e-7, atol=1e-6)
        dq = pin.difference(model, q[i], q[0])
        np.testing.assert_allclose(posture["desired"][i], kp * dq - kd * v[i], atol=1e-9)
        assert posture["tracking_error"][i] == pytest.approx(np.linalg.norm(dq), abs=1e-12)


# ------------------------------------------------------------------ levels under contacts


def test_humanoid_levels_series_under_contacts(tmp_path, capsys):
    """humanoid_standing_levels: three levels; the CoM task's achieved acceleration is that of the
    constrained dynamics (``pin.constraintDynamics`` with both soles held) under the recorded
    torques, and its tracking error the CoM's distance from where it started."""
    rec, _, _ = _compare(tmp_path, capsys, "humanoid_standing_levels", 0.02)
    sc = load_scenario("humanoid_standing_levels")
    robot = build_robot(sc)
    model, data = robot.model, robot.model.createData()
    run = rec.runs["wholebody"]
    tasks = run.tasks["wholebody"]
    assert [(t.name, t.kind, t.level) for t in tasks] == [
        ("main", "force", 1),
        ("com", "motion", 2),
        ("posture", "motion", 3),
    ]
    q, v = run.plant["q"], run.plant["v"]
    com = run.task_series("com")
    c0 = pin.centerOfMass(model, data, q[0]).copy()
    for i in range(0, run.n_steps, 5):
        qdd, _ = constrained_dynamics(robot, sc.contacts, q[i], v[i], run.controllers["wholebody"]["tau"][i])
        pin.centerOfMass(model, data, q[i], v[i], qdd)
        np.testing.assert_allclose(com["achieved"][i], data.acom[0], rtol=1e-6, atol=1e-6)
        assert com["tracking_error"][i] == pytest.approx(np.linalg.norm(data.com[0] - c0), abs=1e-12)
        np.testing.assert_allclose(run.task_series("posture")["achieved"][i], qdd[6:], rtol=1e-6, atol=1e-5)


# ------------------------------------------------------------------ joint-limit violations


def _limit_violations(robot, q, v):
    """Per step: (position count, position excess, velocity count, velocity excess) from the URDF."""
    model = robot.model
    iq = [model.idx_qs[j] for j in range(1, model.njoints) if model.nqs[j] == 1]
    iv = [model.idx_vs[j] for j in range(1, model.njoints) if model.nvs[j] == 1]
    lo, hi = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
    pos = np.maximum(q[:, iq] - hi, lo - q[:, iq])
    vel = np.abs(v[:, iv]) - model.velocityLimit[iv]
    return (
        (pos > POSITION_TOLERANCE).sum(axis=1),
        np.maximum(pos.max(axis=1), 0.0),
        (vel > VELOCITY_TOLERANCE).sum(axis=1),
        np.maximum(vel.max(axis=1), 0.0),
    )


@pytest.mark.slow
@pytest.mark.parametrize("limits", [False, True])
def test_joint_limit_violations_are_counted_and_recorded(tmp_path, capsys, limits):
    """fixed_arm_gravity_limits for 0.9 s: with ``joint_limits = false`` the reach drives joint4
    past its position limit and a joint past its velocity limit, and the recording counts them at
    every step as the URDF limits say (recomputed here from the recorded q, v); with
    ``joint_limits = true`` nothing is violated."""
    sc = load_scenario("fixed_arm_gravity_limits")
    toml = Path(sc.source).read_text()
    assert "joint_limits = true" in toml
    path = tmp_path / "arm.toml"
    path.write_text(toml.replace("joint_limits = true", f"joint_limits = {str(limits).lower()}"))
    out = tmp_path / "arm.mcap"
    assert main(["run", str(path), "--duration", "0.9", "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    run = next(iter(read_recording(out).runs.values()))
    robot = build_robot(replace(sc, wholebody=replace(sc.wholebody, joint_limits=limits)))
    p = run.plant
    expected = _limit_violations(robot, p["q"], p["v"])
    keys = (
        "joint_limit_violations",
        "joint_limit_excess",
        "velocity_limit_violations",
        "velocity_limit_excess",
    )
    for key, exp in zip(keys, expected, strict=True):
        np.testing.assert_allclose(p[key], exp, atol=1e-15, err_msg=key)
    assert run.joint_limits is not None
    assert run.joint_limits.position_joints == tuple(f"joint{i}" for i in range(1, 8))
    assert run.joint_limits.position_tolerance == POSITION_TOLERANCE
    steps_pos = int(np.count_nonzero(p["joint_limit_violations"]))
    steps_vel = int(np.count_nonzero(p["velocity_limit_violations"]))
    assert run.summary["joint_limit_violation_steps"] == str(steps_pos)
    assert run.summary["velocity_limit_violation_steps"] == str(steps_vel)
    assert float(run.summary["joint_limit_excess_max"]) == p["joint_limit_excess"].max()
    row = next(
        line for line in printed.splitlines() if line.startswith("wholebody ") and len(line.split()) == 5
    )
    assert row.split()[1] == str(steps_pos) and row.split()[3] == str(steps_vel)
    if limits:
        assert steps_pos == steps_vel == 0
    else:
        iq4 = robot.model.idx_qs[robot.model.getJointId("joint4")]
        assert steps_pos > 0 and steps_vel > 0
        assert p["q"][:, iq4].max() > robot.model.upperPositionLimit[iq4] + 1e-3  # joint4 past it


# ------------------------------------------------------------------ the recorder and old files


TASKS = {
    "qp": [
        TaskInfo("hand", "force", 3, "force", 1, ("x", "y", "z"), ("N",) * 3, "m"),
        TaskInfo("posture", "motion", 2, "posture", 2, ("j1", "j2"), tracking_unit="rad"),
    ]
}
LIMITS = JointLimitInfo(("j1", "j2", "j3"), (-3.0,) * 3, (3.0,) * 3, ("j1",), (1.0,), 1e-6, 1e-6)


def _task_values(k: int):
    desired = np.arange(5.0) + k
    return desired, desired * (1 - 1e-3 * k), np.array([0.1 * k, math.nan])


def test_recorder_round_trips_task_series_and_limit_counts(tmp_path):
    path = tmp_path / "t.mcap"
    with Recorder(path, urdf_text=chain_urdf(), metadata={}) as rec:
        rec.begin_run(
            "qp", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS, tasks=TASKS, joint_limits=LIMITS
        )
        for k in range(40):
            vals = step_values(0, k)
            qp = next(s for s in vals["controllers"] if s.controller == "qp")
            qp.task_desired, qp.task_achieved, qp.task_tracking_error = _task_values(k)
            pl = vals["plant"]
            pl.joint_limit_violations, pl.joint_limit_excess = k % 3, 0.01 * (k % 3)
            pl.velocity_limit_violations, pl.velocity_limit_excess = k % 2, 0.5 * (k % 2)
            rec.write_step("qp", k * 1e-3, **vals)
        rec.end_run("qp", {})
    run = read_recording(path).runs["qp"]
    assert list(run.tasks) == ["qp"] and [t.name for t in run.tasks["qp"]] == ["hand", "posture"]
    assert run.tasks["qp"][1].components == ("j1", "j2") and run.tasks["qp"][1].unit(0) == ""
    assert run.joint_limits == LIMITS
    for k in range(40):
        d, a, e = _task_values(k)
        c = run.controllers["qp"]
        np.testing.assert_array_equal(c["task_desired"][k], d)
        np.testing.assert_array_equal(c["task_achieved"][k], a)
        np.testing.assert_array_equal(c["task_tracking_error"][k], e)
    np.testing.assert_array_equal(
        run.task_series("hand")["desired"], run.controllers["qp"]["task_desired"][:, :3]
    )
    np.testing.assert_array_equal(run.plant["joint_limit_violations"], np.arange(40) % 3)
    np.testing.assert_array_equal(run.plant["velocity_limit_excess"], 0.5 * (np.arange(40) % 2))
    assert run.plant["joint_limit_violations"].dtype == np.int64


@pytest.mark.parametrize(
    "tasks, limits, sample, match",
    [
        ({"nope": TASKS["qp"]}, None, None, "not among"),
        ({"qp": [TASKS["qp"][0], TASKS["qp"][0]]}, None, None, "duplicate task names"),
        ({"qp": [TaskInfo("a", "torque", 3)]}, None, None, "kind must be"),
        ({"qp": [TaskInfo("a", "force", 3, components=("x",))]}, None, None, "components must be 3"),
        ({"qp": ["hand"]}, None, None, "TaskInfo objects"),
        (None, "limits", None, "JointLimitInfo"),
        ({"qp": [TaskInfo("a", "force", 3, level="high")]}, None, None, "level must be an int"),
        ({"qp": [TaskInfo("a", "force", 3, tracking_unit=None)]}, None, None, "tracking_unit must be"),
        (None, replace(LIMITS, upper=LIMITS.upper[:-1]), None, "one per joint"),
        (TASKS, None, {"task_desired": np.zeros(4)}, "has 4 values; its tasks have 5"),
        (TASKS, None, {"task_tracking_error": np.zeros(5)}, "has 5 values; its tasks have 2"),
        (None, None, {"task_desired": np.zeros(5)}, "begun without tasks"),
        (None, None, {"joint_limit_violations": 1}, "begun without joint_limits"),
        (None, LIMITS, {"joint_limit_violations": -1}, "int >= 0"),
    ],
)
def test_recorder_refuses_bad_task_and_limit_input(tmp_path, tasks, limits, sample, match):
    path = tmp_path / "bad.mcap"
    with Recorder(path, urdf_text=chain_urdf(), metadata={}) as rec:
        names = ["j1", "j2", "j3"]
        if sample is None:
            with pytest.raises(InvalidInputError, match=match):
                rec.begin_run(
                    "qp", joint_names=names, controllers=CONTROLLERS, tasks=tasks, joint_limits=limits
                )
            rec.begin_run("qp", joint_names=names, controllers=CONTROLLERS)  # the refusal left no trace
            rec.write_step("qp", 0.0, **step_values(0, 0))
            rec.end_run("qp", {})
            rec.close()
            from mcap.reader import make_reader

            with open(path, "rb") as fh:
                topics = [c.topic for c in make_reader(fh).get_summary().channels.values()]
            assert len(topics) == len(set(topics)), topics  # no channels of the refused begin_run
            return
        rec.begin_run("qp", joint_names=names, controllers=CONTROLLERS, tasks=tasks, joint_limits=limits)
        vals = step_values(0, 0)
        rec.write_step("qp", 0.0, **vals)
        bad = step_values(0, 1)
        for key, value in sample.items():
            target = bad["plant"] if key.startswith("joint") else bad["controllers"][2]
            setattr(target, key, value)
        with pytest.raises(InvalidInputError, match=match):
            rec.write_step("qp", 1e-3, **bad)
    assert read_recording(path).runs["qp"].n_steps == 1  # nothing of the refused step was written


def test_runs_without_task_series_or_limits_are_byte_for_byte_unchanged(tmp_path, monkeypatch):
    """A run that declares neither tasks nor joint limits writes exactly the messages of the schema
    without fields 12-15 (PlantState) and 18-20 (ControllerStep); such a file reads as a run
    without them."""
    from google.protobuf import descriptor_pb2
    from mcap.reader import make_reader

    from wbc.logs import schema as records_schema

    new = write_recording(tmp_path / "new.mcap", runs=("qp",), steps=30)
    fds = descriptor_pb2.FileDescriptorSet.FromString(records_schema.FILE_DESCRIPTOR_SET)
    for m in fds.file[0].message_type:
        keep = [f for f in m.field if f.number < (18 if m.name == "ControllerStep" else 12)]
        assert len(keep) == len(m.field) - (3 if m.name == "ControllerStep" else 4)
        del m.field[:]
        m.field.extend(keep)
    monkeypatch.setattr(records_schema, "FILE_DESCRIPTOR_SET", fds.SerializeToString(deterministic=True))
    old = write_recording(tmp_path / "old.mcap", runs=("qp",), steps=30)

    def messages(p):
        with open(p, "rb") as fh:
            return [(ch.topic, m.log_time, bytes(m.data)) for _, ch, m in make_reader(fh).iter_messages()]

    assert messages(new) == messages(old)
    run = read_recording(old).runs["qp"]
    _assert_not_recorded(run)


def _assert_not_recorded(run):
    n = run.n_steps
    assert run.tasks == {} and run.joint_limits is None
    for key in (
        "joint_limit_violations",
        "joint_limit_excess",
        "velocity_limit_violations",
        "velocity_limit_excess",
    ):
        assert run.plant[key].shape == (n,) and np.isnan(run.plant[key]).all(), key
    for c in run.controllers.values():
        for key in ("task_desired", "task_achieved", "task_tracking_error"):
            assert c[key].shape == (n, 0), key


def test_a_recording_written_before_the_task_series_reads(tmp_path):
    """A stored ``wbc compare fixed_arm_gravity_limits`` recording (10 ms) written by wbc before
    these fields existed: it reads as before, without tasks or limit counts; inspect works on it."""
    from wbc.logs.inspect import inspect_recording
    from wbc.viz.series import extract_series

    path = DATA / "recording_before_task_series.mcap"
    rec = read_recording(path)
    assert rec.complete and list(rec.runs) == ["ideal", "wholebody"]
    for run in rec.runs.values():
        assert run.n_steps == 10 and run.plant["q"].shape == (10, 7)
        assert run.controllers["wholebody"]["force"].shape == (10, 3)
        _assert_not_recorded(run)
    assert extract_series(rec).tasks == []
    text = inspect_recording(path)
    assert "wholebody: 10 steps" in text and "tasks of" not in text and "joint limits:" not in text


@pytest.mark.slow
def test_replay_and_report_of_a_recording_written_before_the_task_series(tmp_path):
    from wbc.viz.replay import write_rrd
    from wbc.viz.report import write_report

    path = DATA / "recording_before_task_series.mcap"
    res = write_rrd(path, tmp_path / "old.rrd")
    assert res.steps == {"ideal": 10, "wholebody": 10}
    assert not [p for p in res.entity_paths if p.startswith(("/plots/tasks", "/plots/task_tracking"))]
    report = write_report(path, tmp_path / "report")
    assert "tasks" not in report.images and "## Tasks" not in report.markdown.read_text()


def test_the_monitor_counts_beyond_the_tolerance_and_skips_unlimited_joints():
    """fixed_arm: a joint at its limit plus half the tolerance is not counted (its excess is), at
    twice the tolerance it is; velocities alike; a free-flyer root adds no checked joint."""
    import wbc
    from wbc.sim.joint_limits import JointLimitMonitor

    arm = wbc.load_robot("fixed_arm")
    mon = JointLimitMonitor(arm.model)
    assert mon.position_joints == mon.velocity_joints == tuple(f"joint{i}" for i in range(1, 8))
    q, v = arm.neutral(), np.zeros(arm.nv)
    assert tuple(mon.check(q, v)) == (0, 0.0, 0, 0.0)
    q[3] = mon.upper[3] + 0.5 * POSITION_TOLERANCE
    q[5] = mon.lower[5] - 2.0 * POSITION_TOLERANCE
    v[1] = -(mon.velocity[1] + 0.25)
    v[2] = mon.velocity[2] + 0.5 * VELOCITY_TOLERANCE
    got = mon.check(q, v)
    assert got.position_count == 1 and got.position_excess == pytest.approx(2.0 * POSITION_TOLERANCE)
    assert got.velocity_count == 1 and got.velocity_excess == pytest.approx(0.25)
    floating = wbc.load_robot("space_arm")
    assert len(JointLimitMonitor(floating.model).position_joints) == floating.nv - 6
