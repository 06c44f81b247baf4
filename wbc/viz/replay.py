"""Turn a wbc recording (MCAP, :mod:`wbc.logs.recorder`) into a purpose-built Rerun view (.rrd).

``wbc replay LOG.mcap`` calls :func:`write_rrd` and then, on request, opens the native viewer
or serves the web viewer on 127.0.0.1 (:mod:`wbc.viz.viewer`). The series shown are extracted
once by :func:`wbc.viz.series.extract_series`; :mod:`wbc.viz.report` plots the same series with
matplotlib, in the same colours (:data:`wbc.viz.series.CONTROLLER_COLORS`); the robots' geometry
comes from :mod:`wbc.viz.urdf_visuals`.

What the .rrd holds (``docs/replay.md`` has the full description):

* ``/world/<run>``: one robot per run, side by side (or overlaid, ``layout="overlay"``), each
  tinted in the colour of the controller that drives it. The links form the entity tree
  ``/world/<run>/<root link>/<child link>/...``; each link entity holds its URDF visuals
  (static boxes / cylinders / spheres; meshes as ``mesh_<i>`` children, found and read by
  :mod:`wbc.viz.meshes`) and its recorded pose relative to its parent link
  (``Transform3D``, one row per step). ``/world/<run>/task/`` holds the end-effector path
  (``ee_path``, static), the end-effector (``ee``), the target (``target``, and ``target_path``
  when it moves), the desired and produced task force as arrows (``force_desired``, ``force``)
  and the run's name label (``label``).
* ``/plots/<panel>/<controller or run>``: the time series, one panel each, every controller in
  its own colour (see :data:`PANELS`).
* ``/plots/tasks/<run>/<controller>/<task>/<component>/{desired,achieved}`` and
  ``/plots/task_tracking/<controller>/<task>/<run>``: the per-task series of a controller that
  declared tasks (the whole-body controller), in a tab "Tasks" (:mod:`wbc.viz.task_views`).
* ``/legend``: a Markdown text: colours, arrow scale, where the series come from.

Everything that changes with time is sent column-wise (``rr.send_columns``) on the timeline
``sim_time`` (a duration: the recorded simulation time), one row per recorded step."""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
import time
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from wbc.exceptions import InvalidInputError, InvalidRecordingError, RecordingError
from wbc.util.outputs import check_output, create_output
from wbc.viz.meshes import MeshResolver, load_mesh, read_attachments
from wbc.viz.replay_plots import (
    build_blueprint,
    esc,
    log_plots,
    time_cols,
)
from wbc.viz.series import (
    APPLICATION_ID,
    DESIRED_FORCE_COLOR,
    TARGET_COLOR,
    RunSeries,
    Series,
    extract_series,
    load_recording,
    task_vectors,
)
from wbc.viz.task_views import log_task_plots
from wbc.viz.urdf_visuals import (
    Visual,
    finite_points,
    link_order,
    parse_urdf_visuals,
    world_points,
)

__all__ = ["ReplayResult", "build_blueprint", "default_rrd_path", "write_rrd"]

MAX_TIMELINE_S = 4.6e9
"""Largest |time| a run may have to be shown, s: Rerun's timeline is int64 nanoseconds (±9.2e9 s);
half of it leaves room for the offsets it adds."""
RERUN_FLUSH_TIMEOUT_S = 120.0
"""How long the encoder may take to hand over what was logged, s (a bound, not a wait)."""


# --------------------------------------------------------------------------------------------
# Writing the .rrd


@dataclass
class ReplayResult:
    """What :func:`write_rrd` wrote: the .rrd path, the runs and their step counts, the entity paths,
    the arrow scale (m per N), the layout and the runs' offsets, and the seconds it took."""

    rrd_path: pathlib.Path
    runs: list[str]
    steps: dict[str, int]
    entity_paths: list[str]
    force_scale_m_per_n: float
    layout: str
    offsets: dict[str, tuple[float, float, float]]
    seconds: float
    meshes_drawn: int = 0
    missing_meshes: list[str] = dataclasses.field(default_factory=list)
    mesh_search: str = ""


def default_rrd_path(log_path: str | os.PathLike[str]) -> pathlib.Path:
    """``LOG.rrd`` next to ``LOG.mcap``."""
    return pathlib.Path(log_path).with_suffix(".rrd")


def _nice_down(x: float) -> float:
    """Largest 1, 2 or 5 × 10^k not above ``x``."""
    if not (x > 0 and math.isfinite(x)):
        return 0.01
    e = math.floor(math.log10(x))
    for mant in (5.0, 2.0, 1.0):
        if mant * 10.0**e <= x * (1 + 1e-12):
            return mant * 10.0**e
    return 10.0 ** (e - 1) * 5.0  # pragma: no cover


