"""The Rerun time-series plots and the viewer's blueprint of a replay: one series per quantity and
controller under ``/plots`` (the contact panels where a run has contacts), and the blueprint that
lays out the 3-D view, the plots and the legend.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from wbc.viz.series import (
    LIMIT_COLOR,
    PANELS,
    TIMELINE,
    Series,
    contact_names,
    joint_label,
    line_width,
)
from wbc.viz.task_views import task_tab


def esc(name: str) -> str:
    """``name`` as one Rerun entity-path component (escaped)."""
    import rerun as rr

    return rr.escape_entity_path_part(name)


def time_cols(rr: Any, t: np.ndarray) -> list[Any]:
    """The recording's time columns for ``t`` (s): ``sim_time`` as a duration."""
    return [rr.TimeColumn(TIMELINE, duration=np.asarray(t, dtype=np.float64))]


def _series_style(rr: Any, rec: Any, path: str, color: Any, name: str, width: float = 1.5) -> None:
    rec.log(path, rr.SeriesLines(colors=[color], names=[name], widths=[width]), static=True)


def _send_scalars(rr: Any, rec: Any, path: str, t: np.ndarray, values: np.ndarray) -> None:
    rec.send_columns(
        path,
        indexes=time_cols(rr, t),
        columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
    )


def log_plots(rr: Any, rec: Any, series: Series, entity_paths: list[str]) -> None:
    """Every run's time series under ``/plots`` (force, torques, tracking, solver; the contact
    panels where the run has contacts); the plot entity paths are appended to ``entity_paths``."""
    for i, cs in enumerate(series.controllers):
        c = esc(cs.controller)
        w = line_width(i, 1.2)
        for key, vals in (
            ("force_ratio", cs.force_ratio),
            ("force_angle", cs.force_angle_deg),
            ("qp_iterations", cs.iterations),
            ("solve_time", cs.solve_time_s * 1e3),
        ):
            p = f"/plots/{key}/{c}"
            _series_style(rr, rec, p, cs.color, cs.label, w)
            _send_scalars(rr, rec, p, cs.time, vals)
            entity_paths.append(p)
        for j in range(cs.tau.shape[1]):
            p = f"/plots/torque/{esc(joint_label(series, j))}/{c}"
            _series_style(rr, rec, p, cs.color, cs.label, w)
            _send_scalars(rr, rec, p, cs.time, cs.tau[:, j])
            entity_paths.append(p)
    # Torque limits: drawn once per joint (from the first controller; they are the robot's).
    if series.controllers:
        cs = series.controllers[0]
        for j in range(cs.tau.shape[1]):
            jp = f"/plots/torque/{esc(joint_label(series, j))}/limits"
            for side, vals in (
                ("lower", cs.tau_lower[:, j]),
                ("upper", cs.tau_upper[:, j]),
            ):
                if not np.isfinite(vals).any():
                    continue
                p = f"{jp}/{side}"
                _series_style(rr, rec, p, LIMIT_COLOR, f"{side} limit", width=1.0)
                _send_scalars(rr, rec, p, cs.time, np.where(np.isfinite(vals), vals, np.nan))
                entity_paths.append(p)
    for i, rs in enumerate(series.runs):
        r = esc(rs.run)
        w = line_width(i, 1.2)
        for key, vals in (
            ("tracking_error", rs.tracking_error),
            ("momentum_linear", np.linalg.norm(rs.momentum[:, :3], axis=1)),
            ("momentum_angular", np.linalg.norm(rs.momentum[:, 3:], axis=1)),
        ):
            p = f"/plots/{key}/{r}"
            _series_style(rr, rec, p, rs.color, rs.label, w)
            _send_scalars(rr, rec, p, rs.time, vals)
            entity_paths.append(p)
    _log_contact_plots(rr, rec, series, entity_paths)


def _log_contact_plots(rr: Any, rec: Any, series: Series, entity_paths: list[str]) -> None:
    """Per contact: the normal force and ‖f_t‖/f_n of every run, μ as a grey line; per
    controller of a contact run: its cone violation."""
    order = {r.run: i for i, r in enumerate(series.runs)}
    mu_done: set[str] = set()
    for cs in series.contacts:
        c, r = esc(cs.contact), esc(cs.run)
        w = line_width(order.get(cs.run, 3), 1.2)
        for key, vals in (
            ("contact_normal", cs.normal),
            ("contact_friction", cs.friction_ratio),
            ("contact_slip", cs.slip),
            ("contact_lift", cs.lift),
        ):
            if vals is None:  # slip and lift: only from plants whose contacts can move (MuJoCo)
                continue
            p = f"/plots/{key}/{c}/{r}"
            _series_style(rr, rec, p, cs.color, cs.label, w)
            _send_scalars(rr, rec, p, cs.time, vals)
            entity_paths.append(p)
        if math.isfinite(cs.friction) and cs.contact not in mu_done:
            mu_done.add(cs.contact)
            p = f"/plots/contact_friction/{c}/mu"
            _series_style(rr, rec, p, LIMIT_COLOR, f"μ = {cs.friction:g}", width=1.0)
            _send_scalars(rr, rec, p, cs.time, np.full(cs.time.shape, cs.friction))
            entity_paths.append(p)
    for i, ctl in enumerate(series.controllers):
        if ctl.cone_violation is None:
            continue
        p = f"/plots/cone_violation/{esc(ctl.controller)}"
        _series_style(rr, rec, p, ctl.color, ctl.label, line_width(i, 1.2))
        _send_scalars(rr, rec, p, ctl.time, ctl.cone_violation)
        entity_paths.append(p)


