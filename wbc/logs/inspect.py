"""``wbc inspect LOG.mcap``: a human-readable summary of a recording, without decoding payloads.

Shows whether the file is complete (finalized) or was recovered from a killed writer, the
channels (topic, schema, encodings, message count, time range), the runs and their
controllers (and contacts, per-task series and checked joint limits, when a run has them), and
the metadata records (long values
shortened).
"""

from __future__ import annotations

import os
from collections import defaultdict

from wbc.logs.mcap_scan import RecordingIndex, scan_recording

__all__ = ["inspect_recording", "format_index"]

_MAX_VALUE = 100  # characters of a metadata value shown


def _fmt_bytes(n: int) -> str:
    x = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if x < 1024 or unit == "GiB":
            return f"{x:.0f} {unit}" if unit == "B" else f"{x:.1f} {unit}"
        x /= 1024
    return f"{n} B"


def _fmt_t(ns: int | None) -> str:
    return "-" if ns is None else f"{ns / 1e9:.3f}"


def _short(v: str) -> str:
    one = v.replace("\n", "\\n")
    if len(one) <= _MAX_VALUE:
        return one
    return f"{one[:_MAX_VALUE]}... ({len(v)} characters)"


def _run_of(topic: str, md: dict[str, str]) -> tuple[str, str] | None:
    if "wbc.run" in md:
        return md["wbc.run"], md.get("wbc.controller", "")
    parts = topic.split("/")
    if len(parts) >= 3 and parts[0] == "" and parts[1] != "robot_description":
        return parts[1], parts[3] if len(parts) == 4 and parts[2] == "controllers" else ""
    return None


def _contacts_line(md: dict[str, str] | None) -> str:
    """``frame (dim rows, μ = ...)`` per contact of a run's ``run/<run>/contacts`` record, plus
    where the contact forces are recorded."""
    if not md or "contacts" not in md:
        return ""
    import json

    try:
        items = json.loads(md["contacts"])
        parts = []
        for it in items:
            mu = it.get("friction")
            parts.append(
                f"{it['frame']} ({int(it['dim'])} rows" + (f", μ = {float(mu):g})" if mu is not None else ")")
            )
    except (ValueError, TypeError, KeyError, AttributeError, RecursionError):
        return f"(malformed record: {_short(md['contacts'])})"
    rows = md.get("rows", "?")
    return (
        ", ".join(parts) + f"; λ ({rows} rows) in PlantState.contact_forces, per controller "
        "ControllerStep.contact_forces and cone_violation"
    )


def _tasks_line(md: dict[str, str]) -> str:
    """``name (kind, dim rows)`` per task of a ``run/<run>/tasks/<controller>`` record."""
    import json

    try:
        parts = [f"{it['name']} ({it['kind']}, {int(it['dim'])} rows)" for it in json.loads(md["tasks"])]
    except (ValueError, TypeError, KeyError, AttributeError, RecursionError):
        return f"(malformed record: {_short(md.get('tasks', ''))})"
    return ", ".join(parts) + "; in ControllerStep.task_desired, task_achieved, task_tracking_error"


def _limits_line(md: dict[str, str]) -> str:
    """How many joints the plant checks, from a ``run/<run>/joint_limits`` record."""
    import json

    try:
        npos, nvel = len(json.loads(md["position"])), len(json.loads(md.get("velocity", "[]")))
    except (ValueError, TypeError, KeyError, RecursionError):
        return f"(malformed record: {_short(md.get('position', ''))})"
    return (
        f"{npos} position and {nvel} velocity limits checked (tolerance "
        f"{md.get('position_tolerance', '?')}, {md.get('velocity_tolerance', '?')}); violations in "
        "PlantState.joint_limit_violations, joint_limit_excess, velocity_limit_*"
    )


