"""Read a wbc recording (MCAP, see :mod:`wbc.logs.recorder`) back into numpy arrays.

:func:`read_recording` walks and verifies the file (:mod:`wbc.logs.mcap_scan`: a finalized file
is verified completely, a file without footer is recovered up to the last complete chunk), decodes
the payloads in bulk (:mod:`wbc.logs.decoders`) and assembles them per run (:class:`RunData`):
every channel's arrays aligned on the run's steps. All messages of one step are in one chunk, so
every run's arrays of a recovered file hold the same steps.
"""

from __future__ import annotations

import math
import os
import pathlib
import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wbc.exceptions import InvalidRecordingError
from wbc.logs.decoders import (
    assemble_groups,
    decode_cdr_string,
    decode_flat,
    grouped_decode,
    parse_joint_state,
    parse_tf,
    protobuf_class,
)
from wbc.logs.mcap_scan import (
    SUPPORTED_FORMAT_VERSIONS,
    ChannelInfo,
    CorruptRecord,
    RecordingIndex,
    Scanner,
    scan_file,
)
from wbc.logs.samples import JointLimitInfo

__all__ = ["ContactInfo", "JointLimitInfo", "Recording", "RunData", "TaskChannel", "read_recording"]


@dataclass(frozen=True)
class ContactInfo:
    """One contact of a run (metadata record ``run/<run>/contacts``): its frame, the rows of its
    contact force (3 point, 6 surface / grasp), the friction coefficient μ (NaN: not recorded)
    and its rows ``start:stop`` in the stacked contact forces."""

    frame: str
    dim: int
    friction: float
    start: int
    stop: int


@dataclass(frozen=True)
class TaskChannel:
    """One task of a controller in a run (metadata record ``run/<run>/tasks/<controller>``): as
    declared (:class:`wbc.logs.samples.TaskInfo`), plus its rows ``start:stop`` in the stacked
    ``task_desired`` / ``task_achieved`` and its column ``index`` in ``task_tracking_error``."""

    name: str
    kind: str
    type: str
    level: int
    dim: int
    components: tuple[str, ...]
    units: tuple[str, ...]
    tracking_unit: str
    start: int
    stop: int
    index: int

    def unit(self, row: int) -> str:
        """The unit of row ``row`` (0-based within the task; ``""`` when not recorded)."""
        return self.units[row] if row < len(self.units) else ""


