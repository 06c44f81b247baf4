"""How a real ``wbc`` process stops: SIGINT, SIGTERM and SIGHUP at any moment, a closed stdout,
and the web viewer's child process. Every test waits on conditions (file sizes, output lines,
process exit) with generous timeouts, never on a fixed sleep."""

from __future__ import annotations

import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wbc.exceptions import InvalidInputError, WbcError
from wbc.logs.reader import read_recording
from wbc.util.outputs import partial_path

REPO = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
TIMEOUT = 120.0


def _start(out: Path, *extra: str, cwd: Path | None = None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "wbc", "run", "space_arm_reach", "--controller", "ideal"]
        + ["--duration", "600", "--quiet", "--out", str(out), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        cwd=cwd,
    )


def _wait(cond, what: str, proc: subprocess.Popen | None = None, timeout: float = TIMEOUT) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the process ended before {what}: {proc.communicate()}")
        time.sleep(0.05)
    if proc is not None:
        proc.kill()
    raise AssertionError(f"timed out waiting for {what}")


def _size(p: Path) -> int:
    try:
        return p.stat().st_size
    except OSError:
        return 0


def _steps(p: Path) -> int:
    """Steps readable from a recording (complete, or recovered while it grows)."""
    try:
        rec = read_recording(p)
    except Exception:  # noqa: BLE001 (a file being written may not have a first chunk yet)
        return 0
    return sum(len(r.time) for r in rec.runs.values())


def _check_stderr(err: str, signum: int) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    expected = (
        "wbc: interrupted" if signum == signal.SIGINT else f"wbc: stopped by {signal.Signals(signum).name}"
    )
    assert lines == [expected], err
    assert "Traceback" not in err and "Exception ignored" not in err


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_each_stop_signal_finalizes_the_recording(tmp_path, signum):
    out = tmp_path / "r.mcap"
    proc = _start(out)
    part = partial_path(out)
    _wait(lambda: _size(part) > 200_000, "the first chunks", proc)
    seen = _steps(part)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 128 + signum, err
    _check_stderr(err, signum)
    assert not part.exists()
    rec = read_recording(out)
    assert rec.complete
    run = rec.runs["ideal"]
    assert run.summary["wbc.completed"] == "false"
    assert len(run.time) >= seen > 100


@pytest.mark.slow
def test_a_burst_of_interrupts_ends_with_one_line(tmp_path):
    out = tmp_path / "r.mcap"
    proc = _start(out)
    _wait(lambda: _size(partial_path(out)) > 200_000, "the first chunks", proc)
    for _ in range(5):
        proc.send_signal(signal.SIGINT)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=TIMEOUT)
    # the first signal the interpreter handles wins; when the whole burst is pending at once (the
    # main thread inside a long C call) that may be the SIGTERM: either way one line, its status
    assert proc.returncode in (128 + signal.SIGINT, 128 + signal.SIGTERM), err
    _check_stderr(err, proc.returncode - 128)
    assert read_recording(out).complete


@pytest.mark.slow
@pytest.mark.parametrize("fraction", [0.0, 0.3, 0.6, 1.0])
def test_an_interrupt_during_start_up_ends_with_one_line_and_no_partial_file(tmp_path, fraction):
    """SIGINT while Python imports Pinocchio and the scenario loads: at a fraction of the measured
    start-up (until the recording's file appears), a varied moment rather than a fixed wait."""
    out = tmp_path / "r.mcap"
    t0 = time.monotonic()
    probe = _start(out)
    _wait(lambda: partial_path(out).exists(), "the recording", probe)
    startup = time.monotonic() - t0
    probe.kill()
    probe.communicate()
    partial_path(out).unlink()
    proc = _start(out)
    deadline = time.monotonic() + fraction * startup
    while time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.005)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=TIMEOUT)
    lines = [line for line in err.splitlines() if line.strip()]
    assert lines == ["wbc: interrupted"] or (proc.returncode == -signal.SIGINT and not lines), err
    assert "Traceback" not in err
    # finalized or absent: never a half-written file under the final name, no partial left
    assert not partial_path(out).exists()
    if out.exists():
        assert read_recording(out).complete


def _caught(pid: int, signum: int) -> bool:
    """Whether process ``pid`` has a handler for ``signum`` (the SigCgt mask of /proc)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            mask = next(int(line.split()[1], 16) for line in f if line.startswith("SigCgt:"))
    except (OSError, StopIteration):
        return False
    return bool(mask >> (signum - 1) & 1)


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc (Linux)")
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_signal_the_moment_the_handlers_are_in_place_gives_one_line_and_its_status(tmp_path, signum):
    """As early as a signal can be handled: polled from /proc, it arrives while the modules still
    load (hundreds of ms before the command's own error handling), and ends with one line and
    128 + the signal number (the interpreter's own exit after a KeyboardInterrupt was -2 for
    every signal). SIGINT's mask bit is set by Python itself: its handler is in place with
    SIGTERM's, installed right after it."""
    out = tmp_path / "r.mcap"
    proc = _start(out)
    marker = signal.SIGTERM if signum == signal.SIGINT else signum
    deadline = time.monotonic() + TIMEOUT
    while not _caught(proc.pid, marker) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.0002)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 128 + signum, err
    _check_stderr(err, signum)
    assert not out.exists() and not partial_path(out).exists()


_SPY = """
import json, signal, sys
sys.argv = ["wbc", "--help"]  # the console script's argv: this is the wbc command
before = set(sys.modules)
real, seen = signal.signal, {}
def spy(signum, handler):
    seen.setdefault(int(signum), sorted(set(sys.modules) - before))
    return real(signum, handler)
signal.signal = spy
import wbc.cli
print(json.dumps({str(k): v for k, v in seen.items()}))
"""


