"""``wbc report``: a recording turned into a self-contained folder for people who read.

The folder holds ``report.md`` (scenario, metrics table per controller, the plots with
captions), ``metrics.csv`` (the same table) and PNG plots (matplotlib, no display needed) of the
series that ``wbc replay`` shows, in the same colours (:data:`wbc.viz.series.CONTROLLER_COLORS`)::

    <log>-report/
        report.md
        metrics.csv
        force_ratio.png  force_angle.png  tracking_error.png  torques.png
        qp_iterations.png  solve_time.png  momentum.png  ee_path.png
        contact_forces.png   (only when the runs have contacts)
        contact_motion.png   (only when the plant's contacts can slip and lift: MuJoCo)
        tasks.png            (only when a controller recorded per-task series: wholebody)

and, with per-task series, a table of each task's errors (:mod:`wbc.viz.task_views`).
"""

from __future__ import annotations

import csv
import html
import math
import os
import pathlib
import shutil
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from wbc.exceptions import InvalidInputError, OutputError, RecordingError
from wbc.util.outputs import PARTIAL_SUFFIX, check_output
from wbc.viz.report_plots import CONTACT_IMAGE, IMAGES, MOTION_IMAGE, write_images
from wbc.viz.series import (
    RunSeries,
    Series,
    extract_series,
    load_recording,
)
from wbc.viz.task_views import TASKS_IMAGE

__all__ = [
    "CONTACT_IMAGE",
    "IMAGES",
    "MOTION_IMAGE",
    "ReportResult",
    "compute_metrics",
    "default_report_dir",
    "write_report",
]


#: The PNG files of a report: name -> caption.
@dataclass
class ReportResult:
    directory: pathlib.Path
    markdown: pathlib.Path
    csv: pathlib.Path
    images: dict[str, pathlib.Path]
    metrics: list[dict[str, Any]]
    seconds: float


def default_report_dir(log_path: str | os.PathLike[str]) -> pathlib.Path:
    """``<log stem>-report`` next to the log."""
    p = pathlib.Path(log_path)
    return p.with_name(p.stem + "-report")


# --------------------------------------------------------------------------------------------
# Metrics


def _nan(f: Any, a: np.ndarray) -> float:
    a = np.asarray(a, dtype=np.float64)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return math.nan
    return float(f(a))


def _summary_float(summary: dict[str, str], key: str) -> float:
    try:
        return float(summary.get(key, "nan"))
    except ValueError:
        return math.nan


def compute_metrics(series: Series, recording: Any | None = None) -> list[dict[str, Any]]:
    """One row per controller: tracking (of the run it drives), force fidelity, torque limits,
    solver effort, momentum drift. Plant columns are NaN for a controller that drives no run."""
    rows = []
    for cs in series.controllers:
        rs: RunSeries | None = next((r for r in series.runs if r.run == cs.run), None)
        plant = rs if (rs is not None and cs.closed_loop) else None
        summary = {}
        if recording is not None and plant is not None and cs.run in recording.runs:
            summary = recording.runs[cs.run].summary or {}
        err = plant.tracking_error if plant is not None else np.full(1, np.nan)
        p_norm = np.linalg.norm(plant.momentum[:, :3], axis=1) if plant is not None else np.nan * err
        l_norm = np.linalg.norm(plant.momentum[:, 3:], axis=1) if plant is not None else np.nan * err
        fin = err[np.isfinite(err)]
        rows.append(
            {
                "controller": cs.controller,
                "run": cs.run + ("" if cs.closed_loop else " (not driving)"),
                "steps": int(cs.time.shape[0]),
                "final_error_m": float(fin[-1]) if fin.size else math.nan,
                "rms_error_m": _nan(lambda a: math.sqrt(float(np.mean(a * a))), err),
                "max_error_m": _nan(np.max, err),
                "settling_time_s": _summary_float(summary, "settling_time"),
                "force_ratio_mean": _nan(np.mean, cs.force_ratio),
                "force_ratio_min": _nan(np.min, cs.force_ratio),
                "force_ratio_max": _nan(np.max, cs.force_ratio),
                "angle_mean_deg": _nan(np.mean, cs.force_angle_deg),
                "angle_max_deg": _nan(np.max, cs.force_angle_deg),
                "limit_hit_steps": int(np.count_nonzero(np.nan_to_num(cs.limits_hit_count) > 0)),
                "fallback_steps": int(np.count_nonzero(cs.fallback)),
                "iterations_median": _nan(np.median, cs.iterations),
                "iterations_max": _nan(np.max, cs.iterations),
                "solve_median_us": _nan(np.median, cs.solve_time_s * 1e6),
                "solve_p99_us": _nan(lambda a: np.percentile(a, 99), cs.solve_time_s * 1e6),
                "momentum_linear_max": _nan(np.max, p_norm),
                "momentum_angular_max": _nan(np.max, l_norm),
            }
        )
    return rows


