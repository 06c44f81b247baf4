"""Per-task series of a run's whole-body controller: its tasks' layout (recorded once per run) and,
at every step, each task's desired and achieved values and its tracking error, with the per-task
statistics of the run's metrics.

The values are those of the controller's :class:`~wbc.control.wholebody.solver.TaskResult` at the
step: a force task's desired force F (N or N·m, from the scenario's ``[target]`` for the main
task) and the force the torques produce as the task measures it (Λ ẍ_Γ, the paper's Eq. 23, or
with ``compensate`` the force the frame feels on top of gravity and velocity terms, Λ ẍ); a
motion task's desired acceleration ẍ_d (its PD reference) and the acceleration J q̈ + J̇ v the
torques cause (m/s², rad/s²). They are the wholebody controller's own, also in a run that another
controller drives (what it would have commanded there).

The tracking error is the task's distance from its target at the step's state:

* the main task: the run's tracking error (``[target]``: m, or rad for an orientation target;
  none for a force target);
* a force task regulated to a point (``offset``): ‖(x_t − x)[rows]‖, m; a constant force: none;
* a frame task: ‖p_ref − p‖ on its linear rows, m; with angular rows only (and the base
  orientation task) ‖log₃(R_ref Rᵀ)‖ on them, rad;
* the centre of mass: ‖(c_ref − c)[axes]‖, m;
* a posture task: ‖q_ref ⊖ q‖ over its joints, rad (m for prismatic joints).

A task without target has the tracking error NaN.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from wbc.control.wholebody.adapter import WholeBodyAdapter
from wbc.control.wholebody.tasks import ComTask, ForceTask, FrameTask, PostureTask
from wbc.sim.metrics import TaskMetrics

__all__ = ["TaskSeries", "task_series_of"]

_ROW_LABELS = ("x", "y", "z", "rx", "ry", "rz")


def _task_type(task) -> str:
    from wbc.control.wholebody.tasks import BaseOrientationTask

    if isinstance(task, ForceTask):
        return "force"
    if isinstance(task, BaseOrientationTask):
        return "base_orientation"
    if isinstance(task, FrameTask):
        return "frame"
    if isinstance(task, ComTask):
        return "com"
    if isinstance(task, PostureTask):
        return "posture"
    return type(task).__name__


def _dof_labels(model) -> tuple[list[str], list[str]]:
    """(label, acceleration unit) of every velocity coordinate of ``model``."""
    labels, units = [], []
    for jid in range(1, model.njoints):
        name, nv = model.names[jid], model.nvs[jid]
        short = model.joints[jid].shortname()
        for k in range(nv):
            labels.append(name if nv == 1 else f"{name}[{k}]")
            linear = (
                "Prismatic" in short
                or short.startswith("JointModelP")
                or (short == "JointModelFreeFlyer" and k < 3)
                or (short == "JointModelPlanar" and k < 2)
            )
            units.append("m/s^2" if linear else "rad/s^2")
    return labels, units


class TaskSeries:
    """The per-task series of one :class:`WholeBodyAdapter` along a run (module docstring).

    Args:
        name: the controller's name in the run.
        adapter: the controller.
        main_tracking_unit: the unit of the run's tracking error (``"m"``, ``"rad"``), ``""`` for a
            force target.
    """

    def __init__(self, name: str, adapter: WholeBodyAdapter, main_tracking_unit: str):
        from wbc.logs.samples import TaskInfo

        self.name = name
        self.adapter = adapter
        robot = adapter.controller.robot
        self._model = robot.model
        self._data = robot.model.createData()
        points = {id(pf.task): pf for pf in adapter.point_forces}
        dof_labels, dof_units = _dof_labels(self._model)
        self.tasks = []
        infos = []
        self._trackers = []
        self._needs_frames = False
        self._needs_com = False
        for level, lv in enumerate(adapter.controller.levels, start=1):
            for t in lv:
                kind = "force" if isinstance(t, ForceTask) else "motion"
                tracking_unit, tracker = self._tracker(t, points.get(id(t)), main_tracking_unit)
                if isinstance(t, (ForceTask, FrameTask)):
                    rows = list(t.task.rows)
                    comps = [_ROW_LABELS[r] for r in rows]
                    if kind == "force":
                        units = ["N" if r < 3 else "N m" for r in rows]
                    else:
                        units = ["m/s^2" if r < 3 else "rad/s^2" for r in rows]
                elif isinstance(t, ComTask):
                    comps = [_ROW_LABELS[r] for r in t.axes]
                    units = ["m/s^2"] * len(comps)
                elif isinstance(t, PostureTask):
                    comps = [dof_labels[i] for i in t.dofs]
                    units = [dof_units[i] for i in t.dofs]
                else:
                    comps, units = [str(i) for i in range(t.dim)], []
                infos.append(
                    TaskInfo(
                        name=t.name,
                        kind=kind,
                        dim=int(t.dim),
                        type=_task_type(t),
                        level=level,
                        components=tuple(comps),
                        units=tuple(units),
                        tracking_unit=tracking_unit,
                    )
                )
                self.tasks.append(t)
                self._trackers.append(tracker)
        self.infos = infos
        self.rows = sum(i.dim for i in infos)
        n = len(infos)
        self.desired = np.full(self.rows, np.nan)
        self.achieved = np.full(self.rows, np.nan)
        self.tracking = np.full(n, np.nan)
        self._slices = []
        start = 0
        for i in infos:
            self._slices.append(slice(start, start + i.dim))
            start += i.dim
        self._err_sq = np.zeros(n)
        self._err_n = np.zeros(n, dtype=int)
        self._err_max = np.zeros(n)
        self._trk_sq = np.zeros(n)
        self._trk_n = np.zeros(n, dtype=int)
        self._trk_last = np.full(n, np.nan)

    # ------------------------------------------------------------------ tracking errors
    def _tracker(self, t, point, main_unit: str):
        """(unit, f(q, run_error) -> float) of task ``t``'s tracking error; unit "" = no target."""
        if t is self.adapter.main:
            return main_unit, (lambda q, e: e) if main_unit else None
        if isinstance(t, ForceTask):
            if point is None:
                return "", None
            lin = [r for r in t.task.rows if r < 3]
            if len(lin) != t.dim:
                return "", None  # angular rows: the task keeps a constant moment (PointForce)
            self._needs_frames = True
            fid = self._model.getFrameId(t.task.frame)
            return "m", lambda q, e: float(
                np.linalg.norm((point.target - self._data.oMf[fid].translation)[lin])
            )
        if isinstance(t, FrameTask):
            self._needs_frames = True
            fid = self._model.getFrameId(t.task.frame)
            lin = [r for r in t.task.rows if r < 3]
            ang = [r - 3 for r in t.task.rows if r >= 3]
            if lin:

                def position(q, e, t=t, fid=fid, lin=lin):
                    if t.position is None:
                        return math.nan
                    return float(np.linalg.norm((t.position - self._data.oMf[fid].translation)[lin]))

                return "m", position

            def orientation(q, e, t=t, fid=fid, ang=ang):
                if t.rotation is None:
                    return math.nan
                return float(np.linalg.norm(pin.log3(t.rotation @ self._data.oMf[fid].rotation.T)[ang]))

            return "rad", orientation
        if isinstance(t, ComTask):
            self._needs_com = True
            axes = list(t.axes)

            def com(q, e, t=t, axes=axes):
                if t.position is None:
                    return math.nan
                return float(np.linalg.norm((t.position - self._data.com[0])[axes]))

            return "m", com
        if isinstance(t, PostureTask):

            def posture(q, e, t=t):
                if t.q_target is None:
                    return math.nan
                return float(np.linalg.norm(pin.difference(self._model, q, t.q_target)[t.dofs]))

            return "rad", posture
        return "", None

    # ------------------------------------------------------------------ per step
    def step(self, q: np.ndarray, run_error: float) -> None:
        """Fill :attr:`desired`, :attr:`achieved` and :attr:`tracking` (arrays refilled in place)
        for the step just solved at configuration ``q`` (``run_error``: the run's tracking error,
        NaN for a force target); :meth:`add` counts them in the statistics."""
        sol = self.adapter.last_solution
        model, data = self._model, self._data
        if self._needs_com:
            pin.centerOfMass(model, data, q)  # also the joint placements
            if self._needs_frames:
                pin.updateFramePlacements(model, data)
        elif self._needs_frames:
            pin.framesForwardKinematics(model, data, q)
        results = sol.tasks if sol is not None else {}
        for i, (t, sl, tracker) in enumerate(zip(self.tasks, self._slices, self._trackers, strict=True)):
            r = results.get(t.name)
            if r is None:
                self.desired[sl] = np.nan
                self.achieved[sl] = np.nan
            else:
                self.desired[sl] = r.target
                self.achieved[sl] = r.value
            self.tracking[i] = tracker(q, run_error) if tracker is not None else math.nan

    def add(self) -> None:
        """Count the values of the last :meth:`step` in the statistics (once the step is recorded)."""
        diff = self.achieved - self.desired
        for i, sl in enumerate(self._slices):
            e = float(np.sqrt(diff[sl] @ diff[sl]))
            if e == e:
                self._err_n[i] += 1
                self._err_sq[i] += e * e
                if e > self._err_max[i]:
                    self._err_max[i] = e
        trk = self.tracking
        ok = trk == trk
        self._trk_sq[ok] += trk[ok] ** 2
        self._trk_n[ok] += 1
        self._trk_last[ok] = trk[ok]

    def metrics(self) -> list[TaskMetrics]:
        """The statistics of the steps so far, one :class:`TaskMetrics` per task."""
        out = []
        for i, info in enumerate(self.infos):
            n = int(self._err_n[i])
            units = list(dict.fromkeys(info.units))
            out.append(
                TaskMetrics(
                    controller=self.name,
                    name=info.name,
                    type=info.type,
                    kind=info.kind,
                    level=info.level,
                    dim=info.dim,
                    unit=", ".join(units),
                    tracking_unit=info.tracking_unit,
                    error_rms=math.sqrt(self._err_sq[i] / n) if n else math.nan,
                    error_max=float(self._err_max[i]) if n else math.nan,
                    tracking_rms=(
                        math.sqrt(self._trk_sq[i] / self._trk_n[i]) if self._trk_n[i] else math.nan
                    ),
                    tracking_final=float(self._trk_last[i]),
                )
            )
        return out


def task_series_of(controllers: dict, main_tracking_unit: str) -> list[TaskSeries]:
    """A :class:`TaskSeries` for each whole-body controller among ``controllers`` (name ->
    controller), in their order."""
    return [
        TaskSeries(name, c, main_tracking_unit)
        for name, c in controllers.items()
        if isinstance(c, WholeBodyAdapter)
    ]
