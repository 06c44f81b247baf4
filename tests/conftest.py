"""Shared fixtures and Hypothesis settings."""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci",
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    print_blob=True,
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@contextlib.contextmanager
def mounted_tmpfs(folder, options: str):
    """A tmpfs mounted at ``folder`` (created) with mount ``options`` (e.g. ``"size=64k"``) for the
    block, unmounted after it; the test is skipped where this process cannot mount one (it needs
    root and a kernel that allows it)."""
    folder.mkdir()
    if shutil.which("mount") is None:
        pytest.skip("no mount command")
    res = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)], capture_output=True, text=True
    )
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {res.stderr.strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], capture_output=True)


@pytest.fixture
def tiny_fs(tmp_path):
    """A 64 KiB tmpfs for disk-full tests."""
    with mounted_tmpfs(tmp_path / "tiny", "size=64k") as mnt:
        yield mnt


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 1 MiB tmpfs for disk-full tests."""
    with mounted_tmpfs(tmp_path / "full", "size=1m") as mnt:
        yield mnt


@pytest.fixture
def readonly_tmpfs(tmp_path):
    """A read-only 64 KiB tmpfs."""
    with mounted_tmpfs(tmp_path / "ro", "ro,size=64k") as mnt:
        yield mnt
