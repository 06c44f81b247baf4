"""The per-task views of a recording: the Rerun series and blueprint tab of ``wbc replay`` and the
``tasks.png`` plot of ``wbc report``, from the :class:`~wbc.viz.series.TaskTrace` list of
:func:`wbc.viz.series.extract_series` (the tasks a controller declared when its run began: the
whole-body controller's).

Rerun entities (one series per task component, under the run):

* ``/plots/tasks/<run>/<controller>/<task>/<component>/desired`` and ``…/achieved``: the task's
  desired and achieved value of that component (force tasks N or N·m; motion tasks their
  acceleration, m/s² or rad/s²), the desired one in a light tint of the component's colour;
* ``/plots/task_tracking/<controller>/<task>/<run>``: the task's tracking error in each run (the
  run's driver's colour), for tasks with a target.

The report's ``tasks.png`` has one row per task: desired (dashed) and achieved (solid) values per
component along the run the controller drives (else the first run; a task of more than
:data:`MAX_COMPONENTS` components as the norms ‖desired‖, ‖achieved‖ and ‖achieved − desired‖),
and its tracking error in every run.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from wbc.viz.series import PANELS, Series, TaskTrace, line_width, task_color

__all__ = ["MAX_COMPONENTS", "TASKS_IMAGE", "log_task_plots", "task_tab", "write_task_plot"]

MAX_COMPONENTS = 6
"""A task of more components is drawn in the report as norms (a posture task of 30 joints)."""

#: The report's image of the tasks: (name, caption); written when the recording has tasks.
TASKS_IMAGE = (
    "tasks",
    "Tasks of the whole-body controller, one row per task: its desired (dashed) and achieved "
    "(solid) values per component along the run it drives (force tasks N or N·m, motion tasks "
    "their acceleration; a task of many components as the norms of desired, achieved and their "
    "difference), and its tracking error, the distance from its target, in every run.",
)


def _esc(name: str) -> str:
    import rerun as rr

    return rr.escape_entity_path_part(name)


def _keys(series: Series) -> list[tuple[str, str]]:
    """(controller, task) in the order of first appearance."""
    out: list[tuple[str, str]] = []
    for tt in series.tasks:
        key = (tt.controller, tt.task)
        if key not in out:
            out.append(key)
    return out


def _title(series: Series, controller: str, task: str) -> str:
    several = len({tt.controller for tt in series.tasks}) > 1
    return f"{controller}: {task}" if several else task


def task_path(tt: TaskTrace) -> str:
    """The entity path under which the components of ``tt`` are logged."""
    return f"/plots/tasks/{_esc(tt.run)}/{_esc(tt.controller)}/{_esc(tt.task)}"


def tracking_path(controller: str, task: str) -> str:
    """The entity path of a task's tracking error (one child per run)."""
    return f"/plots/task_tracking/{_esc(controller)}/{_esc(task)}"


def log_task_plots(rr: Any, rec: Any, series: Series, entity_paths: list[str]) -> None:
    """Log every task series of ``series`` (module docstring) to the recording stream ``rec``."""
    from wbc.viz.series import TIMELINE

    def send(path: str, t: np.ndarray, values: np.ndarray, color: Any, name: str, width: float) -> None:
        rec.log(path, rr.SeriesLines(colors=[color], names=[name], widths=[width]), static=True)
        rec.send_columns(
            path,
            indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(t, dtype=np.float64))],
            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
        )
        entity_paths.append(path)

    order = {r.run: i for i, r in enumerate(series.runs)}
    for tt in series.tasks:
        base = task_path(tt)
        for j, comp in enumerate(tt.components[: tt.desired.shape[1]]):
            p = f"{base}/{_esc(comp)}"
            send(f"{p}/desired", tt.time, tt.desired[:, j], task_color(j, True), f"{comp} desired", 1.0)
            send(f"{p}/achieved", tt.time, tt.achieved[:, j], task_color(j), f"{comp} achieved", 1.6)
        if tt.has_target:
            send(
                f"{tracking_path(tt.controller, tt.task)}/{_esc(tt.run)}",
                tt.time,
                tt.tracking_error,
                tt.color,
                tt.label,
                line_width(order.get(tt.run, 3), 1.2),
            )