@dataclass
class RunData:
    """One run's arrays; N steps, time base = the steps' simulation times.

    ``controllers[name]`` holds "force_desired" (N,m), "force" (N,m), "tau", "tau_lower",
    "tau_upper" (N,k), "limits_hit_count" (N,), "limits_hit" (list of tuples), "iterations"
    (N,), "solve_time_s" (N,), "fallback", "damped", "driving" (N,) bool, "force_ratio",
    "force_angle_rad" (N,), "status" (list[str]), "contact_forces" (N, r) and
    "cone_violation" (N,). A step where a stream has no message (only possible in a damaged
    file) is NaN (floats) / False / "" there, and integer arrays become float arrays with NaN.

    Contacts: ``contacts`` lists them (:class:`ContactInfo`, empty for a run without contacts),
    ``plant["contact_forces"]`` is the simulator's stacked λ (N, r), r = the sum of the contact
    dims (r = 0 without contacts; NaN at steps that did not record it), and
    :meth:`contact_force` one contact's rows.

    Tasks: ``tasks[controller]`` lists a controller's tasks (:class:`TaskChannel`; no entry for a
    controller without declared tasks); its arrays hold "task_desired" and "task_achieved"
    (N, Σ dim) and "task_tracking_error" (N, number of tasks), shape (N, 0) without tasks, NaN at
    steps that did not record them; :meth:`task_series` gives one task's columns.

    Joint limits: ``joint_limits`` is what the plant checked (:class:`JointLimitInfo`, None when the
    run did not record it: every file written before these fields existed), and
    ``plant["joint_limit_violations"]``, ``"joint_limit_excess"`` (rad or m),
    ``"velocity_limit_violations"``, ``"velocity_limit_excess"`` (rad/s or m/s) are (N,) per
    step, NaN when not recorded.
    """

    name: str
    time: np.ndarray  # (N,) s: the plant's time_s (= log_time within 1 ns)
    log_time_ns: np.ndarray  # (N,) int64: the MCAP log_time of the steps
    plant: dict[str, np.ndarray]
    controllers: dict[str, dict[str, Any]]
    joint_names: list[str]
    joint_positions: np.ndarray
    joint_velocities: np.ndarray
    joint_efforts: np.ndarray
    link_names: list[str]
    link_parents: dict[str, str]
    link_translations: np.ndarray
    link_rotations_xyzw: np.ndarray
    summary: dict[str, str] = field(default_factory=dict)  # metadata "run/<run>/summary"
    completed: bool = False  # end_run was recorded
    contacts: list[ContactInfo] = field(default_factory=list)
    tasks: dict[str, list[TaskChannel]] = field(default_factory=dict)
    joint_limits: JointLimitInfo | None = None

    @property
    def n_steps(self) -> int:
        return int(self.time.shape[0])

    def contact_force(self, contact: str, controller: str | None = None) -> np.ndarray:
        """(N, dim) contact force of the contact at frame ``contact``: the simulator's (default)
        or the one ``controller``'s torques would produce."""
        for c in self.contacts:
            if c.frame == contact:
                lam = self.plant if controller is None else self.controllers[controller]
                return lam["contact_forces"][:, c.start : c.stop]
        raise KeyError(
            f"run {self.name!r} has no contact {contact!r}; contacts: {[c.frame for c in self.contacts]}"
        )

    def task_series(self, task: str, controller: str | None = None) -> dict[str, np.ndarray]:
        """One task's ``"desired"`` and ``"achieved"`` (N, dim) and ``"tracking_error"`` (N,)
        series, of ``controller`` (default: the only controller with tasks, else an error)."""
        if controller is None:
            if len(self.tasks) != 1:
                raise KeyError(
                    f"run {self.name!r}: name the controller, tasks are recorded for {sorted(self.tasks)}"
                )
            controller = next(iter(self.tasks))
        for t in self.tasks.get(controller, ()):
            if t.name == task:
                c = self.controllers[controller]
                return {
                    "desired": c["task_desired"][:, t.start : t.stop],
                    "achieved": c["task_achieved"][:, t.start : t.stop],
                    "tracking_error": c["task_tracking_error"][:, t.index],
                }
        raise KeyError(
            f"run {self.name!r} has no task {task!r} of {controller!r}; tasks: "
            f"{[t.name for t in self.tasks.get(controller, ())]}"
        )


@dataclass
class Recording:
    """A whole recording read back: the URDF, the metadata, every run's arrays, whether the file
    was complete (else what was recovered and why) and its index."""

    path: pathlib.Path
    urdf_text: str
    metadata: dict[str, dict[str, str]]
    runs: dict[str, RunData]
    complete: bool  # False: the file had no valid footer; complete chunks were recovered
    problem: str | None = None  # why it is not complete
    index: RecordingIndex | None = None


# --------------------------------------------------------------------------------------------
# Runs

_PLANT_FIELDS = (
    "time_s",
    "ee_position",
    "target_position",
    "tracking_error",
    "momentum",
    "kinetic_energy",
    "q",
    "v",
    "contact_forces",
    "contact_slip",
    "contact_lift",
)
_PLANT_WIDTH = {"ee_position": 3, "target_position": 3, "momentum": 6, "q": 0, "v": 0}


def _classify(ch: ChannelInfo) -> tuple[str, str, str | None] | None:
    """(run, stream, controller) of a wbc channel, else None."""
    md = ch.metadata
    if "wbc.run" in md and "wbc.stream" in md:
        return md["wbc.run"], md["wbc.stream"], md.get("wbc.controller")
    parts = ch.topic.split("/")
    if len(parts) == 3 and parts[0] == "" and parts[2] in ("tf", "joint_states", "plant"):
        return parts[1], parts[2], None
    if len(parts) == 4 and parts[0] == "" and parts[2] == "controllers":
        return parts[1], "controller", parts[3]
    return None