def format_index(idx: RecordingIndex) -> str:
    lines: list[str] = []
    lines.append(f"file:      {idx.path}  ({_fmt_bytes(idx.file_size)})")
    if idx.complete:
        lines.append("status:    complete (finalized: summary and footer present, CRCs verified)")
    else:
        lines.append(
            f"status:    RECOVERED - the file has no valid end ({idx.problem}); "
            f"{_fmt_bytes(idx.recovered_bytes)} of {_fmt_bytes(idx.file_size)} read, "
            "every complete chunk kept"
        )
    info = idx.metadata.get("wbc.recording", {})
    lines.append(
        f"format:    wbc recording format {info.get('format_version', '?')}; writer {idx.library or '?'}"
    )
    times = [c.first_log_time_ns for c in idx.channels.values() if c.first_log_time_ns is not None]
    ends = [c.last_log_time_ns for c in idx.channels.values() if c.last_log_time_ns is not None]
    if times:
        lines.append(
            f"time:      {_fmt_t(min(times))} s .. {_fmt_t(max(ends))} s of simulation "
            f"time (duration {(max(ends) - min(times)) / 1e9:.3f} s)"
        )
    lines.append(
        f"contents:  {idx.message_count} messages in {idx.chunk_count} chunks, "
        f"{len(idx.channels)} channels, {len(idx.metadata_records)} metadata records"
    )

    # runs
    runs: dict[str, dict[str, object]] = defaultdict(
        lambda: {"controllers": [], "steps": 0, "t0": None, "t1": None}
    )
    for ch in idx.channels.values():
        r = _run_of(ch.topic, ch.metadata)
        if r is None:
            continue
        run, ctrl = r
        d = runs[run]
        if ctrl:
            d["controllers"].append(ctrl)  # type: ignore[union-attr]
        if ch.topic.endswith("/plant"):
            d["steps"] = ch.message_count
            d["t0"], d["t1"] = ch.first_log_time_ns, ch.last_log_time_ns
    lines.append("")
    lines.append(f"runs ({len(runs)}):")
    if not runs:
        lines.append("  (none)")
    for run, d in runs.items():
        summ = idx.metadata.get(f"run/{run}/summary")
        if summ is None:
            state = "not ended (no summary record)"
        elif summ.get("wbc.completed") == "true":
            state = "completed"
        else:
            state = f"interrupted ({summ.get('wbc.end_reason', 'not ended')})"
        ctrls = ", ".join(d["controllers"]) or "-"  # type: ignore[arg-type]
        lines.append(
            f"  {run}: {d['steps']} steps, t = {_fmt_t(d['t0'])} .. {_fmt_t(d['t1'])} s,"
            f" {state}; controllers: {ctrls}"
        )
        contacts = _contacts_line(idx.metadata.get(f"run/{run}/contacts"))
        if contacts:
            lines.append(f"    contacts: {contacts}")
        for name, md in idx.metadata.items():
            if name.startswith(f"run/{run}/tasks/") and name.count("/") == 3:
                lines.append(f"    tasks of {name.rsplit('/', 1)[1]}: {_tasks_line(md)}")
        if f"run/{run}/joint_limits" in idx.metadata:
            lines.append(f"    joint limits: {_limits_line(idx.metadata[f'run/{run}/joint_limits'])}")

    # channels
    lines.append("")
    lines.append("channels:")
    rows = [("topic", "schema", "schema enc.", "msg enc.", "messages", "t0 [s]", "t1 [s]")]
    for ch in sorted(idx.channels.values(), key=lambda c: c.id):
        rows.append(
            (
                ch.topic,
                ch.schema_name or "-",
                ch.schema_encoding or "-",
                ch.message_encoding,
                str(ch.message_count),
                _fmt_t(ch.first_log_time_ns),
                _fmt_t(ch.last_log_time_ns),
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        cells = [c.ljust(w) if i < 4 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))]
        lines.append("  " + "  ".join(cells).rstrip())

    # metadata
    lines.append("")
    lines.append("metadata:")
    if not idx.metadata_records:
        lines.append("  (none)")
    for name, md in idx.metadata_records:
        lines.append(f"  [{name}]")
        for k, v in md.items():
            lines.append(f"    {k} = {_short(v)}")
    return "\n".join(lines) + "\n"


def inspect_recording(path: str | os.PathLike[str]) -> str:
    """Human-readable summary of the recording at ``path``. Raises
    :class:`~wbc.exceptions.InvalidRecordingError` for a file that is not a readable MCAP."""
    return format_index(scan_recording(path))