_COLUMNS = [  # key, header, format
    ("controller", "controller", "{}"),
    ("run", "run", "{}"),
    ("steps", "steps", "{}"),
    ("final_error_m", "final err (m)", "{:.4g}"),
    ("rms_error_m", "RMS err (m)", "{:.4g}"),
    ("max_error_m", "max err (m)", "{:.4g}"),
    ("settling_time_s", "settle (s)", "{:.3g}"),
    ("force_ratio_mean", "‖F‖/‖Fd‖ mean", "{:.4g}"),
    ("force_ratio_min", "min", "{:.4g}"),
    ("force_ratio_max", "max", "{:.4g}"),
    ("angle_mean_deg", "angle mean (°)", "{:.3g}"),
    ("angle_max_deg", "angle max (°)", "{:.3g}"),
    ("limit_hit_steps", "limit-hit steps", "{}"),
    ("fallback_steps", "fallback steps", "{}"),
    ("iterations_median", "iter. median", "{:.3g}"),
    ("iterations_max", "iter. max", "{:.3g}"),
    ("solve_median_us", "solve median (µs)", "{:.3g}"),
    ("solve_p99_us", "solve p99 (µs)", "{:.3g}"),
    ("momentum_linear_max", "max ‖p‖", "{:.3g}"),
    ("momentum_angular_max", "max ‖L‖", "{:.3g}"),
]


def _fmt(v: Any, fmt: str) -> str:
    if isinstance(v, float) and math.isnan(v):
        return "-"
    return fmt.format(v)


def _markdown_table(rows: Sequence[dict[str, Any]]) -> str:
    head = "| " + " | ".join(h for _, h, _ in _COLUMNS) + " |"
    sep = "|" + "|".join("---" if k in ("controller", "run") else "---:" for k, _, _ in _COLUMNS) + "|"
    body = ["| " + " | ".join(_md_escape(_fmt(r[k], f)) for k, _, f in _COLUMNS) + " |" for r in rows]
    return "\n".join([head, sep, *body])


# --------------------------------------------------------------------------------------------
# Plots


_MD_SPECIAL = str.maketrans({c: "\\" + c for c in "\\`*[]|"})


def _md_escape(s: str) -> str:
    """Text from a recording (run and controller names, scenario fields: possibly foreign) as
    inert Markdown: HTML escaped (no ``<script>``), the Markdown characters of links, code,
    emphasis and tables backslash-escaped, control characters and newlines turned into spaces."""
    s = "".join(" " if (ord(c) < 32 or ord(c) == 127) else c for c in str(s))
    return html.escape(s, quote=True).translate(_MD_SPECIAL)


def _csv_cell(v: Any) -> Any:
    """A CSV cell that a spreadsheet never evaluates: text starting with ``=``, ``+``, ``-``,
    ``@``, a tab or a carriage return gets a leading apostrophe (numbers are left as they are)."""
    if isinstance(v, float) and math.isnan(v):
        return ""
    if isinstance(v, str) and v[:1] in ("=", "+", "-", "@", "\t", "\r"):
        return "'" + v
    return v


def _unique_dir(first: pathlib.Path) -> pathlib.Path:
    """Create and return ``first``, or ``first-2``, ``first-3``, … when it exists (``mkdir`` is
    exclusive: two reports started together get two folders)."""
    for i in range(1, 1000):
        d = first if i == 1 else first.with_name(f"{first.name}-{i}")
        try:
            d.mkdir(parents=i == 1)
            return d
        except FileExistsError:
            continue
        except OSError as e:
            raise OutputError(f"cannot create the report folder {str(d)!r}: {e.strerror or e}") from e
    raise OutputError(f"no free report folder name next to {str(first)!r}")