def _tint(ctrl: tuple[int, int, int], rgba: tuple[float, ...] | None) -> tuple[int, int, int]:
    """The controller colour, lightened or darkened by the URDF material's lightness (the hue
    stays the controller's; the robot's parts stay distinguishable)."""
    if rgba is None:
        return ctrl
    lum = 0.2126 * float(rgba[0]) + 0.7152 * float(rgba[1]) + 0.0722 * float(rgba[2])
    k = 0.75 + 0.5 * (lum - 0.5)  # 0.5 (black material) .. 1.0 (white)
    return tuple(int(min(255, round(c * k + (255 - c) * max(lum - 0.8, 0.0)))) for c in ctrl)  # type: ignore[return-value]


def _link_paths(run: Any, prefix: str) -> dict[str, str]:
    names = list(run.link_names)
    paths: dict[str, str] = {}
    for i in link_order(names, run.link_parents):
        nm = names[i]
        parent = run.link_parents.get(nm)
        base = paths.get(parent, prefix)  # type: ignore[arg-type]
        paths[nm] = f"{base}/{esc(nm)}"
    return paths


def _layout(
    series: Series, recording: Any, visuals: Mapping[str, list[Visual]], layout: str
) -> tuple[dict[str, tuple[float, float, float]], np.ndarray, np.ndarray]:
    """Per-run offsets, and the bounding box (lo, hi) of one robot's motion."""
    pts = []
    for run in recording.runs.values():
        pts.append(finite_points(world_points(run, visuals)))
    for rs in series.runs:
        pts.append(finite_points(rs.ee_position))
        pts.append(finite_points(rs.target_position))
    allp = np.concatenate(pts) if pts else np.zeros((0, 3))
    if allp.shape[0] == 0:
        allp = np.zeros((1, 3))
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    ext = hi - lo
    offsets: dict[str, tuple[float, float, float]] = {}
    if layout == "overlay":
        for rs in series.runs:
            offsets[rs.run] = (0.0, 0.0, 0.0)
        return offsets, lo, hi
    axis = 1 if ext[1] <= ext[0] else 0  # side by side along the narrower horizontal axis
    size = float(max(ext.max(), 1e-3))
    spacing = float(ext[axis]) + max(0.3 * size, 0.2)
    nr = len(series.runs)
    for i, rs in enumerate(series.runs):
        o = [0.0, 0.0, 0.0]
        o[axis] = (i - (nr - 1) / 2.0) * spacing
        offsets[rs.run] = (o[0], o[1], o[2])
    return offsets, lo, hi


def _legend_markdown(
    series: Series, scale: float, layout: str, offsets: Mapping[str, Any], skipped: int
) -> str:
    lines = ["| colour | controller | its robot in 3-D |", "|---|---|---|"]
    names = {"generalized_transpose": "orange", "ideal": "blue", "qp": "bluish green"}
    for cs in series.controllers:
        runs = [r.run for r in series.runs if r.driver == cs.controller]
        where = ", ".join(f"`/world/{r}`" for r in runs) or "(drives no run)"
        colour = names.get(cs.controller, "rgb" + str(cs.color))
        lines.append(f"| {colour} | `{cs.controller}` | {where} |")
    lines += [
        "",
        f"**Arrows** at the end effector: light grey = desired force F_desired, controller "
        f"colour = produced force F (of the run's driving controller); "
        f"**1 N = {scale:g} m**. Red sphere = target; line = end-effector path.",
        "",
        _layout_sentence(layout, offsets),
        "",
        "Plots: a controller's series come from the run it drives (closed loop); a "
        "controller that drives no run is shown along the first run that evaluated it.",
    ]
    if skipped:
        lines += [
            "",
            f"{skipped} mesh visual(s) of the URDF are not drawn (file not found: see the replay's "
            "message; `wbc replay --package-path DIR`, or record with `--embed-meshes`); their links "
            "keep their primitive shapes, or show their frame.",
        ]
    return "\n".join(lines) + "\n"


def _layout_sentence(layout: str, offsets: Mapping[str, Sequence[float]]) -> str:
    if layout == "overlay" or len(offsets) < 2:
        return "Robots at their recorded poses (overlaid)."
    shifts = ", ".join(f"{r} {'/'.join(f'{x:+.2f}' for x in o)}" for r, o in offsets.items())
    return f"Robots side by side, shifted for display only (x/y/z offsets in m: {shifts})."


