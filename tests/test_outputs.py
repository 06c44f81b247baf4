"""Outputs that never clobber (``wbc.util.outputs``) and the commands that write through it.

Unit checks of the module, then the command line: existing files and the command's own inputs
are refused (their bytes unchanged), a refused run leaves nothing behind, parallel runs with
default names give as many readable files, and full-disk cases on a small tmpfs (mounted by the
test where the machine allows it).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from wbc.cli.app import main
from wbc.exceptions import OutputError
from wbc.logs.reader import read_recording
from wbc.util.outputs import check_output, create_output, default_name, partial_path

REPO = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
SCENARIO = "space_arm_reach"


def _digest(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _wbc(*args: str, cwd: Path, timeout: float = 300, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "wbc", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env or ENV,
    )


# ---- the module


def test_existing_file_is_refused_unless_replace(tmp_path):
    f = tmp_path / "a.mcap"
    f.write_bytes(b"precious")
    with pytest.raises(OutputError, match="exists; pass --force"):
        check_output(f)
    assert check_output(f, replace=True) == f
    assert f.read_bytes() == b"precious"


def test_directories_fifos_devices_and_long_names_are_refused(tmp_path):
    with pytest.raises(OutputError, match="is a directory"):
        check_output(tmp_path, replace=True)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(OutputError, match="FIFO"):
        check_output(fifo, replace=True)
    with pytest.raises(OutputError, match="character device"):
        check_output("/dev/full", replace=True)
    with pytest.raises(OutputError, match="bytes long"):
        check_output(tmp_path / ("x" * 300 + ".mcap"))
    with pytest.raises(OutputError, match="NUL"):
        check_output(str(tmp_path / "a\x00b"))
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OutputError, match="(?i)not a directory"):
        check_output(blocker / "out.mcap")


def test_inputs_are_refused_also_through_symlinks_and_hard_links(tmp_path):
    src = tmp_path / "scenario.toml"
    src.write_text("name = 'x'\n")
    link = tmp_path / "link.toml"
    link.symlink_to(src)
    hard = tmp_path / "hard.toml"
    os.link(src, hard)
    for target in (src, link, hard):
        with pytest.raises(OutputError, match="input of this command"):
            check_output(target, replace=True, inputs=[src])
    assert src.read_text() == "name = 'x'\n"


def test_data_is_under_the_partial_name_until_commit(tmp_path):
    final = tmp_path / "sub" / "out.bin"
    out = create_output(final)
    assert out.partial == partial_path(final) and out.partial.exists() and not final.exists()
    out.file.write(b"complete")
    assert out.commit() == final
    assert final.read_bytes() == b"complete" and not out.partial.exists()


def test_unique_names_never_reuse_an_existing_file(tmp_path):
    first = tmp_path / "run.mcap"
    first.write_bytes(b"old")
    a = create_output(first, unique=True)
    b = create_output(first, unique=True)
    a.file.write(b"a")
    b.file.write(b"b")
    names = {a.commit(), b.commit()}
    assert names == {tmp_path / "run-2.mcap", tmp_path / "run-3.mcap"}
    assert first.read_bytes() == b"old"


def test_a_final_name_taken_meanwhile_keeps_the_data_in_the_partial_file(tmp_path):
    final = tmp_path / "out.bin"
    out = create_output(final)
    out.file.write(b"mine")
    final.write_bytes(b"someone else's")
    with pytest.raises(OutputError, match="created by someone else"):
        out.commit()
    assert final.read_bytes() == b"someone else's"
    assert out.partial.read_bytes() == b"mine"


def test_a_second_writer_of_the_same_name_gets_its_own_partial_file(tmp_path):
    final = tmp_path / "out.bin"
    a = create_output(final)
    b = create_output(final)
    assert a.partial != b.partial
    a.discard()
    b.discard()
    assert list(tmp_path.iterdir()) == []


def test_default_names_are_file_system_safe():
    assert default_name("a\nb/c", ".mcap") == "a_b_c.mcap"
    long = default_name("n" * 400, ".mcap")
    assert len(long.encode()) <= 255 and long.endswith(".mcap")
    assert default_name("...", ".rrd") == "output.rrd"


# ---- the command line


def _run(out: str, *extra: str) -> int:
    return main(["run", SCENARIO, "--duration", "0.05", "--quiet", "--out", out, *extra])


def test_run_refuses_an_existing_out_and_replaces_it_with_force(tmp_path, capsys):
    out = tmp_path / "r.mcap"
    out.write_bytes(b"precious")
    assert _run(str(out)) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert out.read_bytes() == b"precious"
    assert _run(str(out), "--force") == 0
    assert read_recording(out).complete
    assert not partial_path(out).exists()


def test_run_never_writes_onto_its_scenario_or_urdf(tmp_path, capsys):
    from wbc.data import data_dir

    scenario = tmp_path / "my.toml"
    shutil.copy(data_dir("scenarios") / f"{SCENARIO}.toml", scenario)
    link = tmp_path / "link.toml"
    link.symlink_to(scenario)
    urdf = data_dir("robots") / "space_arm.urdf"
    before = {p: _digest(p) for p in (scenario, urdf)}
    for out in (scenario, link, urdf):
        code = main(["run", str(scenario), "--duration", "0.05", "--quiet", "--out", str(out), "--force"])
        assert code == 2
        assert "input of this command" in capsys.readouterr().err
    assert {p: _digest(p) for p in before} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.toml", "my.toml"]


def test_a_refused_run_leaves_nothing_behind(tmp_path, capsys):
    urdf = tmp_path / "bad.urdf"
    urdf.write_text('<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaa">]><robot name="x"/>')
    scenario = tmp_path / "bad.toml"
    scenario.write_text(f'name = "bad"\nrobot = "{urdf}"\n[task]\nframe = "ee"\n')
    out = tmp_path / "new" / "folder" / "x.mcap"
    assert main(["run", str(scenario), "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "DTD" in err, err
    assert not (tmp_path / "new").exists()
    for bad_out in ("/dev/full", str(tmp_path), str(tmp_path / ("y" * 300 + ".mcap"))):
        assert _run(bad_out) == 2
        assert capsys.readouterr().err.startswith("wbc: error: ")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml", "bad.urdf"]


@pytest.mark.slow
def test_parallel_runs_with_default_names_give_as_many_readable_files(tmp_path):
    n = 4
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "wbc", "run", SCENARIO, "--duration", "0.2", "--quiet"],
            cwd=tmp_path,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=ENV,
        )
        for _ in range(n)
    ]
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
    files = sorted((tmp_path / "logs").iterdir())
    assert len(files) == n, files
    for f in files:
        assert f.suffix == ".mcap"
        assert read_recording(f).complete
    print(f"{n} parallel runs -> {[f.name for f in files]}")


def test_replay_refuses_its_recording_devices_and_existing_files(tmp_path, capsys):
    log = tmp_path / "r.mcap"
    assert _run(str(log)) == 0
    digest = _digest(log)
    assert main(["replay", str(log), "--save", str(log), "--force"]) == 2
    assert "input of this command" in capsys.readouterr().err
    assert main(["replay", str(log), "--save", "/dev/full"]) == 2
    assert "character device" in capsys.readouterr().err
    assert _digest(log) == digest
    assert main(["replay", str(log)]) == 0
    assert main(["replay", str(log)]) == 0  # the default name is never an existing file
    assert (tmp_path / "r.rrd").exists() and (tmp_path / "r-2.rrd").exists()
    rrd = tmp_path / "r.rrd"
    first = _digest(rrd)
    assert main(["replay", str(log), "--save", str(rrd)]) == 2
    assert _digest(rrd) == first
    assert main(["replay", str(log), "--save", str(rrd), "--force"]) == 0
    assert not list(tmp_path.glob("*.partial"))


@pytest.mark.slow
def test_report_refuses_an_existing_report_unless_force(tmp_path, capsys):
    log = tmp_path / "r.mcap"
    assert _run(str(log)) == 0
    out = tmp_path / "rep"
    assert main(["report", str(log), "--out", str(out)]) == 0
    md = (out / "report.md").read_text()
    (out / "report.md").write_text("my notes")
    assert main(["report", str(log), "--out", str(out)]) == 2
    assert "already holds a report" in capsys.readouterr().err
    assert (out / "report.md").read_text() == "my notes"
    assert main(["report", str(log), "--out", str(out), "--force"]) == 0
    assert (out / "report.md").read_text() == md
    assert main(["report", str(log)]) == 0
    assert main(["report", str(log)]) == 0
    assert (tmp_path / "r-report" / "report.md").exists() and (tmp_path / "r-report-2" / "report.md").exists()
    assert not list(tmp_path.rglob("*.partial"))


# ---- full disk (a small tmpfs)


def _fill(folder: Path, leave: int) -> None:
    """Fill the file system of ``folder`` until about ``leave`` bytes are free."""
    free = shutil.disk_usage(folder).free
    with open(folder / "filler", "wb") as f:
        f.write(b"\0" * max(free - leave, 0))


@pytest.mark.slow
def test_full_disk_run_replay_and_report_fail_with_one_line(tmp_path, small_tmpfs):
    log = tmp_path / "r.mcap"
    assert main(["run", SCENARIO, "--duration", "0.5", "--quiet", "--out", str(log)]) == 0
    _fill(small_tmpfs, 64 * 1024)
    env = dict(ENV, WBC_SPACE_CHECK="0")  # the run itself meets the full disk
    res = _wbc(
        "run",
        SCENARIO,
        "--duration",
        "20",
        "--quiet",
        "--out",
        str(small_tmpfs / "x.mcap"),
        cwd=tmp_path,
        env=env,
    )
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and "No space left on device" in res.stderr, res.stderr
    assert not (small_tmpfs / "x.mcap").exists()  # never a half-written file under the final name
    res = _wbc("replay", str(log), "--save", str(small_tmpfs / "v.rrd"), cwd=tmp_path, timeout=120)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "No space left" in res.stderr
    res = _wbc("report", str(log), "--out", str(small_tmpfs / "rep"), cwd=tmp_path, timeout=300)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    left = sorted(p.name for p in small_tmpfs.iterdir())
    assert left in (["filler", "x.mcap.partial"], ["filler"]), left
    (small_tmpfs / "filler").unlink()
    res = _wbc("replay", str(log), "--save", "/dev/full", cwd=tmp_path)
    assert res.returncode == 2 and "character device" in res.stderr