def write_report(
    source: Any, out_dir: str | os.PathLike[str] | None = None, *, replace: bool = False
) -> ReportResult:
    """Write the report folder of a recording (path or Recording); see the module docstring.

    Args:
        source: the recording.
        out_dir: the folder (default: ``<log>-report`` next to the log, or ``-2``, ``-3``, … when
            that exists). An existing folder may be used; its report files are never replaced
            unless ``replace`` (``--force``).
        replace: replace the report files of an existing folder.

    The files are written into a hidden staging folder inside the target (``.report-*.partial``)
    and moved to their names once all are complete: a reader never sees a half-written plot, and
    a failed report (disk full) leaves no file behind.

    Raises:
        OutputError: the folder holds a report and ``replace`` is false, or is not usable.
        RecordingError: a write failed (the message says why).
    """
    t0 = time.perf_counter()
    recording = load_recording(source)
    series = extract_series(recording)
    metrics = compute_metrics(series, recording)
    names = [f"{n}.png" for n in IMAGES] + ["metrics.csv", "report.md"]
    if series.contacts:
        names.append(f"{CONTACT_IMAGE[0]}.png")
    if series.tasks:
        names.append(f"{TASKS_IMAGE[0]}.png")
    inputs = [recording.path]
    created = False
    if out_dir is None:
        if recording.path is None:
            raise InvalidInputError("give the report folder (the recording has no file path)")
        first = default_report_dir(recording.path)
        check_output(first / "report.md", replace=True, inputs=inputs, what="report")
        directory = _unique_dir(first)
        created = True
    else:
        directory = pathlib.Path(out_dir)
        if os.path.lexists(directory) and not directory.is_dir():
            raise OutputError(f"cannot write the report to {str(directory)!r}: it is a file, not a folder")
        for n in names:  # every refusal before anything is created
            check_output(
                directory / n,
                replace=replace,
                inputs=inputs,
                what="report",
                force_hint="the folder already holds a report; pass --force to replace it",
            )
        if not directory.exists():
            try:
                directory.mkdir(parents=True)
            except OSError as e:
                raise OutputError(
                    f"cannot create the report folder {str(directory)!r}: {e.strerror or e}"
                ) from e
            created = True
    staging: pathlib.Path | None = None
    moved: list[pathlib.Path] = []
    try:
        staging = pathlib.Path(tempfile.mkdtemp(prefix=".report-", suffix=PARTIAL_SUFFIX, dir=directory))
        staged = write_images(staging, series)
        with open(staging / "metrics.csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow([k for k, _, _ in _COLUMNS])
            for r in metrics:
                w.writerow([_csv_cell(r[k]) for k, _, _ in _COLUMNS])
        (staging / "report.md").write_text(_markdown(recording, series, metrics, staged), encoding="utf-8")
        for f in sorted(staging.iterdir()):
            with open(f, "rb") as fh:
                os.fsync(fh.fileno())
        for f in sorted(staging.iterdir()):
            final = directory / f.name
            if replace:
                os.replace(f, final)
            else:
                try:
                    os.link(f, final)
                except FileExistsError:
                    raise OutputError(
                        f"{str(final)!r} was created by someone else while the report was written"
                    ) from None
                os.unlink(f)
            moved.append(final)
    except OSError as e:
        _undo(moved, directory if created else None)
        raise RecordingError(f"writing the report to {str(directory)!r} failed: {e.strerror or e}") from e
    except BaseException:
        _undo(moved, directory if created else None)
        raise
    finally:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
    images = {k: directory / p.name for k, p in staged.items()}
    return ReportResult(
        directory=directory,
        markdown=directory / "report.md",
        csv=directory / "metrics.csv",
        images=images,
        metrics=metrics,
        seconds=time.perf_counter() - t0,
    )


def _undo(moved: Sequence[pathlib.Path], created: pathlib.Path | None) -> None:
    """After a failed report: remove the files it had moved into place (new ones only, never an
    earlier report's: without ``replace`` nothing was replaced), and the folder it created."""
    for f in moved:
        try:
            f.unlink()
        except OSError:
            pass
    if created is not None:
        shutil.rmtree(created, ignore_errors=True)


def _task_table(series: Series) -> list[str]:
    """The report's per-task table: per run and task, ‖achieved − desired‖ (RMS, max) and the
    tracking error (RMS, final), from the recorded series."""

    def rms(a: np.ndarray) -> float:
        return _nan(lambda x: math.sqrt(float(np.mean(x * x))), a)

    def last(a: np.ndarray) -> float:
        fin = a[np.isfinite(a)]
        return float(fin[-1]) if fin.size else math.nan

    head = (
        "| run | controller | task | type | level | ‖achieved − desired‖ RMS | max | unit "
        "| tracking RMS | final | unit |"
    )
    lines = [
        "## Tasks",
        "",
        "Per task of the controller that recorded them, in every run (in a run another "
        "controller drives: what this one would have commanded there).",
        "",
        head,
        "|---|---|---|---|---:|---:|---:|---|---:|---:|---|",
    ]
    for tt in series.tasks:
        err = np.linalg.norm(tt.achieved - tt.desired, axis=1)
        cells = [
            tt.label,
            tt.controller,
            tt.task,
            tt.type,
            str(tt.level),
            _fmt(rms(err), "{:.4g}"),
            _fmt(_nan(np.max, err), "{:.4g}"),
            tt.unit or "-",
            _fmt(rms(tt.tracking_error), "{:.4g}"),
            _fmt(last(tt.tracking_error), "{:.4g}"),
            tt.tracking_unit or "-",
        ]
        lines.append("| " + " | ".join(_md_escape(c) for c in cells) + " |")
    return [*lines, ""]


def _markdown(
    recording: Any,
    series: Series,
    metrics: list[dict[str, Any]],
    images: dict[str, pathlib.Path],
) -> str:
    md = recording.metadata
    sc = md.get("scenario", {})
    params = md.get("parameters", {})
    name = sc.get("name") or pathlib.Path(recording.path).stem
    lines = [f"# Report: {_md_escape(name)}", ""]
    desc = None
    toml = sc.get("toml", "")
    for line in toml.splitlines():
        if line.strip().startswith("description"):
            desc = line.split("=", 1)[1].strip().strip('"')
            break
    if desc:
        lines += [_md_escape(desc), ""]
    facts = [
        ("recording", pathlib.Path(recording.path).name),
        (
            "complete",
            "yes" if recording.complete else f"no (recovered: {recording.problem})",
        ),
        ("robot", params.get("robot", "-")),
        ("time step", params.get("dt", "-") + " s"),
        ("duration", params.get("duration", "-") + " s"),
        (
            "runs (driving controller)",
            ", ".join(f"{r.run} ({r.driver})" for r in series.runs),
        ),
        ("steps", ", ".join(f"{r.run} {r.time.shape[0]}" for r in series.runs)),
        ("created", md.get("wbc.recording", {}).get("created_utc", "-")),
        ("git commit", md.get("git", {}).get("commit", "-")),
        (
            "versions",
            ", ".join(f"{k} {v}" for k, v in md.get("versions", {}).items()) or "-",
        ),
    ]
    lines += ["| | |", "|---|---|"] + [f"| {k} | {_md_escape(str(v))} |" for k, v in facts] + [""]
    lines += [
        "## Metrics per controller",
        "",
        "Tracking and momentum columns are those of the run the controller drives (closed "
        "loop); force, torque and solver columns are the controller's own outputs along "
        "that run. Also in `metrics.csv`.",
        "",
        _markdown_table(metrics),
        "",
    ]
    if series.tasks:
        lines += _task_table(series)
    lines += ["## Plots", ""]
    for key, path in images.items():
        caption = IMAGES.get(key) or {
            CONTACT_IMAGE[0]: CONTACT_IMAGE[1],
            MOTION_IMAGE[0]: MOTION_IMAGE[1],
            TASKS_IMAGE[0]: TASKS_IMAGE[1],
        }.get(key, "")
        lines += [
            f"### {key.replace('_', ' ')}",
            "",
            caption,
            "",
            f"![{key}]({path.name})",
            "",
        ]
    lines += [
        "---",
        "",
        "Colours: one per controller everywhere (also in `wbc replay`): "
        + ", ".join(f"{_md_escape(cs.controller)} = rgb{cs.color}" for cs in series.controllers)
        + ".",
        "",
    ]
    return "\n".join(lines)