# --------------------------------------------------------------------------------------------
# Blueprint


def _eye(lo: np.ndarray, hi: np.ndarray) -> tuple[list[float], list[float]]:
    """A camera position and look target that frame the box [lo, hi] (world, z up), seen from
    the +x side and above: the robots side by side along y are all in view."""
    c = 0.5 * (lo + hi)
    ext = hi - lo
    d = float(max(0.95 * max(ext[0], ext[1]), 1.2 * ext[2], 0.5))
    eye = c + np.array([d, -0.08 * d, 0.35 * d])
    return [float(x) for x in eye], [float(x) for x in c]


def build_blueprint(series: Series, scene: tuple[np.ndarray, np.ndarray] | None = None) -> Any:
    """The layout: the 3-D view and legend on the left, the time series in tabs on the right.
    ``scene``: the (lo, hi) corners of everything drawn in 3-D, to place the camera."""
    import rerun.blueprint as rrb

    def ts(key: str, origin: str | None = None, name: str | None = None) -> Any:
        title, unit = PANELS[key]
        return rrb.TimeSeriesView(
            origin=origin or f"/plots/{key}",
            name=name or (f"{title} [{unit}]" if unit != "-" else title),
            plot_legend=rrb.PlotLegend(corner="RightTop", visible=True),
        )

    main = [
        ts("force_ratio"),
        ts("force_angle"),
        ts("tracking_error"),
        ts("qp_iterations"),
        ts("solve_time"),
        ts("momentum_linear"),
        ts("momentum_angular"),
    ]
    torques = [
        ts(
            "torque",
            origin=f"/plots/torque/{esc(joint_label(series, j))}",
            name=f"τ {joint_label(series, j)} [N·m]",
        )
        for j in range(len(series.joint_labels))
    ]
    eye: dict[str, Any] = {}
    if scene is not None:
        pos, target = _eye(*scene)
        eye["eye_controls"] = rrb.EyeControls3D(position=pos, look_target=target, eye_up=[0, 0, 1])
    tabs = [rrb.Grid(*main, grid_columns=2, name="Forces, tracking, solver, momentum")]
    if torques:
        tabs.append(
            rrb.Grid(
                *torques,
                grid_columns=2 if len(torques) <= 8 else 3,
                name="Joint torques vs limits",
            )
        )
    contacts = contact_names(series)
    if contacts:
        views = []
        for c in contacts:
            views.append(
                ts(
                    "contact_normal",
                    origin=f"/plots/contact_normal/{esc(c)}",
                    name=f"{c}: normal force f_n [N]",
                )
            )
            views.append(
                ts(
                    "contact_friction",
                    origin=f"/plots/contact_friction/{esc(c)}",
                    name=f"{c}: ‖f_t‖ / f_n vs μ",
                )
            )
            if any(s.contact == c and s.slip is not None for s in series.contacts):
                views.append(
                    ts(
                        "contact_slip",
                        origin=f"/plots/contact_slip/{esc(c)}",
                        name=f"{c}: slip [m]",
                    )
                )
                views.append(
                    ts(
                        "contact_lift",
                        origin=f"/plots/contact_lift/{esc(c)}",
                        name=f"{c}: height [m]",
                    )
                )
        if any(s.cone_violation is not None for s in series.controllers):
            views.append(ts("cone_violation"))
        tabs.append(rrb.Grid(*views, grid_columns=2, name="Contact forces"))
    task_views = task_tab(series)
    if task_views is not None:
        tabs.append(task_views)
    left = rrb.Vertical(
        rrb.Spatial3DView(
            origin="/world",
            name="3-D: robots, end-effector paths, forces",
            line_grid=rrb.LineGrid3D(visible=True),
            **eye,
        ),
        rrb.TextDocumentView(origin="/legend", name="Legend"),
        row_shares=[4, 1],
    )
    return rrb.Blueprint(
        rrb.Horizontal(left, rrb.Tabs(*tabs, active_tab=0), column_shares=[1, 1]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        collapse_panels=False,
    )
