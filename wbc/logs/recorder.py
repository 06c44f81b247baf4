"""Write closed-loop simulation runs to an MCAP file that other tools open without wbc.

This module knows nothing of the mathematics, only of records. One file holds the URDF and one
or several *runs* (for example ``wbc compare`` records the same scenario three times, once
driven by each controller). The layout, for a stranger (topic: schema, message encoding /
schema encoding):

* ``/robot_description``: ``std_msgs/msg/String``, cdr / ros2msg (the URDF, once);
* ``/<run>/tf``: ``foxglove.FrameTransforms``, protobuf / protobuf (URDF tree transforms);
* ``/<run>/joint_states``: ``sensor_msgs/msg/JointState``, cdr / ros2msg;
* ``/<run>/plant``: ``wbc.PlantState``, protobuf / protobuf;
* ``/<run>/controllers/<controller>``: ``wbc.ControllerStep``, protobuf / protobuf.

Message log_time and publish_time are the *simulation* time in nanoseconds; every run starts at
t = 0 so that runs line up on one timeline. The URDF is written once at log_time 0. See
``docs/recording.md`` for the metadata records and the crash-safety guarantees.

Usage::

    with Recorder("logs/run.mcap", urdf_text=urdf, metadata={"scenario": {...}}) as rec:
        rec.begin_run("qp", joint_names=names, controllers=["ideal", "qp"])
        for k in range(n):
            rec.write_step("qp", t, plant=PlantSample(...), links=[LinkPose(...), ...],
                           joint_positions=..., joint_velocities=..., joint_efforts=...,
                           controllers=[ControllerSample(...), ...])
        rec.end_run("qp", {"rms_error_m": "0.0012"})

Never clobbered, never half-written under its name: as every output of wbc
(:mod:`wbc.util.outputs`), an existing file at ``path`` is refused (:class:`~wbc.exceptions.OutputError`)
unless ``overwrite=True``; the data is written to ``<path>.partial``, created exclusively in the
target folder (``<path>.2.partial``, … when a killed run left one), and :meth:`Recorder.close`
gives the finalized file its name (a hard link that the kernel refuses when the name was taken
meanwhile, or with ``overwrite`` a rename). ``unique=True`` (default names of ``wbc run``) takes
``<stem>-2<suffix>``, ``-3``, … when the name is taken.

Crash safety: data is written in zstd-compressed chunks of at most ``chunk_size`` bytes that
span less than ``max_chunk_seconds`` of simulation time (and of wall-clock time); each chunk is
handed to the operating system as soon as it is complete, so a killed process (or a recorder
never closed) loses at most the last chunk in progress, and every complete chunk stays readable
in the ``.partial`` file (:attr:`Recorder.partial_path`; ``wbc inspect`` and ``wbc replay`` read
it). After a write error (disk full) the file keeps that name too. All messages of one step
always land in the same chunk. A KeyboardInterrupt (or any other exception) inside the ``with``
block finalizes the file (summary and footer) and gives it its name before it propagates; while
the recorder is open, SIGINT is deferred during the few microseconds in which the writer's
buffers are inconsistent, and while the file is committed."""

from __future__ import annotations

import datetime as _dt
import math
import os
import pathlib
import signal
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, IndexType, Writer

from wbc.exceptions import InvalidInputError, OutputError, RecordingError
from wbc.logs import schema as records_schema
from wbc.logs.encoders import (
    F8,
    ControllerEncoder,
    JointStateEncoder,
    TfEncoder,
    as_f8,
    cdr_string_message,
    encode_plant,
    frame_transforms_fds,
    pb_timestamp,
)
from wbc.logs.mcap_sink import MSG_OVERHEAD, MessageSink
from wbc.logs.run_metadata import (
    RESERVED_METADATA,
    check_contacts,
    check_name,
    check_str_dict,
    check_tasks,
    contacts_metadata,
    joint_limits_metadata,
    tasks_metadata,
)
from wbc.logs.samples import (
    FORMAT_VERSION,
    FRAME_TRANSFORMS_SCHEMA,
    JOINT_STATE_MSGDEF,
    JOINT_STATE_SCHEMA,
    STRING_MSGDEF,
    STRING_SCHEMA,
    TOPIC_ROBOT_DESCRIPTION,
    WORLD_FRAME,
    WRITER_NAME,
    ControllerSample,
    JointLimitInfo,
    LinkPose,
    LinkPoses,
    PlantSample,
    TaskInfo,
    topic_controller,
    topic_joint_states,
    topic_plant,
    topic_tf,
)
from wbc.util.outputs import PendingOutput, create_output