def _align(ref: np.ndarray, t: np.ndarray) -> np.ndarray | None:
    """Indices into t for each ref time (-1: missing); None when t == ref."""
    if t.shape == ref.shape and np.array_equal(t, ref):
        return None
    order = np.argsort(t, kind="stable")
    ts = t[order]
    pos = np.searchsorted(ts, ref)
    pos_c = np.minimum(pos, max(len(ts) - 1, 0))
    ok = (pos < len(ts)) & (ts[pos_c] == ref) if len(ts) else np.zeros(len(ref), bool)
    return np.where(ok, order[pos_c] if len(ts) else -1, -1)


def _take(a: np.ndarray, idx: np.ndarray | None) -> np.ndarray:
    if idx is None:
        return a
    miss = idx < 0
    if a.dtype == bool:
        out = a[np.maximum(idx, 0)] if len(a) else np.zeros(idx.shape + a.shape[1:], bool)
        out[miss] = False
        return out
    if len(a) == 0:
        return np.full(idx.shape + a.shape[1:], np.nan)
    out = a[np.maximum(idx, 0)].astype(np.float64)
    out[miss] = np.nan
    return out


def _take_list(a: list[Any], idx: np.ndarray | None, missing: Any) -> list[Any]:
    if idx is None:
        return a
    return [a[i] if i >= 0 else missing for i in idx]


def _contacts(md: dict[str, str] | None) -> list[ContactInfo]:
    """The contacts of a run from its ``run/<run>/contacts`` record (none: no contacts)."""
    if not md or "contacts" not in md:
        return []
    import json

    try:
        items = json.loads(md["contacts"])
        out = []
        start = 0
        for it in items:
            dim = int(it["dim"])
            if dim not in (3, 6):
                raise ValueError(f"dim {dim}")
            mu = it.get("friction")
            out.append(
                ContactInfo(str(it["frame"]), dim, math.nan if mu is None else float(mu), start, start + dim)
            )
            start += dim
    except (ValueError, TypeError, KeyError, RecursionError) as e:
        raise CorruptRecord(f"the contacts metadata is malformed: {e}") from e
    return out


def _tasks(md: dict[str, str] | None) -> list[TaskChannel]:
    """The tasks of one controller from its ``run/<run>/tasks/<controller>`` record."""
    if not md or "tasks" not in md:
        return []
    import json

    try:
        out = []
        start = 0
        for i, it in enumerate(json.loads(md["tasks"])):
            dim = int(it["dim"])
            if dim < 0:
                raise ValueError(f"dim {dim}")
            comps = tuple(str(x) for x in it.get("components") or ()) or tuple(str(r) for r in range(dim))
            out.append(
                TaskChannel(
                    name=str(it["name"]),
                    kind=str(it.get("kind", "")),
                    type=str(it.get("type", "")),
                    level=int(it.get("level", 0)),
                    dim=dim,
                    components=comps,
                    units=tuple(str(x) for x in it.get("units") or ()),
                    tracking_unit=str(it.get("tracking_unit", "")),
                    start=start,
                    stop=start + dim,
                    index=i,
                )
            )
            start += dim
    except (ValueError, TypeError, KeyError, AttributeError, RecursionError) as e:
        raise CorruptRecord(f"the tasks metadata is malformed: {e}") from e
    return out


def _joint_limits(md: dict[str, str] | None) -> JointLimitInfo | None:
    """What the plant checked, from the ``run/<run>/joint_limits`` record (None: not recorded)."""
    if not md or "position" not in md:
        return None
    import json

    def num(x: Any) -> float:
        return math.nan if x is None else float(x)

    try:
        pos = json.loads(md["position"])
        vel = json.loads(md.get("velocity", "[]"))
        return JointLimitInfo(
            position_joints=tuple(str(p["joint"]) for p in pos),
            lower=tuple(num(p["lower"]) for p in pos),
            upper=tuple(num(p["upper"]) for p in pos),
            velocity_joints=tuple(str(p["joint"]) for p in vel),
            velocity=tuple(num(p["limit"]) for p in vel),
            position_tolerance=float(md.get("position_tolerance", "nan")),
            velocity_tolerance=float(md.get("velocity_tolerance", "nan")),
        )
    except (ValueError, TypeError, KeyError, RecursionError) as e:
        raise CorruptRecord(f"the joint_limits metadata is malformed: {e}") from e