def task_tab(series: Series) -> Any:
    """The blueprint tab "Tasks" (a Rerun ``Grid``), or None for a recording without tasks: per
    task its tracking error in every run, then its values in each run."""
    if not series.tasks:
        return None
    import rerun.blueprint as rrb

    def view(origin: str, name: str) -> Any:
        return rrb.TimeSeriesView(
            origin=origin, name=name, plot_legend=rrb.PlotLegend(corner="RightTop", visible=True)
        )

    views = []
    for controller, task in _keys(series):
        traces = [tt for tt in series.tasks if (tt.controller, tt.task) == (controller, task)]
        title = _title(series, controller, task)
        tracked = [tt for tt in traces if tt.has_target]
        if tracked:
            views.append(
                view(
                    tracking_path(controller, task),
                    f"{title}: tracking error [{tracked[0].tracking_unit}]",
                )
            )
        for tt in traces:
            unit = f" [{tt.unit}]" if tt.unit else ""
            views.append(view(task_path(tt), f"{title} ({tt.label}): desired (light), achieved{unit}"))
    return rrb.Grid(*views, grid_columns=2, name="Tasks")


def _rgb(c: Sequence[int]) -> tuple[float, float, float]:
    return (c[0] / 255.0, c[1] / 255.0, c[2] / 255.0)


def write_task_plot(path: Any, series: Series) -> None:
    """The report's ``tasks.png`` (module docstring) at ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    keys = _keys(series)
    fig = Figure(figsize=(10.0, 2.4 * len(keys) + 0.6), dpi=110, layout="constrained")
    axes = fig.subplots(len(keys), 2, squeeze=False, sharex=True)
    order = {r.run: i for i, r in enumerate(series.runs)}
    for row, (controller, task) in enumerate(keys):
        traces = [tt for tt in series.tasks if (tt.controller, tt.task) == (controller, task)]
        shown = next((tt for tt in traces if tt.closed_loop), traces[0])
        title = _title(series, controller, task)
        ax = axes[row, 0]
        if shown.desired.shape[1] <= MAX_COMPONENTS:
            for j, comp in enumerate(shown.components[: shown.desired.shape[1]]):
                color = _rgb(task_color(j))
                ax.plot(shown.time, shown.desired[:, j], color=color, linestyle="--", linewidth=1.0)
                ax.plot(shown.time, shown.achieved[:, j], color=color, linewidth=1.4, label=comp)
        else:
            ax.plot(shown.time, np.linalg.norm(shown.desired, axis=1), "--", color="0.4", label="‖desired‖")
            ax.plot(shown.time, np.linalg.norm(shown.achieved, axis=1), color="0.1", label="‖achieved‖")
            ax.plot(
                shown.time,
                np.linalg.norm(shown.achieved - shown.desired, axis=1),
                color=_rgb(task_color(0)),
                label="‖achieved − desired‖",
            )
        unit = f" ({shown.unit})" if shown.unit else ""
        ax.set_title(f"{title} ({shown.type}, level {shown.level}) along {shown.label}{unit}", fontsize=9)
        ax.legend(loc="best", fontsize=7, ncols=2)
        ax2 = axes[row, 1]
        tracked = [tt for tt in traces if tt.has_target]
        for tt in tracked:
            ax2.plot(
                tt.time,
                tt.tracking_error,
                color=_rgb(tt.color),
                label=tt.label,
                linewidth=line_width(order.get(tt.run, 3)),
            )
        if tracked:
            ax2.set_title(f"{title}: {PANELS['task_tracking'][0]} ({tracked[0].tracking_unit})", fontsize=9)
            ax2.legend(loc="best", fontsize=7)
        else:
            ax2.set_title(f"{title}: no target", fontsize=9)
        for a in (ax, ax2):
            a.grid(True, alpha=0.3)
            a.tick_params(labelsize=8)
    for c in range(2):
        axes[-1, c].set_xlabel("simulation time (s)", fontsize=8)
    FigureCanvasAgg(fig)
    fig.savefig(path, format="png")