def write_rrd(
    source: Any,
    out: str | os.PathLike[str] | None = None,
    *,
    layout: str = "side_by_side",
    force_scale: float | None = None,
    application_id: str = APPLICATION_ID,
    replace: bool = False,
    package_paths: Sequence[str | os.PathLike[str]] = (),
) -> ReplayResult:
    """Write the Rerun view of a recording (a path or a :class:`wbc.logs.reader.Recording`).

    Args:
        source: the recording (path to the MCAP file, or an already read Recording).
        out: the .rrd path (default: next to the log, :func:`default_rrd_path`).
        layout: ``"side_by_side"`` (one robot per run, offset sideways: default) or
            ``"overlay"`` (all robots at their recorded poses).
        force_scale: arrow length per newton, m/N. Default: the largest 1-2-5 value that keeps
            the largest desired force at most a quarter of the robot's extent.
        package_paths: folders searched for the URDF's mesh files before the others
            (:class:`wbc.viz.meshes.MeshResolver`); the recording's own attachments come first.
            A mesh found nowhere is listed in ``missing_meshes`` and its link keeps its primitive
            shapes, or shows its frame when it has none.
        replace: an existing ``out`` may be replaced (``--force``); the default name is never an
            existing file (``LOG-2.rrd``, ``-3``, … when ``LOG.rrd`` exists), and the recording
            itself never.

    The view is encoded in memory by Rerun (a binary stream) and written by this function into
    ``<out>.partial`` (:mod:`wbc.util.outputs`), renamed to ``out`` when complete: a write error
    (disk full) is reported at once and leaves no file, instead of Rerun's file sink hanging.

    Raises:
        OutputError: ``out`` exists (without ``replace``), is the recording, a directory or a
            device.
        InvalidRecordingError: times the Rerun timeline cannot hold (beyond ±4.6e9 s).
        RecordingError: a write failed.
    """
    import rerun as rr

    t0 = time.perf_counter()
    if layout not in ("side_by_side", "overlay"):
        raise InvalidInputError(f"layout must be 'side_by_side' or 'overlay', got {layout!r}")
    if force_scale is not None and not (force_scale > 0 and math.isfinite(force_scale)):
        raise InvalidInputError(f"force_scale must be a positive number of m/N, got {force_scale!r}")
    recording = load_recording(source)
    unique = out is None
    if out is None:
        if recording.path is None:
            raise InvalidInputError("give the .rrd path (the recording has no file path)")
        out = default_rrd_path(recording.path)
    out = check_output(
        out,
        replace=replace or unique,
        inputs=[recording.path],
        what="Rerun view",
        force_hint="pass --force to replace it",
    )

    series = extract_series(recording)
    visuals = parse_urdf_visuals(recording.urdf_text or "<robot/>")
    offsets, lo, hi = _layout(series, recording, visuals, layout)
    size = float(max((hi - lo).max(), 1e-3))
    fmax = 0.0
    for rs in series.runs:
        v = task_vectors(rs.force_desired, series.force_axes)
        if v.size:
            nv = np.linalg.norm(v, axis=1)
            nv = nv[np.isfinite(nv)]
            if nv.size:
                fmax = max(fmax, float(nv.max()))
    scale = force_scale if force_scale is not None else (_nice_down(0.25 * size / fmax) if fmax > 0 else 0.01)

    for rs in series.runs:
        t = rs.time[np.isfinite(rs.time)]
        if t.size and float(np.abs(t).max()) > MAX_TIMELINE_S:
            raise InvalidRecordingError(
                f"run {rs.run!r} has times up to {float(np.abs(t).max()):.3g} s; the Rerun timeline "
                f"holds at most ±{MAX_TIMELINE_S:.2g} s (int64 nanoseconds with margin)"
            )

    urdf_md = recording.metadata.get("urdf", {}) if isinstance(recording.metadata, Mapping) else {}
    resolver = MeshResolver(
        urdf_path=pathlib.Path(urdf_md["path"]) if urdf_md.get("path") else None,
        package_paths=tuple(pathlib.Path(p) for p in package_paths),
        attachments=read_attachments(recording.path),
        recording_path=pathlib.Path(recording.path) if recording.path else None,
    )
    meshes = _Meshes(resolver)
    rec = rr.RecordingStream(application_id, recording_id=str(uuid.uuid4()))
    entity_paths: list[str] = []
    skipped = 0
    pending = create_output(out, replace=replace, unique=unique, inputs=[recording.path], what="Rerun view")
    stream = rec.binary_stream()

    def drain() -> None:
        data = stream.read(flush=True, flush_timeout_sec=RERUN_FLUSH_TIMEOUT_S)
        if data:
            pending.file.write(data)

    try:
        offs = np.asarray(list(offsets.values()) or [(0.0, 0.0, 0.0)])
        scene = (lo + offs.min(axis=0), hi + offs.max(axis=0))
        rec.send_blueprint(build_blueprint(series, scene), make_active=False, make_default=True)
        name = recording.metadata.get("scenario", {}).get("name") or pathlib.Path(recording.path or out).stem
        rec.send_recording_name(f"{name} ({pathlib.Path(recording.path or out).name})")
        rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for run in recording.runs.values():
            rs = next(r for r in series.runs if r.run == run.name)
            skipped += _log_run(
                rr,
                rec,
                run,
                rs,
                series,
                visuals,
                offsets[run.name],
                scale,
                size,
                entity_paths,
                meshes,
            )
        log_plots(rr, rec, series, entity_paths)
        log_task_plots(rr, rec, series, entity_paths)
        rec.log(
            "/legend",
            rr.TextDocument(
                _legend_markdown(series, scale, layout, offsets, skipped),
                media_type=rr.MediaType.MARKDOWN,
            ),
            static=True,
        )
        entity_paths.append("/legend")
        drain()
        rec.disconnect()
        out = pending.commit()
    except OSError as e:
        pending.discard()
        raise RecordingError(f"writing {str(out)!r} failed: {e.strerror or e}") from e
    except BaseException:
        pending.discard()
        raise
    return ReplayResult(
        rrd_path=out,
        runs=[r.run for r in series.runs],
        steps={r.run: int(r.time.shape[0]) for r in series.runs},
        entity_paths=entity_paths,
        force_scale_m_per_n=scale,
        layout=layout,
        offsets=offsets,
        seconds=time.perf_counter() - t0,
        meshes_drawn=meshes.drawn,
        missing_meshes=list(meshes.missing),
        mesh_search=resolver.search_description() if meshes.missing else "",
    )