_LIMIT_FIELDS = (
    "joint_limit_violations",
    "joint_limit_excess",
    "velocity_limit_violations",
    "velocity_limit_excess",
)


def _contact_rows(a: Any, n: int, rows: int) -> np.ndarray:
    """Contact forces (n, rows): NaN where a step has none; (n, 0) for a run without contacts."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 2 and arr.shape == (n, rows):
        return arr
    out = np.full((n, rows), np.nan)
    if arr.ndim == 2 and arr.shape[0] == n and arr.shape[1] and rows:
        w = min(rows, arr.shape[1])
        out[:, :w] = arr[:, :w]
    return out


def _build_run(
    name: str,
    streams: dict[str, Any],
    sc: Scanner,
    schemas_by_ch: dict[int, Any],
    summary: dict[str, str] | None,
    contacts_md: dict[str, str] | None = None,
    tasks_md: dict[str, dict[str, str]] | None = None,
    limits_md: dict[str, str] | None = None,
) -> RunData:
    def times_of(cid: int) -> np.ndarray:
        return np.asarray(sc.times[cid], dtype=np.int64)

    base_cid = streams.get("plant") or streams.get("tf") or streams.get("joint_states")
    if base_cid is None:
        ref_ns = np.zeros(0, dtype=np.int64)
    else:
        ref_ns = times_of(base_cid)
        order = np.argsort(ref_ns, kind="stable")
        if not np.all(order == np.arange(len(order))):
            ref_ns = ref_ns[order]
    n = ref_ns.shape[0]
    time_s = ref_ns / 1e9
    contacts = _contacts(contacts_md)
    rows = sum(c.dim for c in contacts)
    tasks = {c: t for c, t in ((c, _tasks(md)) for c, md in (tasks_md or {}).items()) if t}
    limits = _joint_limits(limits_md)

    # plant
    plant: dict[str, np.ndarray] = {}
    cid = streams.get("plant")
    if cid is not None:
        cols = decode_flat(schemas_by_ch[cid], sc.datas[cid])
        idx = _align(ref_ns, times_of(cid))
        for f in _PLANT_FIELDS:
            if f not in cols:
                continue
            plant[f] = _take(np.asarray(cols[f], dtype=np.float64), idx)
        if limits is not None:
            for f in _LIMIT_FIELDS:
                if f in cols:
                    kind = np.int64 if f.endswith("violations") else np.float64
                    plant[f] = _take(np.asarray(cols[f], dtype=kind), idx)
    else:
        for f in _PLANT_FIELDS:
            w = _PLANT_WIDTH.get(f)
            plant[f] = np.full((n,) if w is None else (n, w), np.nan)
    plant["contact_forces"] = _contact_rows(plant.get("contact_forces", ()), n, rows)
    for f in _LIMIT_FIELDS:  # NaN when the run did not record them
        if f not in plant:
            plant[f] = np.full(n, np.nan)
    for f in ("contact_slip", "contact_lift"):  # per contact frame; NaN when the plant has none
        plant[f] = _contact_rows(plant.get(f, ()), n, len(contacts))
    plant_time = plant.pop("time_s", None)
    if (
        plant_time is not None
        and plant_time.shape == time_s.shape
        and np.all(np.abs(plant_time - time_s) <= 1e-9)
    ):
        time_s = plant_time  # the exact values the simulator wrote

    # joint states
    joint_names: list[str] = []
    jp = jv = je = np.zeros((n, 0))
    cid = streams.get("joint_states")
    if cid is not None and sc.datas[cid]:
        groups = grouped_decode(sc.datas[cid], parse_joint_state)

        def remap_js(k0: tuple[str, ...], k: tuple[str, ...], v: np.ndarray) -> np.ndarray:
            nj0, nj1 = len(k0), len(k)
            row = np.full(3 * nj0, np.nan)
            pos = {nm: j for j, nm in enumerate(k)}
            for j, nm in enumerate(k0):
                if nm in pos:
                    row[[j, nj0 + j, 2 * nj0 + j]] = v[[pos[nm], nj1 + pos[nm], 2 * nj1 + pos[nm]]]
            return row

        k0, arr = assemble_groups(groups, len(sc.datas[cid]), lambda k: 3 * len(k), remap_js)
        joint_names = list(k0)
        nj = len(joint_names)
        arr = _take(arr, _align(ref_ns, times_of(cid)))
        jp, jv, je = arr[:, :nj], arr[:, nj : 2 * nj], arr[:, 2 * nj :]

    # link transforms
    link_names: list[str] = []
    link_parents: dict[str, str] = {}
    lt = np.zeros((n, 0, 3))
    lr = np.zeros((n, 0, 4))
    cid = streams.get("tf")
    if cid is not None and sc.datas[cid]:
        groups = grouped_decode(sc.datas[cid], parse_tf)

        def remap_tf(k0: tuple[str, ...], k: tuple[str, ...], v: np.ndarray) -> np.ndarray:
            m0, m1 = len(k0) // 2, len(k) // 2
            row = np.full((m0, 7), np.nan)
            pos = {c: j for j, c in enumerate(k[m1:])}
            v = v.reshape(m1, 7)
            for j, c in enumerate(k0[m0:]):
                if c in pos:
                    row[j] = v[pos[c]]
            return row.reshape(-1)

        k0, arr = assemble_groups(groups, len(sc.datas[cid]), lambda k: 7 * (len(k) // 2), remap_tf)
        nl = len(k0) // 2
        link_names = list(k0[nl:])
        link_parents = dict(zip(k0[nl:], k0[:nl], strict=True))
        arr = _take(arr, _align(ref_ns, times_of(cid))).reshape(n, nl, 7)
        lt, lr = arr[:, :, :3], arr[:, :, 3:]

    # controllers
    controllers: dict[str, dict[str, Any]] = {}
    for cname, ccid in streams.get("controllers", {}).items():
        cls = schemas_by_ch[ccid]
        datas = sc.datas[ccid]
        k = len(datas)
        dec = decode_flat(cls, datas)
        idx = _align(ref_ns, times_of(ccid))
        c: dict[str, Any] = {}
        for f in ("force_desired", "force", "tau", "tau_lower", "tau_upper"):
            c[f] = _take(dec[f] if f in dec else np.zeros((k, 0)), idx)
        lims = dec.get("limits_hit", [()] * k)
        c["limits_hit_count"] = _take(np.asarray([len(x) for x in lims], dtype=np.int64), idx)
        c["limits_hit"] = _take_list(lims, idx, ())
        c["iterations"] = _take(np.asarray(dec.get("iterations", [0] * k), np.int64), idx)
        for f in ("solve_time_s", "force_ratio", "force_angle_rad"):
            c[f] = _take(np.asarray(dec.get(f, [math.nan] * k), np.float64), idx)
        for f in ("fallback", "damped", "driving"):
            c[f] = _take(np.asarray(dec.get(f, [False] * k), dtype=bool), idx)
        c["status"] = _take_list(list(dec.get("status", [""] * k)), idx, "")
        lam = dec.get("contact_forces")
        c["contact_forces"] = _contact_rows(_take(lam, idx) if lam is not None else (), n, rows)
        cone = dec.get("cone_violation")
        c["cone_violation"] = _take(np.asarray(cone, np.float64), idx) if cone is not None else np.zeros(n)
        ctasks = tasks.get(cname, [])
        trows = sum(t.dim for t in ctasks)
        for f, width in (
            ("task_desired", trows),
            ("task_achieved", trows),
            ("task_tracking_error", len(ctasks)),
        ):
            col = dec.get(f)
            c[f] = _contact_rows(_take(col, idx) if col is not None and width else (), n, width)
        controllers[cname] = c

    summary = summary or {}
    return RunData(
        name=name,
        time=time_s,
        log_time_ns=ref_ns,
        plant=plant,
        controllers=controllers,
        joint_names=joint_names,
        joint_positions=jp,
        joint_velocities=jv,
        joint_efforts=je,
        link_names=link_names,
        link_parents=link_parents,
        link_translations=lt,
        link_rotations_xyzw=lr,
        summary=dict(summary),
        completed=summary.get("wbc.completed") == "true",
        contacts=contacts,
        tasks=tasks,
        joint_limits=limits,
    )


def read_recording(path: str | os.PathLike[str]) -> Recording:
    """Read a wbc recording into numpy arrays (see :class:`RunData`).

    Raises InvalidRecordingError (with the reason) for a file that is not MCAP, is damaged, is
    not a wbc recording, or is so short that nothing of it can be recovered. A file whose end is
    missing (killed writer) is recovered: ``complete`` is False and ``problem`` says where it
    ends.
    """
    sc, idx = scan_file(path, keep_messages=True)
    p = idx.path
    try:
        return _assemble(sc, idx)
    except CorruptRecord as e:
        raise InvalidRecordingError(f"{str(p)!r} is not a readable recording: {e}") from e
    except InvalidRecordingError:
        raise
    except (struct.error, IndexError, ValueError, TypeError, KeyError, OverflowError) as e:
        raise InvalidRecordingError(
            f"{str(p)!r} is not a readable recording: malformed message ({type(e).__name__}: {e})"
        ) from e


def _assemble(sc: Scanner, idx: RecordingIndex) -> Recording:
    p = idx.path
    info = idx.metadata.get("wbc.recording", {})
    fv = info.get("format_version")
    if fv is not None and fv not in SUPPORTED_FORMAT_VERSIONS:
        raise InvalidRecordingError(
            f"{str(p)!r} has recording format_version {fv!r}; this wbc reads "
            f"{', '.join(SUPPORTED_FORMAT_VERSIONS)}"
        )
    urdf = None
    runs_streams: dict[str, dict[str, Any]] = {}
    schemas_by_ch: dict[int, Any] = {}
    class_cache: dict[tuple[bytes, str], Any] = {}
    for cid, ch in sc.channels.items():
        if ch.topic == "/robot_description":
            for d in sc.datas[cid]:
                urdf = decode_cdr_string(bytes(d))
            continue
        cl = _classify(ch)
        if cl is None:
            continue
        run, stream, ctrl = cl
        st = runs_streams.setdefault(run, {})
        if stream in ("plant", "controller"):
            if ch.message_encoding != "protobuf" or ch.schema_encoding != "protobuf":
                raise CorruptRecord(f"topic {ch.topic!r} is not protobuf")
            sdata = sc.schemas[ch.schema_id][2]
            key = (sdata, ch.schema_name)
            if key not in class_cache:
                class_cache[key] = protobuf_class(sdata, ch.schema_name)
            schemas_by_ch[cid] = class_cache[key]
        if stream == "controller":
            st.setdefault("controllers", {})[ctrl] = cid
        elif stream in ("tf", "joint_states", "plant"):
            st[stream] = cid
    if urdf is None:
        if not idx.complete:
            raise InvalidRecordingError(
                f"{str(p)!r} is truncated before its first complete chunk "
                f"({idx.problem}): nothing can be recovered"
            )
        raise InvalidRecordingError(
            f"{str(p)!r} is an MCAP file but not a wbc recording (no /robot_description message)"
        )
    end = idx.metadata.get("wbc.recording.end", {})
    order = [r for r in end.get("runs", "").split(",") if r in runs_streams]
    order += [r for r in runs_streams if r not in order]
    runs = {
        r: _build_run(
            r,
            runs_streams[r],
            sc,
            schemas_by_ch,
            idx.metadata.get(f"run/{r}/summary"),
            idx.metadata.get(f"run/{r}/contacts"),
            {
                name.rsplit("/", 1)[1]: md
                for name, md in idx.metadata.items()
                if name.startswith(f"run/{r}/tasks/") and name.count("/") == 3
            },
            idx.metadata.get(f"run/{r}/joint_limits"),
        )
        for r in order
    }
    return Recording(
        path=p,
        urdf_text=urdf,
        metadata=idx.metadata,
        runs=runs,
        complete=idx.complete,
        problem=idx.problem,
        index=idx,
    )