@pytest.mark.slow
def test_a_compiled_module_interrupted_while_it_loads_ends_with_one_line():
    """A signal while a compiled module initialises surfaces as an ImportError whose cause is the
    KeyboardInterrupt (seen: SciPy's HiGHS wrapper): still one line and 128 + the signal."""
    code = (
        "import wbc.util.signals as s\n"
        "s._received = 2\n"
        "try:\n"
        "    raise KeyboardInterrupt\n"
        "except KeyboardInterrupt as e:\n"
        "    err = ImportError('initialization failed')\n"
        "    err.__cause__ = e\n"
        "s._startup_excepthook(ImportError, err, None)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=TIMEOUT)
    assert res.returncode == 128 + signal.SIGINT, res.stderr
    assert res.stderr.strip() == "wbc: interrupted"
    other = code.replace("err.__cause__ = e", "pass")  # an ImportError of its own: a traceback
    res = subprocess.run([sys.executable, "-c", other], capture_output=True, text=True, timeout=TIMEOUT)
    assert "ImportError: initialization failed" in res.stderr


def test_the_stop_handlers_are_installed_before_anything_else_is_imported():
    """The first thing ``import wbc`` does in the ``wbc`` command: the handlers, with nothing but
    the signal module and the three small modules on the way loaded first (not NumPy,
    Pinocchio, typing or threading)."""
    res = subprocess.run(
        [sys.executable, "-c", _SPY], capture_output=True, text=True, env=ENV, timeout=TIMEOUT
    )
    assert res.returncode == 0, res.stderr
    seen = __import__("json").loads(res.stdout)
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        new = set(seen[str(int(signum))])
        assert new <= {"wbc", "wbc._startup", "wbc.util", "wbc.util.signals", "signal", "_signal"}, new


@pytest.mark.slow
def test_a_closed_stdout_ends_quietly(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "wbc", "run", "space_arm_reach", "--duration", "0.05", "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=ENV,
        cwd=tmp_path,
    )
    first = proc.stdout.readline()  # as `| head -1`
    proc.stdout.close()
    err = proc.stderr.read().decode()
    proc.wait(timeout=TIMEOUT)
    assert first.strip()  # the first line of the metrics table
    assert proc.returncode in (0, 141), err  # 0 when everything fitted in the pipe's buffer
    assert err == "", err
    (rec,) = (tmp_path / "logs").iterdir()
    assert read_recording(rec).complete


@pytest.mark.slow
def test_chaos_twenty_runs_stopped_at_random_moments(tmp_path):
    """20 runs, each stopped by SIGINT, SIGTERM or SIGHUP at a random moment (during start-up, or
    once the recording holds a random amount of data): every file is complete, with at least the
    steps that were readable from it just before the signal; none is left half-written."""
    rng = random.Random(19)
    outcomes = []
    for i in range(20):
        signum = rng.choice([signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
        out = tmp_path / f"c{i}.mcap"
        part = partial_path(out)
        proc = _start(out)
        seen = 0
        if rng.random() < 0.3:
            deadline = time.monotonic() + rng.uniform(0.0, 2.0)
            while time.monotonic() < deadline and proc.poll() is None:
                time.sleep(0.005)
        else:
            size = rng.choice([1, 50_000, 200_000, 600_000])
            _wait(lambda part=part, size=size: _size(part) >= size, f"{size} bytes", proc)
            seen = _steps(part)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=TIMEOUT)
        lines = [line for line in err.splitlines() if line.strip()]
        assert "Traceback" not in err and len(lines) <= 1, err
        assert proc.returncode in (128 + signum, -signum, 130, -signal.SIGINT), (proc.returncode, err)
        assert not part.exists(), f"run {i}: a partial file was left"
        if out.exists():
            rec = read_recording(out)
            assert rec.complete
            n = sum(len(r.time) for r in rec.runs.values())
            assert n >= seen, (i, n, seen)
            outcomes.append((signal.Signals(signum).name, n))
        else:
            assert seen == 0
            outcomes.append((signal.Signals(signum).name, None))
    print("chaos:", outcomes)
    assert sum(n is not None for _, n in outcomes) >= 10


# ---- the web viewer


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux only")
def test_the_web_viewer_dies_with_its_parent(tmp_path):
    from test_replay import write_synthetic_recording

    log = write_synthetic_recording(tmp_path / "s.mcap", steps=50)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "wbc",
            "replay",
            str(log),
            "--serve-web",
            "--web-port",
            "0",
            "--grpc-port",
            "0",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    lines = []
    _wait(lambda: lines.append(proc.stdout.readline()) or "Ctrl-C" in lines[-1], "the viewer", proc)
    children = _children(proc.pid)
    assert children, "no viewer process found"
    proc.kill()  # SIGKILL: no clean-up code runs in the parent
    proc.communicate(timeout=TIMEOUT)
    _wait(lambda: not any(_alive(c) for c in children), "the viewer to exit")


def test_ports_out_of_range_or_in_use_are_refused_before_anything_is_written(tmp_path, capsys):
    from test_replay import write_synthetic_recording

    from wbc.cli.app import main
    from wbc.viz.viewer import check_ports

    with pytest.raises(InvalidInputError, match="0..65535"):
        check_ports(70000, 0)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(WbcError, match=f"port {port} on 127.0.0.1 is not available"):
            check_ports(port, 0)
        log = write_synthetic_recording(tmp_path / "s.mcap", steps=20)
        assert main(["replay", str(log), "--serve-web", "--web-port", str(port)]) == 2
        assert "not available" in capsys.readouterr().err
    assert main(["replay", str(log), "--serve-web", "--web-port", "70000"]) == 2
    assert "0..65535" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.mcap"]
