"""The wheel as a user gets it: built from this tree, installed with its dependencies into a fresh
venv, its commands run from an unrelated folder (``tools/wheel_smoke.sh``, which ``.ci/run`` also
calls). Needs a C compiler (the compiled core must be in the wheel) and PyPI (or pip's cache)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "tools" / "wheel_smoke.sh"


@pytest.mark.slow
def test_wheel_installs_and_runs_from_another_folder(tmp_path):
    if shutil.which("git") is None or shutil.which("unzip") is None:
        pytest.fail("tools/wheel_smoke.sh needs git and unzip on the PATH")
    res = subprocess.run(
        ["bash", str(SCRIPT), str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=1800,
        env={
            "PATH": f"{Path(sys.executable).parent}:/usr/local/bin:/usr/bin:/bin",
            "PYTHON": sys.executable,
            "HOME": str(Path.home()),
        },
    )
    assert res.returncode == 0, res.stdout + res.stderr
    assert "wheel_smoke: passed" in res.stdout
    out = tmp_path / "elsewhere"
    native = (out / "native.out").read_text()
    assert "compiled core: True" in native and str(tmp_path / "venv") in native
    robots = (out / "robots.out").read_text().splitlines()
    names = {line.split()[0] for line in robots[2:] if line.strip()}
    assert {
        "two_mass",
        "planar_space_robot",
        "space_arm",
        "dual_arm_satellite",
        "humanoid",
        "fixed_arm",
    } <= names
    scenarios = (out / "scenarios.out").read_text()
    shipped = {p.stem for p in (ROOT / "wbc" / "data" / "scenarios").glob("*.toml")}
    listed = {line.split()[0] for line in scenarios.splitlines()[2:] if line.strip()}
    assert shipped <= listed
    demo = (out / "demo.out").read_text()
    first_table = demo.split("\n\n")[0]  # the metrics table (the joint-limit table follows)
    rows = {line.split()[0]: line.split() for line in first_table.splitlines() if line[:1].isalpha()}
    assert {"generalized_transpose", "ideal", "qp"} <= set(rows)
    assert rows["ideal"][4] == "1"  # |F|/|Fd| of the ideal mapping: the force asked for
    recording = next((out / "logs").glob("space_arm_reach-compare-*.mcap"))
    assert recording.stat().st_size > 10_000
    audit = (out / "audit.out").read_text()
    assert "| claim" in audit and "FAILS" in audit and "holds" in audit