class _Meshes:
    """The mesh files of one replay: each resolved and loaded once, the missing ones named once."""

    def __init__(self, resolver: MeshResolver):
        self.resolver = resolver
        self.missing: list[str] = []
        self.drawn = 0

    def get(self, v: Visual) -> Any:
        if not v.filename or v.filename in self.missing:
            return None
        found = self.resolver.find(v.filename)
        mesh = load_mesh(v.filename, found, v.scale) if found is not None else None
        if mesh is None:
            self.missing.append(v.filename)
        return mesh


def _log_run(
    rr: Any,
    rec: Any,
    run: Any,
    rs: RunSeries,
    series: Series,
    visuals: Mapping[str, list[Visual]],
    offset: tuple[float, float, float],
    scale: float,
    size: float,
    entity_paths: list[str],
    meshes: _Meshes | None = None,
) -> int:
    """Robot, task and arrows of one run. Returns the number of visuals not drawn."""
    base = f"/world/{esc(run.name)}"
    color = rs.color
    n = run.n_steps
    times = time_cols(rr, rs.time)
    rec.log(base, rr.Transform3D(translation=offset), static=True)
    entity_paths.append(base)

    skipped = 0
    paths = _link_paths(run, base)
    root_names = {p.split("/")[3] for p in paths.values()}
    task_name = "task"
    while task_name in root_names:
        task_name = "_" + task_name
    tr = np.array(run.link_translations, dtype=np.float64)
    ro = np.array(run.link_rotations_xyzw, dtype=np.float64)
    bad = ~(np.isfinite(tr).all(axis=-1) & np.isfinite(ro).all(axis=-1))  # damaged files only
    if bad.any():
        tr[bad] = 0.0
        ro[bad] = (0.0, 0.0, 0.0, 1.0)
    for i, nm in enumerate(run.link_names):
        path = paths[nm]
        if n:
            rec.send_columns(
                path,
                indexes=times,
                columns=rr.Transform3D.columns(translation=tr[:, i], quaternion=ro[:, i]),
            )
        entity_paths.append(path)
        boxes, cyls, sph = [], [], []
        drawn = 0
        for j, v in enumerate(visuals.get(nm, ())):
            if v.kind == "box":
                boxes.append(v)
            elif v.kind == "cylinder":
                cyls.append(v)
            elif v.kind == "sphere":
                sph.append(v)
            elif v.kind == "mesh" and meshes is not None and (mesh := meshes.get(v)) is not None:
                mpath = f"{path}/mesh_{j}"
                rec.log(
                    mpath,
                    rr.Transform3D(translation=v.xyz, quaternion=v.xyzw),
                    static=True,
                )
                rec.log(
                    mpath,
                    rr.Mesh3D(
                        vertex_positions=mesh.vertices,
                        triangle_indices=mesh.triangles,
                        albedo_factor=_tint(color, v.rgba),
                    ),
                    static=True,
                )
                entity_paths.append(mpath)
                meshes.drawn += 1
                drawn += 1
            else:
                skipped += 1
        drawn += len(boxes) + len(cyls) + len(sph)
        if not drawn and visuals.get(nm):  # every visual missing: the link's frame instead
            rec.log(path, rr.TransformAxes3D(axis_length=0.05 * max(size, 1.0)), static=True)
        solid = rr.components.FillMode.Solid
        if boxes:
            rec.log(
                path,
                rr.Boxes3D(
                    half_sizes=[[s / 2 for s in v.size] for v in boxes],
                    centers=[v.xyz for v in boxes],
                    quaternions=[v.xyzw for v in boxes],
                    colors=[_tint(color, v.rgba) for v in boxes],
                    fill_mode=solid,
                ),
                static=True,
            )
        if cyls:
            rec.log(
                path,
                rr.Cylinders3D(
                    lengths=[v.size[1] for v in cyls],
                    radii=[v.size[0] for v in cyls],
                    centers=[v.xyz for v in cyls],
                    quaternions=[v.xyzw for v in cyls],
                    colors=[_tint(color, v.rgba) for v in cyls],
                    fill_mode=solid,
                ),
                static=True,
            )
        if sph:
            rec.log(
                path,
                rr.Ellipsoids3D(
                    half_sizes=[[v.size[0]] * 3 for v in sph],
                    centers=[v.xyz for v in sph],
                    quaternions=[v.xyzw for v in sph],
                    colors=[_tint(color, v.rgba) for v in sph],
                    fill_mode=solid,
                ),
                static=True,
            )

    task = f"{base}/{task_name}"
    ee = rs.ee_position
    good = np.isfinite(ee).all(axis=1)
    radius = 0.004 * max(size, 1.0)  # of lines and points, m
    rec.log(
        f"{task}/ee_path",
        rr.LineStrips3D([ee[good]], colors=[color], radii=[radius * 0.5]),
        static=True,
    )
    rec.log(
        f"{task}/ee",
        rr.Points3D.from_fields(colors=[color], radii=[radius * 2.5]),
        static=True,
    )
    rec.send_columns(f"{task}/ee", indexes=times, columns=rr.Points3D.columns(positions=ee))
    tgt = rs.target_position
    tgood = tgt[np.isfinite(tgt).all(axis=1)]
    rec.log(
        f"{task}/target",
        rr.Points3D.from_fields(colors=[TARGET_COLOR], radii=[radius * 3]),
        static=True,
    )
    rec.send_columns(f"{task}/target", indexes=times, columns=rr.Points3D.columns(positions=tgt))
    moving = tgood.shape[0] > 1 and float(np.ptp(tgood, axis=0).max()) > 1e-9
    if moving:
        rec.log(
            f"{task}/target_path",
            rr.LineStrips3D([tgood], colors=[TARGET_COLOR], radii=[radius * 0.3]),
            static=True,
        )
        entity_paths.append(f"{task}/target_path")
    vd = task_vectors(rs.force_desired, series.force_axes) * scale
    vf = task_vectors(rs.force, series.force_axes) * scale
    rec.log(
        f"{task}/force_desired",
        rr.Arrows3D.from_fields(colors=[DESIRED_FORCE_COLOR], radii=[radius * 1.2]),
        static=True,
    )
    rec.send_columns(
        f"{task}/force_desired",
        indexes=times,
        columns=rr.Arrows3D.columns(origins=ee, vectors=vd),
    )
    rec.log(
        f"{task}/force",
        rr.Arrows3D.from_fields(colors=[color], radii=[radius * 2.0]),
        static=True,
    )
    rec.send_columns(
        f"{task}/force",
        indexes=times,
        columns=rr.Arrows3D.columns(origins=ee, vectors=vf),
    )
    top = np.asarray([0.0, 0.0, 0.0])
    pts = finite_points(world_points(run, visuals, max_steps=1))
    if pts.shape[0]:
        top = np.array(
            [
                pts[:, 0].mean(),
                pts[:, 1].mean(),
                pts[:, 2].max() + 0.1 * (pts[:, 2].max() - pts[:, 2].min() + 0.5),
            ]
        )
    rec.log(
        f"{task}/label",
        rr.Points3D(
            [top],
            colors=[color],
            radii=[radius * 0.5],
            labels=[rs.label],
            show_labels=True,
        ),
        static=True,
    )
    entity_paths += [f"{task}/{x}" for x in ("ee_path", "ee", "target", "force_desired", "force", "label")]
    return skipped