__all__ = ["Recorder"]


class _Run:
    __slots__ = (
        "name",
        "tf_ch",
        "js_ch",
        "plant_ch",
        "ctrl",
        "js_enc",
        "steps",
        "t_last_ns",
        "joint_names",
        "controllers",
        "tf_cache",
        "tf_key",
        "tf_enc",
        "tf_names",
        "contacts",
        "contact_rows",
        "tasks",
        "joint_limits",
    )

    def __init__(self, name: str):
        self.name = name
        self.steps = 0
        self.t_last_ns = -1
        self.tf_cache: dict[tuple[str, ...], TfEncoder] = {}
        self.tf_key: tuple[str, ...] | None = None
        self.tf_enc: TfEncoder | None = None
        self.tf_names: tuple[Any, Any] = (None, None)
        self.contacts: list[tuple[str, int, float | None]] = []
        self.contact_rows: int | None = None
        self.tasks: dict[str, list[TaskInfo]] = {}
        self.joint_limits: JointLimitInfo | None = None


def _now_utc() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


ATTACHMENT_MEDIA_TYPES = {
    ".stl": "model/stl",
    ".dae": "model/vnd.collada+xml",
    ".obj": "model/obj",
    ".glb": "model/gltf-binary",
    ".gltf": "model/gltf+json",
}


def attachment_media_type(name: str) -> str:
    """The media type of an attachment by its name's suffix (mesh files; else octet-stream)."""
    return ATTACHMENT_MEDIA_TYPES.get(pathlib.PurePosixPath(name).suffix.lower(), "application/octet-stream")


