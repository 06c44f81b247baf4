"""The report's PNG figures (matplotlib, headless): the torques, momentum, end-effector paths,
contact forces and contact motion of each run, from a :class:`~wbc.viz.series.Series`; what each
image shows is in :data:`IMAGES`.
"""

from __future__ import annotations

import math
import pathlib
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from wbc.viz.series import (
    LIMIT_COLOR,
    PANELS,
    TARGET_COLOR,
    Series,
    contact_names,
    line_width,
)
from wbc.viz.task_views import TASKS_IMAGE, write_task_plot

IMAGES: dict[str, str] = {
    "force_ratio": "‖F‖ / ‖F_desired‖ of each controller along the run it drives (1 = the "
    "desired force magnitude is produced).",
    "force_angle": "Angle between the produced force F and the desired force F_desired (0 = same direction).",
    "tracking_error": "End-effector tracking error ‖x_target − x‖ of each run.",
    "torques": "Actuated joint torques of each controller, with the torque limits (grey, dashed).",
    "qp_iterations": "Solver iterations per step (0 for the closed-form mappings).",
    "solve_time": "Wall-clock time per step of each controller's solve.",
    "momentum": "Linear and angular momentum of the whole free-floating robot (conserved when "
    "no external force acts: its drift is integration error).",
    "ee_path": "End-effector path (colour) and target (red) of each run, seen from above (x-y) "
    "and from the side (x-z).",
}

#: Written only for a recording whose runs have contacts.
CONTACT_IMAGE = (
    "contact_forces",
    "Contact forces of the simulator, per contact (columns): "
    "the normal force f_n (top) and the friction ratio ‖f_t‖ / f_n against the "
    "friction coefficient μ (bottom, grey dashed: the cone's edge); below, each "
    "controller's friction-cone violation (N, 0 inside the cones).",
)

#: Written only when the recorded plant's contacts can slip and lift (``wbc run --plant mujoco``).
MOTION_IMAGE = (
    "contact_motion",
    "Motion of each contact frame in the simulator, per contact (columns): its slip, the "
    "horizontal distance of the frame origin from where it started (top, log scale), and its "
    "height above the floor (bottom: > 0 lifted off, < 0 the soft contact's penetration).",
)


def _rgb(c: Sequence[int]) -> tuple[float, float, float]:
    return (c[0] / 255.0, c[1] / 255.0, c[2] / 255.0)


def _figure(
    nrows: int = 1,
    ncols: int = 1,
    *,
    width: float = 8.0,
    height: float = 3.2,
    sharex: bool = True,
) -> tuple[Any, np.ndarray]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110, layout="constrained")
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    return fig, axes


