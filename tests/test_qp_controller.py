"""The one QP controller's class (wbc/control/qp_controller.py): the kinds it builds, its errors,
subclasses and module reloads."""

from __future__ import annotations

import numpy as np
import pytest

import wbc


def test_qp_controller_misuse_gets_project_errors():
    from wbc.control.qp import FreeQP

    robot = wbc.load_robot("fixed_arm")
    task = wbc.Task("ee")
    with pytest.raises(wbc.InvalidInputError, match="at most 4 positional arguments"):
        wbc.QPController(robot, task, None, "proxsuite", [])

    class Mine(wbc.QPController):
        pass

    with pytest.raises(wbc.InvalidInputError, match="subclass wbc.control.qp.FreeQP"):
        Mine(robot, task)

    class Counting(FreeQP):  # the supported way: subclass a kind
        def solve(self, *args, **kwargs):
            self.calls = getattr(self, "calls", 0) + 1
            return super().solve(*args, **kwargs)

    ctrl = Counting(robot, task)
    assert isinstance(ctrl, wbc.QPController) and ctrl.solve(robot.neutral(), None, np.ones(3)).success
    assert ctrl.calls == 1
    with pytest.raises(wbc.InvalidInputError, match="already registered"):

        class Again(FreeQP, kind="free"):
            pass


def test_a_reloaded_qp_module_registers_its_kind_again():
    """importlib.reload (IPython's autoreload) defines FreeQP again: it replaces the registered
    kind instead of raising, and QPController builds the new class."""
    import subprocess
    import sys

    code = (
        "import importlib, numpy as np, wbc, wbc.control.qp as q\n"
        "importlib.reload(q)\n"
        "r = wbc.load_robot('fixed_arm')\n"
        "c = wbc.QPController(r, wbc.Task('ee'))\n"
        "assert type(c) is q.FreeQP, type(c)\n"
        "print(c.solve(r.neutral(), None, np.ones(3)).status)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "solved"