class Recorder:
    """Writes runs to an MCAP file. A context manager; see the module docstring.

    Args:
        path: output file. The data goes to ``<path>.partial`` (:attr:`partial_path`) until
            :meth:`close` gives it this name; a killed process leaves it there, readable. Its
            directory is created if needed. Raises :class:`RecordingError` at once when the file
            cannot be created, :class:`~wbc.exceptions.OutputError` (a ``RecordingError``) when
            ``path`` exists (without ``overwrite``) or is a directory, FIFO or device.
        urdf_text: the robot's URDF, written on ``/robot_description`` at log_time 0.
        metadata: static metadata, written as MCAP metadata records right away: name ->
            {key: value} (strings only), e.g. ``{"scenario": {"name": ..., "toml": ...}}``.
        chunk_size: upper bound of a chunk's uncompressed size in bytes (a single step larger
            than this gets a chunk of its own).
        max_chunk_seconds: a chunk spans less than this much simulation time, and is written at
            least this often in wall-clock time.
        attachments: files stored as MCAP attachments, name -> content (``wbc run
            --embed-meshes``: the URDF's mesh files under their URDF reference, media type by
            suffix), written before the first message.
        overwrite: an existing file at ``path`` is replaced when the recording is closed (it is
            left untouched until then).
        unique: ``path`` is a default name: when it is taken, ``<stem>-2<suffix>``, ``-3``, …
            (the name chosen is :attr:`path` after :meth:`close`).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        urdf_text: str,
        metadata: Mapping[str, Mapping[str, str]],
        chunk_size: int = 256 * 1024,
        max_chunk_seconds: float = 1.0,
        attachments: Mapping[str, bytes] | None = None,
        overwrite: bool = False,
        unique: bool = False,
    ):
        self.path = pathlib.Path(path)
        self._closed = True  # until the file is open
        self._failed = False  # a write raised: the data stays under the .partial name
        if not isinstance(urdf_text, str):
            raise InvalidInputError("urdf_text must be a str (the URDF XML)")
        if not isinstance(chunk_size, int) or chunk_size < 1024:
            raise InvalidInputError(f"chunk_size must be an int >= 1024 bytes, got {chunk_size!r}")
        if not (
            isinstance(max_chunk_seconds, (int, float))
            and max_chunk_seconds > 0
            and math.isfinite(max_chunk_seconds)
        ):
            raise InvalidInputError(f"max_chunk_seconds must be a positive number, got {max_chunk_seconds!r}")
        if not isinstance(metadata, Mapping):
            raise InvalidInputError("metadata must be a dict[str, dict[str, str]]")
        attachments = dict(attachments or {})
        for name, data in attachments.items():
            if not isinstance(name, str) or not name or not isinstance(data, (bytes, bytearray)):
                raise InvalidInputError(
                    f"attachments must map non-empty names to bytes, got {name!r}: {type(data).__name__}"
                )
        static_md: dict[str, dict[str, str]] = {}
        for name, md in metadata.items():
            if not isinstance(name, str) or not name:
                raise InvalidInputError(f"metadata names must be non-empty strings, got {name!r}")
            if name in RESERVED_METADATA:
                raise InvalidInputError(f"metadata name {name!r} is reserved for the recorder")
            static_md[name] = check_str_dict(f"metadata[{name!r}]", md)

        self._out: PendingOutput = create_output(
            self.path, replace=bool(overwrite), unique=bool(unique), what="recording"
        )
        self.path = self._out.final
        self._fh = self._out.file  # closed in close()
        assert self._fh is not None

        self._chunk_size = chunk_size
        self._max_chunk_ns = int(max_chunk_seconds * 1e9)
        self._max_chunk_wall = float(max_chunk_seconds)
        self._runs: dict[str, _Run] = {}
        self._run_order: list[str] = []
        self._ended: set[str] = set()
        self._completed: set[str] = set()
        self._chunk_bytes = 0
        self._chunk_t_min = 0
        self._chunk_t_max = 0
        self._chunk_wall = time.monotonic()
        self._critical = False
        self._closing = False
        self._pending_signal: tuple[int, Any] | None = None
        self._prev_sigint: Any = None
        self._sigint_installed = False
        self._created = _now_utc()

        try:
            self._writer = Writer(
                self._fh,
                chunk_size=1 << 62,  # chunks are closed by this class (size and time)
                compression=CompressionType.ZSTD,
                index_types=IndexType.ALL,
                enable_crcs=True,
                enable_data_crcs=True,
            )
            self._writer.start(profile="", library=f"{WRITER_NAME}/{FORMAT_VERSION} {LIBRARY_IDENTIFIER}")
            for name, md in static_md.items():
                self._writer.add_metadata(name, md)
            for name, data in attachments.items():
                self._writer.add_attachment(
                    create_time=0, log_time=0, name=name, media_type=attachment_media_type(name), data=data
                )
            self._announced = [
                n.split("/", 1)[1] for n in static_md if n.startswith("run/") and n.count("/") == 1
            ]
            self._writer.add_metadata("wbc.recording", self._recording_metadata())
            w = self._writer
            self._sink = MessageSink(w)
            self._schema_string = w.register_schema(STRING_SCHEMA, "ros2msg", STRING_MSGDEF.encode())
            self._schema_js = w.register_schema(JOINT_STATE_SCHEMA, "ros2msg", JOINT_STATE_MSGDEF.encode())
            self._schema_tf = w.register_schema(FRAME_TRANSFORMS_SCHEMA, "protobuf", frame_transforms_fds())
            self._schema_plant = w.register_schema(
                records_schema.PLANT_STATE, "protobuf", records_schema.FILE_DESCRIPTOR_SET
            )
            self._schema_ctrl = w.register_schema(
                records_schema.CONTROLLER_STEP, "protobuf", records_schema.FILE_DESCRIPTOR_SET
            )
            ch = w.register_channel(TOPIC_ROBOT_DESCRIPTION, "cdr", self._schema_string)
            data = cdr_string_message(urdf_text)
            w.add_message(ch, 0, data, 0, 0)
            self._chunk_bytes = len(data) + MSG_OVERHEAD
            self._flush_chunk()
        except BaseException as e:
            self._out.discard()  # nothing readable was written (disk full, Ctrl-C): leave no file
            if not isinstance(e, OSError):
                raise
            raise RecordingError(
                f"cannot write the recording {str(self._out.partial)!r}: {e.strerror or e}"
            ) from e
        self._closed = False
        self._install_sigint()

    @property
    def partial_path(self) -> pathlib.Path:
        """Where the data is written until :meth:`close` gives the file its name
        (``<path>.partial``); a killed process, or a write error, leaves it there."""
        return self._out.partial

    # ---- context manager

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        self._close(reason=None if exc_type is None else exc_type.__name__)

    # ---- SIGINT deferral

    def _install_sigint(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        try:
            prev = signal.getsignal(signal.SIGINT)
            if not callable(prev):  # SIG_IGN / SIG_DFL / None: nothing to defer
                return
            self._prev_sigint = prev
            signal.signal(signal.SIGINT, self._on_sigint)
            self._sigint_installed = True
        except (ValueError, OSError):
            pass

    def _restore_sigint(self) -> None:
        if not self._sigint_installed:
            return
        self._sigint_installed = False
        try:
            if signal.getsignal(signal.SIGINT) == self._on_sigint:
                signal.signal(signal.SIGINT, self._prev_sigint)
        except (ValueError, OSError):
            pass

    def _on_sigint(self, signum: int, frame: Any) -> None:
        if self._critical or self._closing:
            self._pending_signal = (signum, frame)
            return
        self._prev_sigint(signum, frame)

    def _leave_critical(self) -> None:
        self._critical = False
        if self._pending_signal is not None and not self._closing:
            signum, frame = self._pending_signal
            self._pending_signal = None
            self._prev_sigint(signum, frame)

    # ---- internals

    def _recording_metadata(self) -> dict[str, str]:
        return {
            "format_version": FORMAT_VERSION,
            "writer": f"{WRITER_NAME}/{FORMAT_VERSION} ({LIBRARY_IDENTIFIER})",
            "created_utc": self._created,
            # The runs announced at open (names of the "run/<run>" metadata records); the runs
            # actually recorded are listed in "wbc.recording.end" and visible in the topics.
            "runs": ",".join(self._announced),
            "time": "log_time = publish_time = simulation time in ns; every run starts at 0",
            "topics": "/robot_description, /<run>/tf, /<run>/joint_states, /<run>/plant, "
            "/<run>/controllers/<controller>",
            "world_frame": WORLD_FRAME,
        }

    def _end_metadata(self, reason: str | None) -> dict[str, str]:
        md = {
            "format_version": FORMAT_VERSION,
            "runs": ",".join(self._run_order),
            "completed_runs": ",".join(r for r in self._run_order if r in self._completed),
            "closed_utc": _now_utc(),
            "finalized": "true",
        }
        if reason:
            md["end_reason"] = reason
        return md

    def _flush_chunk(self) -> None:
        """Close the chunk in progress and hand it to the OS."""
        self._writer.flush()
        self._chunk_bytes = 0
        self._chunk_wall = time.monotonic()

    def _check_open(self) -> None:
        if self._closed:
            raise RecordingError(f"the recording {str(self.path)!r} is closed")

    def _get_run(self, run: str) -> _Run:
        st = self._runs.get(run)
        if st is None:
            if run in self._ended:
                raise RecordingError(f"run {run!r} has ended; start a run with a new name")
            self._check_open()
            raise RecordingError(
                f"run {run!r} was not begun (call begin_run first); active runs: {sorted(self._runs)}"
            )
        return st

    # ---- API

    def begin_run(
        self,
        run: str,
        *,
        joint_names: Sequence[str],
        controllers: Sequence[str],
        contacts: Sequence[tuple[str, int] | tuple[str, int, float | None]] = (),
        tasks: Mapping[str, Sequence[TaskInfo]] | None = None,
        joint_limits: JointLimitInfo | None = None,
    ) -> None:
        """Register the channels of a new run. ``joint_names``: the 1-DoF joints of the joint
        states, in the order of ``joint_positions``; ``controllers``: the controller names.

        ``contacts``: the run's contacts, in the order of the stacked contact forces λ, as
        ``(frame, dim)`` or ``(frame, dim, friction)``: frame name, rows of the contact force
        (3 for a point contact, 6 for surface / grasp) and the friction coefficient μ (None or
        absent: unknown, e.g. a grasp). Written right away as the metadata record
        ``run/<run>/contacts``; the steps may then carry ``contact_forces`` (and
        ``cone_violation``). Without contacts nothing is written and the samples'
        ``contact_forces`` must be None.

        ``tasks``: per controller, its tasks (:class:`~wbc.logs.samples.TaskInfo`) in the order
        of the stacked ``task_desired`` / ``task_achieved`` of its samples; written as the
        metadata record ``run/<run>/tasks/<controller>``. ``joint_limits``: the limits the plant
        checks (:class:`~wbc.logs.samples.JointLimitInfo`), written as ``run/<run>/joint_limits``;
        the plant samples may then carry the violation counts."""
        self._check_open()
        check_name("run", run)
        if run == "robot_description":
            raise InvalidInputError("'robot_description' cannot be a run name")
        if run in self._runs or run in self._ended:
            raise InvalidInputError(f"run {run!r} already exists in this recording")
        joint_names = list(joint_names)
        for j in joint_names:
            if not isinstance(j, str) or not j:
                raise InvalidInputError(f"joint names must be non-empty strings, got {j!r}")
        if len(set(joint_names)) != len(joint_names):
            raise InvalidInputError(f"duplicate joint names: {joint_names}")
        controllers = [check_name("controller", c) for c in controllers]
        if len(set(controllers)) != len(controllers):
            raise InvalidInputError(f"duplicate controller names: {controllers}")
        contact_list = check_contacts(contacts)
        rows = sum(d for _, d, _ in contact_list) if contact_list else None
        task_map = check_tasks(tasks, controllers)
        tasks_md = {c: tasks_metadata(c, task_list) for c, task_list in task_map.items()}
        limits_md = joint_limits_metadata(joint_limits) if joint_limits is not None else None

        st = _Run(run)
        st.contacts = contact_list
        st.contact_rows = rows
        st.tasks = task_map
        st.joint_limits = joint_limits
        st.joint_names = joint_names
        st.controllers = controllers
        st.js_enc = JointStateEncoder(joint_names)
        self._critical = True
        try:
            if self._chunk_bytes:
                self._flush_chunk()
            w = self._writer
            md = {"wbc.run": run}
            st.tf_ch = w.register_channel(
                topic_tf(run), "protobuf", self._schema_tf, {**md, "wbc.stream": "tf"}
            )
            st.js_ch = w.register_channel(
                topic_joint_states(run), "cdr", self._schema_js, {**md, "wbc.stream": "joint_states"}
            )
            st.plant_ch = w.register_channel(
                topic_plant(run), "protobuf", self._schema_plant, {**md, "wbc.stream": "plant"}
            )
            st.ctrl = {}
            for c in controllers:
                ch = w.register_channel(
                    topic_controller(run, c),
                    "protobuf",
                    self._schema_ctrl,
                    {**md, "wbc.stream": "controller", "wbc.controller": c},
                )
                st.ctrl[c] = (ch, ControllerEncoder(c, rows))
            self._chunk_bytes += 200 * (3 + len(controllers))
            if contact_list:
                self._flush_chunk()
                w.add_metadata(f"run/{run}/contacts", contacts_metadata(contact_list))
            for c, task_list in task_map.items():
                st.ctrl[c][1].set_tasks(sum(t.dim for t in task_list), len(task_list))
                self._flush_chunk()
                w.add_metadata(f"run/{run}/tasks/{c}", tasks_md[c])
            if limits_md is not None:
                self._flush_chunk()
                w.add_metadata(f"run/{run}/joint_limits", limits_md)
        except OSError as e:
            self._failed = True
            raise RecordingError(f"writing {str(self._out.partial)!r} failed: {e.strerror or e}") from e
        finally:
            self._leave_critical()
        self._runs[run] = st
        self._run_order.append(run)

    def _tf_values(self, st: _Run, links: Any) -> tuple[TfEncoder, np.ndarray]:
        if type(links) is LinkPoses:
            vals = links.packed
            if (
                vals is None
                or type(vals) is not np.ndarray
                or vals.dtype != F8
                or vals.shape != (len(links.children), 7)
                or not vals.flags.c_contiguous
            ):
                vals = np.empty((len(links.children), 7), dtype=F8)
                vals[:, :3] = links.translations
                vals[:, 3:] = links.rotations_xyzw
            if links.parents is st.tf_names[0] and links.children is st.tf_names[1]:
                return st.tf_enc, vals  # type: ignore[return-value]
            key = tuple(links.parents) + tuple(links.children)
        else:
            names: list[str] = []
            nap = names.append
            if len(links) and isinstance(links[0], tuple):
                links = [LinkPose(*lk) for lk in links]
            if len(links) and isinstance(links[0].translation, np.ndarray):
                tr = []
                ro = []
                for lk in links:
                    tr.append(lk.translation)
                    ro.append(lk.rotation_xyzw)
                    nap(lk.parent)
                    nap(lk.child)
                vals = np.empty((len(links), 7), dtype=F8)
                vals[:, :3] = tr
                vals[:, 3:] = ro
            else:
                flat: list[float] = []
                ext = flat.extend
                for lk in links:
                    ext(lk.translation)
                    ext(lk.rotation_xyzw)
                    nap(lk.parent)
                    nap(lk.child)
                vals = np.array(flat, dtype=F8)
                if vals.shape[0] != 7 * len(links):
                    raise InvalidInputError(
                        "each link pose needs a 3-vector translation and a 4-vector rotation_xyzw"
                    )
                vals = vals.reshape(len(links), 7)
            n = len(names) // 2
            key = tuple(names[0::2]) + tuple(names[1::2]) if n else ()
        if key == st.tf_key:
            enc = st.tf_enc
        else:
            enc = st.tf_cache.get(key)
            if enc is None:
                n = len(key) // 2
                parents, children = key[:n], key[n:]
                for nm in key:
                    if not isinstance(nm, str) or not nm:
                        raise InvalidInputError(f"link and frame names must be non-empty strings, got {nm!r}")
                if len(set(children)) != n:
                    raise InvalidInputError(f"duplicate link names in links: {children}")
                enc = TfEncoder(parents, children)
                st.tf_cache[key] = enc
            st.tf_key = key
            st.tf_enc = enc
        if (
            type(links) is LinkPoses
            and isinstance(links.parents, tuple)
            and isinstance(links.children, tuple)
        ):
            st.tf_names = (links.parents, links.children)  # the same tuples next step: no key
        else:
            st.tf_names = (None, None)
        return enc, vals  # type: ignore[return-value]

    def write_step(
        self,
        run: str,
        t: float,
        *,
        plant: PlantSample,
        links: Sequence[LinkPose] | LinkPoses,
        joint_positions: Sequence[float],
        joint_velocities: Sequence[float],
        joint_efforts: Sequence[float],
        controllers: Sequence[ControllerSample],
    ) -> None:
        """Record one simulation step of ``run`` at simulation time ``t`` (seconds)."""
        st = self._runs.get(run)
        if st is None:
            st = self._get_run(run)
        if not (t >= 0.0 and t < 1e9):
            raise InvalidInputError(f"step time must be a finite number >= 0 s, got {t!r}")
        t_ns = int(round(t * 1e9))
        if t_ns < st.t_last_ns:
            raise InvalidInputError(
                f"run {run!r}: step time {t!r} s is before the previous step ({st.t_last_ns / 1e9!r} s)"
            )

        # Encode everything first: an error here leaves the file untouched.
        enc, vals = self._tf_values(st, links)
        tf_data = enc.encode(pb_timestamp(t_ns), vals)
        nj = st.js_enc.nj
        pos = as_f8(joint_positions, "joint_positions")
        vel = as_f8(joint_velocities, "joint_velocities")
        eff = as_f8(joint_efforts, "joint_efforts")
        if pos.shape[0] != nj or vel.shape[0] != nj or eff.shape[0] != nj:
            raise InvalidInputError(
                f"run {run!r}: joint_positions/velocities/efforts must have {nj} entries "
                f"(the joint_names of begin_run), got {pos.shape[0]}/{vel.shape[0]}/"
                f"{eff.shape[0]}"
            )
        js_data = st.js_enc.encode(t_ns, pos, vel, eff)
        if st.joint_limits is None and (
            plant.joint_limit_violations is not None or plant.joint_limit_excess is not None
        ):
            raise InvalidInputError(
                f"run {run!r}: joint-limit violations given, but the run was begun without "
                "joint_limits (begin_run(..., joint_limits=JointLimitInfo(...)))"
            )
        plant_data = encode_plant(plant, st.contact_rows)
        msgs = [(st.tf_ch, tf_data), (st.js_ch, js_data), (st.plant_ch, plant_data)]
        ctrl = st.ctrl
        memo: list[Any] = [None, None, 0.0]
        for s in controllers:
            c = ctrl.get(s.controller)
            if c is None:
                raise InvalidInputError(
                    f"run {run!r}: unknown controller {s.controller!r}; begin_run declared {st.controllers}"
                )
            msgs.append((c[0], c[1].encode(s, memo)))
        step_bytes = MSG_OVERHEAD * len(msgs)
        for m in msgs:
            step_bytes += len(m[1])

        self._critical = True
        try:
            if self._chunk_bytes:
                lo = min(self._chunk_t_min, t_ns)
                hi = max(self._chunk_t_max, t_ns)
                if (
                    self._chunk_bytes + step_bytes > self._chunk_size
                    or hi - lo >= self._max_chunk_ns
                    or time.monotonic() - self._chunk_wall >= self._max_chunk_wall
                ):
                    self._flush_chunk()
                    self._chunk_t_min = self._chunk_t_max = t_ns
                else:
                    self._chunk_t_min = lo
                    self._chunk_t_max = hi
            else:
                self._chunk_t_min = self._chunk_t_max = t_ns
            self._sink.add_step(msgs, t_ns, st.steps & 0xFFFFFFFF)
            self._chunk_bytes += step_bytes
            st.steps += 1
            st.t_last_ns = t_ns
        except OSError as e:
            self._failed = True
            raise RecordingError(f"writing {str(self._out.partial)!r} failed: {e.strerror or e}") from e
        finally:
            self._leave_critical()

    def end_run(self, run: str, summary: Mapping[str, str], *, completed: bool = True) -> None:
        """End ``run``: write its summary (final metrics, strings) as the MCAP metadata record
        ``run/<run>/summary``, plus the keys ``wbc.steps``, ``wbc.t_end_s`` and
        ``wbc.completed`` (``"true"``, or ``"false"`` with ``completed=False`` for a run that
        was interrupted), and flush the file to disk."""
        st = self._get_run(run)
        data = check_str_dict("summary", summary)
        self._end_run(st, data, completed=bool(completed), reason=None if completed else "interrupted")

    def _end_run(self, st: _Run, data: dict[str, str], *, completed: bool, reason: str | None = None) -> None:
        data = dict(data)
        data["wbc.steps"] = str(st.steps)
        data["wbc.t_end_s"] = repr(st.t_last_ns / 1e9) if st.steps else "0.0"
        data["wbc.completed"] = "true" if completed else "false"
        if reason:
            data["wbc.end_reason"] = reason
        self._critical = True
        try:
            if self._chunk_bytes:
                self._flush_chunk()
            self._writer.add_metadata(f"run/{st.name}/summary", data)
            self._writer.flush()
            os.fsync(self._fh.fileno())
        except OSError as e:
            self._failed = True
            raise RecordingError(f"writing {str(self._out.partial)!r} failed: {e.strerror or e}") from e
        finally:
            del self._runs[st.name]
            self._ended.add(st.name)
            if completed:
                self._completed.add(st.name)
            self._leave_critical()

    def close(self) -> None:
        """Finalize the file (summary section and footer). Idempotent. Runs that were not
        ended get a summary with ``wbc.completed`` = ``"false"``."""
        self._close(reason=None)

    def _close(self, reason: str | None) -> None:
        if self._closed:
            return
        self._closed = True
        self._closing = True  # a SIGINT from here on is delivered after the file is final
        error: BaseException | None = None
        finished = False  # the footer is written and synced: only then does the file get its name
        try:
            for st in list(self._runs.values()):
                try:
                    self._end_run(st, {}, completed=False, reason=reason or "recorder closed")
                except RecordingError as e:
                    error = error or e
            self._critical = True
            self._writer.add_metadata("wbc.recording.end", self._end_metadata(reason))
            self._writer.finish()
            self._fh.flush()
            os.fsync(self._fh.fileno())
            finished = True
        except OSError as e:
            error = error or RecordingError(
                f"finalizing {str(self._out.partial)!r} failed: {e.strerror or e}"
            )
            error.__cause__ = e
        finally:
            try:
                self._out.release()
            except OutputError as e:
                error = error or e
            if finished and error is None and not self._failed:
                try:
                    self.path = self._out.commit()  # the finalized file gets its name
                except OutputError as e:
                    error = e  # the data stays in the .partial file, which the message names
            self._critical = False
            self._restore_sigint()
            self._closing = False
            pending, self._pending_signal = self._pending_signal, None
        if error is not None:
            raise error
        if pending is not None:
            self._prev_sigint(*pending)

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def runs(self) -> list[str]:
        """Names of the runs begun so far, in order."""
        return list(self._run_order)