def _save(fig: Any, path: pathlib.Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    fig.savefig(path, format="png")


def _line_plot(
    path: pathlib.Path,
    key: str,
    items: Sequence[tuple[str, Any, np.ndarray, np.ndarray]],
    *,
    logy: bool = False,
) -> None:
    title, unit = PANELS[key]
    fig, axes = _figure()
    ax = axes[0, 0]
    for i, (label, color, t, y) in enumerate(items):
        ax.plot(t, y, color=_rgb(color), label=label, linewidth=line_width(i))
    ax.set_title(title)
    ax.set_xlabel("simulation time (s)")
    ax.set_ylabel(unit if unit != "-" else "")
    if logy and any(np.nanmax(np.where(y > 0, y, np.nan), initial=0) > 0 for *_, y in items):
        ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    _save(fig, path)


def _torque_plot(path: pathlib.Path, series: Series) -> None:
    k = len(series.joint_labels)
    ncols = 1 if k <= 1 else (2 if k <= 8 else 3)
    nrows = max(1, math.ceil(k / ncols))
    fig, axes = _figure(nrows, ncols, width=8.0 if ncols < 3 else 11.0, height=1.9 * nrows + 0.8)
    first = series.controllers[0] if series.controllers else None
    for j in range(nrows * ncols):
        ax = axes[j // ncols, j % ncols]
        if j >= k:
            ax.set_visible(False)
            if j >= ncols:  # the panel above is the last one of its column: give it the x axis
                axes[j // ncols - 1, j % ncols].tick_params(labelbottom=True)
            continue
        for i, cs in enumerate(series.controllers):
            if j < cs.tau.shape[1]:
                ax.plot(
                    cs.time,
                    cs.tau[:, j],
                    color=_rgb(cs.color),
                    label=cs.label,
                    linewidth=line_width(i, 0.8),
                )
        if first is not None and j < first.tau.shape[1]:
            for lim in (first.tau_lower[:, j], first.tau_upper[:, j]):
                if np.isfinite(lim).any():
                    ax.plot(
                        first.time,
                        lim,
                        color=_rgb(LIMIT_COLOR),
                        linestyle="--",
                        linewidth=1.0,
                    )
        ax.set_title(f"τ {series.joint_labels[j]} (N·m)", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=8)
    for c in range(ncols):
        axes[-1, c].set_xlabel("simulation time (s)", fontsize=8)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside upper center", ncols=len(handles), fontsize=8)
    _save(fig, path)


def _momentum_plot(path: pathlib.Path, series: Series) -> None:
    fig, axes = _figure(2, 1, height=4.6)
    for i, rs in enumerate(series.runs):
        axes[0, 0].plot(
            rs.time,
            np.linalg.norm(rs.momentum[:, :3], axis=1),
            color=_rgb(rs.color),
            label=rs.label,
            linewidth=line_width(i),
        )
        axes[1, 0].plot(
            rs.time,
            np.linalg.norm(rs.momentum[:, 3:], axis=1),
            color=_rgb(rs.color),
            label=rs.label,
            linewidth=line_width(i),
        )
    for ax, key in ((axes[0, 0], "momentum_linear"), (axes[1, 0], "momentum_angular")):
        title, unit = PANELS[key]
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(unit)
        ax.grid(True, alpha=0.3)
    axes[1, 0].set_xlabel("simulation time (s)")
    axes[0, 0].legend(loc="best", fontsize=8)
    _save(fig, path)


def _path_plot(path: pathlib.Path, series: Series) -> None:
    fig, axes = _figure(1, 2, width=9.0, height=4.0, sharex=False)
    for ax, (i, j), name in (
        (axes[0, 0], (0, 1), "top view (x-y)"),
        (axes[0, 1], (0, 2), "side view (x-z)"),
    ):
        for n, rs in enumerate(series.runs):
            ax.plot(
                rs.ee_position[:, i],
                rs.ee_position[:, j],
                color=_rgb(rs.color),
                label=rs.label,
                linewidth=line_width(n),
            )
            ax.plot(
                rs.ee_position[:1, i],
                rs.ee_position[:1, j],
                "o",
                color=_rgb(rs.color),
                markersize=4,
            )
        tg = series.runs[0].target_position if series.runs else np.zeros((0, 3))
        ax.plot(tg[:, i], tg[:, j], color=_rgb(TARGET_COLOR), linewidth=1.0, linestyle=":")
        if tg.shape[0]:
            ax.plot(
                tg[-1:, i],
                tg[-1:, j],
                "x",
                color=_rgb(TARGET_COLOR),
                markersize=8,
                label="target",
            )
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("xyz"[i] + " (m)")
        ax.set_ylabel("xyz"[j] + " (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8)
    _save(fig, path)


def _contact_plot(path: pathlib.Path, series: Series) -> None:
    names = contact_names(series)
    cones = [cs for cs in series.controllers if cs.cone_violation is not None]
    nrows = 3 if cones else 2
    ncols = max(1, len(names))
    fig, axes = _figure(nrows, ncols, width=max(8.0, 4.0 * ncols), height=2.3 * nrows + 0.6)
    order = {r.run: i for i, r in enumerate(series.runs)}
    for j, name in enumerate(names):
        top, mid = axes[0, j], axes[1, j]
        mu = math.nan
        for cs in series.contacts:
            if cs.contact != name:
                continue
            w = line_width(order.get(cs.run, 3))
            top.plot(cs.time, cs.normal, color=_rgb(cs.color), label=cs.label, linewidth=w)
            mid.plot(
                cs.time,
                cs.friction_ratio,
                color=_rgb(cs.color),
                label=cs.label,
                linewidth=w,
            )
            if math.isfinite(cs.friction):
                mu = cs.friction
                t = cs.time
        if math.isfinite(mu):
            mid.plot(
                [t[0], t[-1]] if len(t) else [0, 0],
                [mu, mu],
                color=_rgb(LIMIT_COLOR),
                linestyle="--",
                linewidth=1.0,
                label=f"μ = {mu:g}",
            )
        top.set_title(f"{name}: {PANELS['contact_normal'][0]} (N)", fontsize=9)
        mid.set_title(f"{name}: ‖f_t‖ / f_n", fontsize=9)
        for ax in (top, mid):
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=8)
        mid.legend(loc="best", fontsize=7)
    if cones:
        ax = axes[2, 0]
        for i, cs in enumerate(cones):
            ax.plot(
                cs.time,
                cs.cone_violation,
                color=_rgb(cs.color),
                label=cs.label,
                linewidth=line_width(i),
            )
        ax.set_title(f"{PANELS['cone_violation'][0]} (N)", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7)
        for j in range(1, ncols):
            axes[2, j].set_visible(False)
            axes[1, j].tick_params(labelbottom=True)  # the panel above is its column's last
            axes[1, j].set_xlabel("simulation time (s)", fontsize=8)
    for c in range(ncols):
        axes[-1, c].set_xlabel("simulation time (s)", fontsize=8)
    _save(fig, path)


def _motion_plot(path: pathlib.Path, series: Series) -> None:
    """Slip (log scale) and height of each contact frame, one column per contact."""
    names = [
        n
        for n in contact_names(series)
        if any(c.contact == n and c.slip is not None for c in series.contacts)
    ]
    fig, axes = _figure(2, max(1, len(names)), width=max(8.0, 4.0 * len(names)), height=5.2)
    order = {r.run: i for i, r in enumerate(series.runs)}
    for j, name in enumerate(names):
        top, bottom = axes[0, j], axes[1, j]
        for cs in series.contacts:
            if cs.contact != name or cs.slip is None:
                continue
            w = line_width(order.get(cs.run, 3))
            slip = np.where(cs.slip > 0, cs.slip, np.nan)  # log scale: the exact zeros left out
            top.plot(cs.time, slip, color=_rgb(cs.color), label=cs.label, linewidth=w)
            if cs.lift is not None:
                bottom.plot(cs.time, cs.lift, color=_rgb(cs.color), label=cs.label, linewidth=w)
        top.set_yscale("log")
        top.set_title(f"{name}: slip (m)", fontsize=9)
        bottom.set_title(f"{name}: height above the floor (m)", fontsize=9)
        for ax in (top, bottom):
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=8)
        top.legend(loc="best", fontsize=7)
        bottom.set_xlabel("simulation time (s)", fontsize=8)
    _save(fig, path)


def _controller_items(series: Series, attr: str, scale: float = 1.0):
    return [(cs.label, cs.color, cs.time, getattr(cs, attr) * scale) for cs in series.controllers]


def write_images(directory: pathlib.Path, series: Series) -> dict[str, pathlib.Path]:
    """Every figure of :data:`IMAGES` that ``series`` has data for, as PNGs in ``directory``."""
    out = {name: directory / f"{name}.png" for name in IMAGES}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN series
        _line_plot(out["force_ratio"], "force_ratio", _controller_items(series, "force_ratio"))
        _line_plot(
            out["force_angle"],
            "force_angle",
            _controller_items(series, "force_angle_deg"),
        )
        _line_plot(
            out["tracking_error"],
            "tracking_error",
            [(rs.label, rs.color, rs.time, rs.tracking_error) for rs in series.runs],
        )
        _torque_plot(out["torques"], series)
        _line_plot(
            out["qp_iterations"],
            "qp_iterations",
            _controller_items(series, "iterations"),
        )
        _line_plot(
            out["solve_time"],
            "solve_time",
            _controller_items(series, "solve_time_s", 1e3),
            logy=True,
        )
        _momentum_plot(out["momentum"], series)
        _path_plot(out["ee_path"], series)
        if series.contacts:
            out[CONTACT_IMAGE[0]] = directory / f"{CONTACT_IMAGE[0]}.png"
            _contact_plot(out[CONTACT_IMAGE[0]], series)
        if any(cs.slip is not None for cs in series.contacts):
            out[MOTION_IMAGE[0]] = directory / f"{MOTION_IMAGE[0]}.png"
            _motion_plot(out[MOTION_IMAGE[0]], series)
        if series.tasks:
            out[TASKS_IMAGE[0]] = directory / f"{TASKS_IMAGE[0]}.png"
            write_task_plot(out[TASKS_IMAGE[0]], series)
    return out


# --------------------------------------------------------------------------------------------
# The report
