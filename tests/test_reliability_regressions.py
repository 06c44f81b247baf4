"""Regression tests of the reliability bugs found by the property and fuzz tests: each
docstring names the module and the bug as it was found; each test failed before its fix."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import wbc
from wbc.cli.app import main
from wbc.control.controllers import make_controller
from wbc.control.qp import QPController
from wbc.dynamics.terms import compute_terms
from wbc.exceptions import InvalidInputError, RankDeficientError
from wbc.logs.reader import read_recording
from wbc.model.random_robots import random_robot

ROBOTS = Path(__file__).resolve().parent.parent / "wbc" / "data" / "robots"


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "wbc", *args], capture_output=True, text=True, timeout=timeout
    )


def test_controllers_degrade_at_a_kinematic_singularity(tmp_path):
    """wbc/controllers.py (Controller.command) + wbc/terms.py (TaskTerms.torque_to_force).

    At a singularity of J itself (fixed_arm stretched at q = neutral), J A⁻¹ Jᵀ is singular,
    Λ does not exist and `Controller.command` raises RankDeficientError while computing the
    produced force (terms.torque_to_force) — even for `ideal`, whose damped torques were fine,
    and `qp`, whose own Solution handles it (pseudo-inverse metric). A run starting there dies
    at step 0 after its recording was created. Expected: damped torques, flagged, the force by
    a pseudo-inverse (as the QP does), no error."""
    robot = wbc.Robot.from_urdf(ROBOTS / "fixed_arm.urdf")
    task = wbc.Task("ee", "linear")
    q, v = robot.neutral(), np.zeros(robot.nv)
    terms = compute_terms(robot, q, task, v)
    for name in ("generalized_transpose", "ideal", "qp"):
        cmd = make_controller(name, robot, task).command(terms, v, np.array([10.0, 0.0, 0.0]))
        assert np.all(np.isfinite(cmd.tau_applied)) and np.all(np.isfinite(cmd.force))
    (tmp_path / "s.toml").write_text(
        'robot = "fixed_arm"\nduration = 0.02\n[target]\noffset = [0.1, 0.0, -0.1]\n'
    )
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "s.mcap"), "--quiet"]) == 0
    assert read_recording(tmp_path / "s.mcap").runs["ideal"].controllers["ideal"]["damped"][0]


def test_rank_deficient_error_never_says_rank_m_below_m():
    """wbc/terms.py (TaskTerms.task_inertia): an ill-conditioned (rcond < 1e-7) but numerically
    full-rank J A⁻¹ Jᵀ raises "J A⁻¹ Jᵀ has rank 3 < task dimension 3" (check_rank clamps the
    rank to m − 1; task_inertia does not)."""
    robot, _ = random_robot(67824044, root="fixed", n_joints=3)
    q = np.array([-1.5774069389140417, 2.465764381138663, 2.826226305132553])
    with pytest.raises(RankDeficientError) as info:
        wbc.achieved_force(robot, q, wbc.Task("ee", "linear"), [1.0, 1.0, 1.0])
    assert info.value.rank < info.value.required, str(info.value)


@pytest.mark.slow
def test_full_disk_fails_up_front_with_one_line_and_no_file(tiny_fs):
    """wbc/recording.py (Recorder.__init__): with no space left, the first flush raises ENOSPC,
    the handler's `self._fh.close()` raises ENOSPC again (the buffer cannot be flushed), and the
    OSError escapes: a traceback, exit 1, and a 0-byte x.mcap left behind. Expected: exit 2, one
    `wbc: error: ... No space left on device` line, no file."""
    (tiny_fs / "filler").write_bytes(b"\0" * 64 * 1024)
    out = tiny_fs / "x.mcap"
    res = _cli("run", "two_mass_force", "--duration", "0.1", "--out", str(out), "--quiet")
    assert "Traceback" not in res.stderr, res.stderr
    assert res.returncode == 2 and res.stderr.count("\n") == 1
    assert "No space left on device" in res.stderr
    assert not out.exists()


@pytest.mark.slow
def test_a_recording_that_cannot_fit_fails_before_the_run(tiny_fs):
    """wbc/cli_runs.py (execute) / wbc/recording.py — feature: a run is checked against the free
    space before it starts (steps × bytes per step, known from the scenario) instead of filling
    the disk after some seconds of simulation. Today: the run starts, fails mid-run with a clear
    line and leaves a readable partial file (tests/test_reliability.py checks that much)."""
    (tiny_fs / "filler").write_bytes(b"\0" * 40 * 1024)
    out = tiny_fs / "x.mcap"
    start = time.monotonic()
    res = _cli("run", "space_arm_reach", "--out", str(out), "--quiet")
    assert res.returncode == 2 and "space" in res.stderr
    assert not out.exists(), "nothing should be written when the recording cannot fit"
    assert time.monotonic() - start < 10


def test_qp_rejects_an_int_too_large_for_float_with_a_project_error():
    """wbc/qp.py (as_vector): `np.asarray([10**400, 0, 0], dtype=float)` raises OverflowError,
    which is not caught: `QPController.solve` raises OverflowError instead of
    InvalidInputError naming force_desired (same for q, v, tau0)."""
    arm = wbc.Robot.from_urdf(ROBOTS / "space_arm.urdf", free_flyer=True, gravity=False)
    qp = QPController(arm, wbc.Task("ee"))
    with pytest.raises(InvalidInputError, match="force_desired"):
        qp.solve(arm.neutral(), None, [10**400, 0, 0])


def test_qp_overflowing_ideal_torques_are_not_reported_as_a_zero_optimum():
    """wbc/qp.py (ReducedProblem.ideal): when the ideal torques overflow (F = 1.7e308 N on two_mass)
    they are replaced by zeros, which are "within the limits", so the shortcut returns tau = 0,
    status "solved", no fallback, force 0 for a desired 1.7e308 N. Expected: the best effort at
    the limit (tau = +100 N, as for F = 1e10) or a flagged fallback — not a zero "optimum"."""
    robot = wbc.Robot.from_urdf(ROBOTS / "two_mass.urdf", unactuated=("q1",))
    sol = QPController(robot, wbc.Task("ee", (0,))).solve(robot.neutral(), None, [1.7e308])
    assert sol.fallback or sol.tau[0] == pytest.approx(100.0), sol


def test_qp_far_beyond_the_limits_answers_in_real_time():
    """wbc/qp.py: F = 1e200 N on two_mass (limit 100 N): ProxSuite hits max_iter (500 outer,
    ~750 000 inner iterations) and the solve takes ~1 s before falling back to the (right)
    clipped torque. F = 1e10 is solved in 0.15 ms by the active-set method."""
    robot = wbc.Robot.from_urdf(ROBOTS / "two_mass.urdf", unactuated=("q1",))
    qp = QPController(robot, wbc.Task("ee", (0,)))
    qp.solve(robot.neutral(), None, [1.0])
    sol = qp.solve(robot.neutral(), None, [1e200])
    assert sol.tau[0] == pytest.approx(100.0)
    assert sol.total_time < 0.05, f"{sol.total_time:.3f} s, status {sol.status}"


def test_qp_with_a_huge_secondary_torque_answers_in_real_time():
    """wbc/qp.py: a finite but huge Γ₀ (1.95e35 N·m on one joint of space_arm) makes ProxSuite
    run to max_iter for ~9 s (found by the bad-arguments property test). Expected: a scaled
    problem solved in milliseconds, or an immediate flagged fallback."""
    arm = wbc.Robot.from_urdf(ROBOTS / "space_arm.urdf", free_flyer=True, gravity=False)
    qp = QPController(arm, wbc.Task("ee"))
    q = arm.neutral()
    q[7:] = 0.4
    qp.solve(q, None, [1.0, 2.0, 3.0])
    sol = qp.solve(q, None, [1.0, 2.0, 3.0], [0.0] * 6 + [1.95471846444033e35])
    assert np.all(np.isfinite(sol.tau))
    assert sol.total_time < 0.05, f"{sol.total_time:.2f} s, status {sol.status}"


def test_unlimited_joints_give_no_runtime_warning():
    """wbc/controllers.py (Controller.command): with an infinite limit, tol = 1e-9·max(1, |inf|)
    = inf and `self.upper - tol` is inf − inf: "RuntimeWarning: invalid value encountered in
    subtract/add" at every step of a run on a URDF without effort limits."""
    arm = wbc.Robot.from_urdf(
        ROBOTS / "space_arm.urdf", free_flyer=True, gravity=False, torque_limits=np.full(7, np.inf)
    )
    task = wbc.Task("ee")
    q = arm.neutral()
    q[7:] = 0.4
    v = np.zeros(arm.nv)
    terms = compute_terms(arm, q, task, v)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        make_controller("ideal", arm, task).command(terms, v, np.array([1.0, 0.0, 0.0]))


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("mkfifo") is None, reason="no mkfifo")
def test_inspect_a_fifo_does_not_hang(tmp_path):
    """wbc/log_reader.py (_read_bytes): `open(path).read()` on a FIFO with no writer blocks
    forever (`wbc inspect fifo.mcap` hangs). Expected: refuse non-regular files at once."""
    fifo = tmp_path / "fifo.mcap"
    subprocess.run(["mkfifo", str(fifo)], check=True)
    try:
        res = _cli("inspect", str(fifo), timeout=20)
    except subprocess.TimeoutExpired:
        pytest.fail("`wbc inspect` on a FIFO hung")
    assert res.returncode == 2 and res.stderr.startswith("wbc: error:")


@pytest.mark.slow
def test_inspect_an_endless_device_is_refused():
    """wbc/log_reader.py (_read_bytes): `wbc inspect /dev/zero` reads until memory runs out;
    under a 4 GB address-space limit it ends in a MemoryError traceback (exit 1)."""
    code = (
        "import resource, sys; resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30)); "
        "from wbc.cli import main; sys.exit(main(['inspect', '/dev/zero']))"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr[-300:]
