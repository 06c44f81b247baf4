"""Hand-written encoders for the per-step messages: protobuf wire format (``foxglove.FrameTransforms``,
``wbc.PlantState``, ``wbc.ControllerStep``) and ROS 2 CDR (``sensor_msgs/msg/JointState``).

The messages are fixed in shape for a run, so each encoder precomputes the constant bytes
(field tags, names, packed-array headers) once and per step only packs the numbers; the messages
decode with the standard protobuf and ROS 2 decoders (``tests/test_recording.py`` reads them
back with ``mcap_protobuf`` and ``mcap_ros2``). The schemas are in :mod:`wbc.logs.schema`.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from typing import Any

import numpy as np

from wbc.exceptions import InvalidInputError
from wbc.logs.samples import ControllerSample, PlantSample

# Force norms at or below this are "zero" for force_ratio and force_angle_rad.
_FORCE_EPS = 1e-12


# --------------------------------------------------------------------------------------------
# Hand-written encoders (protobuf wire format and ROS 2 CDR), a few microseconds per message.


def _varint_slow(v: int) -> bytes:
    if v < 0:
        v += 1 << 64  # int32/int64 negatives: ten-byte two's complement
    out = bytearray()
    while v > 0x7F:
        out.append((v & 0x7F) | 0x80)
        v >>= 7
    out.append(v)
    return bytes(out)


_VARINT_CACHE = [_varint_slow(i) for i in range(4096)]


def _varint(v: int) -> bytes:
    if 0 <= v < 4096:
        return _VARINT_CACHE[v]
    return _varint_slow(v)


def _pb_string(field: int, s: str) -> bytes:
    b = s.encode("utf-8")
    return _varint(field << 3 | 2) + _varint(len(b)) + b


F8 = np.dtype("<f8")


def _f8(x: Any, what: str) -> np.ndarray:
    a = np.asarray(x, dtype=F8)
    if a.ndim != 1:
        if a.ndim == 0:
            raise InvalidInputError(f"{what} must be a 1-D array, got a scalar")
        a = a.reshape(-1)
    return a


_PACK_D = struct.Struct("<Bd").pack
_PACK_3D = struct.Struct("<BdBdBd").pack


def _ratio_angle(f: np.ndarray, fd: np.ndarray, memo: list[Any] | None = None) -> tuple[float, float]:
    """``memo``: [fd, fd.tolist(), ‖fd‖] of the previous call within one step (the controllers
    of a step share their desired force); updated in place."""
    if f.shape != fd.shape:
        return math.nan, math.nan
    fl = f.tolist()
    if memo is not None and memo[0] is fd:
        dl, nd = memo[1], memo[2]
    else:
        dl = fd.tolist()
        nd = math.hypot(*dl)
        if memo is not None:
            memo[0], memo[1], memo[2] = fd, dl, nd
    na = math.hypot(*fl)
    if len(fl) == 3 and nd > _FORCE_EPS and na > _FORCE_EPS:  # the common case, unrolled
        x0, x1, x2 = fl
        y0, y1, y2 = dl
        return na / nd, 2.0 * math.atan2(
            math.hypot(nd * x0 - na * y0, nd * x1 - na * y1, nd * x2 - na * y2),
            math.hypot(nd * x0 + na * y0, nd * x1 + na * y1, nd * x2 + na * y2),
        )
    if nd <= _FORCE_EPS or na <= _FORCE_EPS:
        if not (na == na and nd == nd):  # NaN input
            return math.nan, math.nan
        return (na / nd if nd > _FORCE_EPS else math.nan), 0.0
    # Kahan's formula, accurate near 0 and pi in any dimension:
    # angle = 2 atan2(| nd f - na fd |, | nd f + na fd |)
    diff = [nd * x - na * y for x, y in zip(fl, dl, strict=True)]
    summ = [nd * x + na * y for x, y in zip(fl, dl, strict=True)]
    return na / nd, 2.0 * math.atan2(math.hypot(*diff), math.hypot(*summ))


class TfEncoder:
    """foxglove.FrameTransforms for a fixed list of (parent, child) frames.

    The message is a byte template per timestamp length; a step fills the 7 doubles of every
    transform and the timestamp with one numpy scatter each.
    """

    def __init__(self, parents: Sequence[str], children: Sequence[str]):
        self.n = len(children)
        self.parents = tuple(parents)
        self.children = tuple(children)
        self._names = [
            _pb_string(2, p) + _pb_string(3, c) for p, c in zip(self.parents, self.children, strict=True)
        ]
        self._templates: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray | None]] = {}

    def _template(self, ts_len: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        buf = bytearray()
        dbl_pos: list[int] = []
        ts_pos: list[int] = []
        for names in self._names:
            body = bytearray()
            body += b"\x0a" + _varint(ts_len)  # timestamp (google.protobuf.Timestamp)
            ts_rel = len(body)
            body += b"\0" * ts_len
            body += names
            rel: list[int] = []
            body += b"\x22\x1b"  # translation: Vector3, 3 doubles
            for tag in (0x09, 0x11, 0x19):
                body.append(tag)
                rel.append(len(body))
                body += b"\0" * 8
            body += b"\x2a\x24"  # rotation: Quaternion, 4 doubles
            for tag in (0x09, 0x11, 0x19, 0x21):
                body.append(tag)
                rel.append(len(body))
                body += b"\0" * 8
            head = b"\x0a" + _varint(len(body))
            base = len(buf) + len(head)
            ts_pos.extend(range(base + ts_rel, base + ts_rel + ts_len))
            for r in rel:
                dbl_pos.extend(range(base + r, base + r + 8))
            buf += head + body
        tpl = np.frombuffer(bytes(buf), dtype=np.uint8).copy()
        dbl_idx = np.asarray(dbl_pos, dtype=np.intp)
        ts_idx = np.asarray(ts_pos, dtype=np.intp).reshape(self.n, ts_len) if ts_len else None
        out = (tpl, dbl_idx, ts_idx)
        self._templates[ts_len] = out
        return out

    def encode(self, ts: bytes, values: np.ndarray) -> bytes:
        """``values``: (n, 7) float64 C-contiguous, translation xyz then quaternion xyzw."""
        t = self._templates.get(len(ts))
        if t is None:
            t = self._template(len(ts))
        tpl, dbl_idx, ts_idx = t
        buf = tpl.copy()
        if self.n:
            buf[dbl_idx] = values.view(np.uint8).reshape(-1)
            if ts_idx is not None:
                buf[ts_idx] = np.frombuffer(ts, dtype=np.uint8)
        return buf.tobytes()


_NANOS_FIELD: dict[int, bytes] = {}


def pb_timestamp(t_ns: int) -> bytes:
    """google.protobuf.Timestamp {seconds, nanos} (fixed steps repeat their nanos: cached)."""
    sec, nanos = divmod(t_ns, 1_000_000_000)
    nf = _NANOS_FIELD.get(nanos)
    if nf is None:
        nf = b"\x10" + _varint(nanos) if nanos else b""
        if len(_NANOS_FIELD) > 100_000:
            _NANOS_FIELD.clear()
        _NANOS_FIELD[nanos] = nf
    if sec:
        return b"\x08" + _varint(sec) + nf
    return nf


def _cdr_string(s: str, offset: int) -> tuple[bytes, int]:
    """CDR string at ``offset`` (relative to the start of the payload, after the 4-byte
    encapsulation header): 4-byte alignment, uint32 length including the NUL, bytes, NUL."""
    pad = (-offset) % 4
    b = s.encode("utf-8")
    out = b"\0" * pad + struct.pack("<I", len(b) + 1) + b + b"\0"
    return out, offset + len(out)


class JointStateEncoder:
    """sensor_msgs/msg/JointState (CDR little-endian) for fixed joint names."""

    def __init__(self, names: Sequence[str]):
        self.nj = len(names)
        off = 8  # after header.stamp (int32 sec, uint32 nanosec)
        mid, off = _cdr_string("", off)  # header.frame_id
        pad = (-off) % 4
        mid += b"\0" * pad + struct.pack("<I", self.nj)
        off += pad + 4
        for name in names:
            b, off = _cdr_string(name, off)
            mid += b
        # position
        self._segs: list[bytes] = []
        for _ in range(3):
            pad = (-off) % 4
            seg = b"\0" * pad + struct.pack("<I", self.nj)
            off += pad + 4
            if self.nj:
                pad = (-off) % 8
                seg += b"\0" * pad
                off += pad + 8 * self.nj
            self._segs.append(seg)
        self._head = b"\x00\x01\x00\x00"  # CDR_LE encapsulation
        self._mid = mid
        self._stamp = struct.Struct("<iI").pack

    def encode(self, t_ns: int, pos: np.ndarray, vel: np.ndarray, eff: np.ndarray) -> bytes:
        sec, nsec = divmod(t_ns, 1_000_000_000)
        s = self._segs
        return b"".join(
            (
                self._head,
                self._stamp(sec, nsec),
                self._mid,
                s[0],
                pos.tobytes(),
                s[1],
                vel.tobytes(),
                s[2],
                eff.tobytes(),
            )
        )


def cdr_string_message(text: str) -> bytes:
    """A ``std_msgs/msg/String`` message in ROS 2 CDR (little-endian encapsulation header)."""
    b = text.encode("utf-8")
    return b"\x00\x01\x00\x00" + struct.pack("<I", len(b) + 1) + b + b"\0"


_PACKED_HDR: dict[tuple[int, int], bytes] = {}


def _packed_hdr(tag: int, n: int) -> bytes:
    h = _PACKED_HDR.get((tag, n))
    if h is None:
        h = bytes((tag,)) + _varint(8 * n)
        if len(_PACKED_HDR) < 4096:
            _PACKED_HDR[(tag, n)] = h
    return h


def as_f8(x: Any, what: str) -> np.ndarray:
    """``x`` as a 1-D little-endian float64 array (no copy when it already is one); ``what`` names
    it in the error."""
    if type(x) is np.ndarray and x.dtype == F8 and x.ndim == 1:
        return x
    return _f8(x, what)


_PACK_CONE = struct.Struct("<BBd").pack


def _packed_hdr2(key: bytes, n: int) -> bytes:
    return key + _varint(8 * n)


def _as_float(x: Any, what: str) -> float:
    """A number (NaN allowed: unknown, like the other recorded values)."""
    if isinstance(x, (str, bytes, bool)):
        raise InvalidInputError(f"{what} must be a number, got {x!r}")
    try:
        return float(x)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{what} must be a number, got {x!r}") from None


def _contact_vector(x: Any, rows: int | None, what: str) -> np.ndarray:
    """The stacked contact forces of one step: rows = the sum of the contact dims of the run."""
    a = as_f8(x, what)
    if rows is None:
        raise InvalidInputError(
            f"{what} given, but the run was begun without contacts "
            "(begin_run(..., contacts=[(frame, dim), ...]))"
        )
    if a.shape[0] != rows:
        raise InvalidInputError(f"{what} has {a.shape[0]} values; the run's contacts have {rows} rows")
    return a


class ControllerEncoder:
    """Encodes one controller's ``wbc.ControllerStep`` messages of a run (the constant bytes built once)."""

    def __init__(self, name: str, contact_rows: int | None = None):
        self.contact_rows = contact_rows
        self.task_rows: int | None = None  # Σ dim of the declared tasks (None: no tasks)
        self.task_count = 0
        self.name = name
        self.name_field = _pb_string(1, name)
        self.name_driving = self.name_field + b"\x10\x01"
        self.name_not_driving = self.name_field + b"\x10\x00"
        self._status: dict[str, bytes] = {}
        self._hdrs: dict[tuple[int, ...], tuple[bytes, ...]] = {}

    def set_tasks(self, rows: int, count: int) -> None:
        """Declare the controller's tasks: ``rows`` stacked values, ``count`` tasks."""
        self.task_rows, self.task_count = int(rows), int(count)

    def _task_fields(self, s: ControllerSample) -> list[bytes]:
        """Fields 18-20 (fixed-size within a run, written right after the contact fields)."""
        if self.task_rows is None:
            raise InvalidInputError(
                f"controller {self.name!r}: task series given, but the run was begun without tasks "
                "for it (begin_run(..., tasks={controller: [TaskInfo, ...]}))"
            )
        out = []
        for tag, x, n, what in (
            (b"\x92\x01", s.task_desired, self.task_rows, "task_desired"),
            (b"\x9a\x01", s.task_achieved, self.task_rows, "task_achieved"),
            (b"\xa2\x01", s.task_tracking_error, self.task_count, "task_tracking_error"),
        ):
            if x is None:
                continue
            a = as_f8(x, f"ControllerSample.{what}")
            if a.shape[0] != n:
                raise InvalidInputError(
                    f"ControllerSample.{what} of {self.name!r} has {a.shape[0]} values; its tasks have {n}"
                )
            if n:
                out.append(_packed_hdr2(tag, n))
                out.append(a.tobytes())
        return out

    def status_field(self, status: str) -> bytes:
        b = self._status.get(status)
        if b is None:
            if not isinstance(status, str):
                raise InvalidInputError(f"controller status must be a str, got {status!r}")
            b = _pb_string(9, status) if status else b""
            if len(self._status) < 256:
                self._status[status] = b
        return b

    def _headers(self, key: tuple[int, ...]) -> tuple[bytes, ...]:
        h = tuple(
            bytes((tag,)) + _varint(8 * n) if n else b""
            for tag, n in zip((0x1A, 0x22, 0x2A, 0x32, 0x3A), key, strict=True)
        )
        if len(self._hdrs) < 64:
            self._hdrs[key] = h
        return h

    def encode(self, s: ControllerSample, memo: list[Any] | None = None) -> bytes:
        fd = s.force_desired
        if not (type(fd) is np.ndarray and fd.dtype == F8 and fd.ndim == 1):
            fd = _f8(fd, "force_desired")
        f = s.force
        if not (type(f) is np.ndarray and f.dtype == F8 and f.ndim == 1):
            f = _f8(f, "force")
        tau = s.tau
        if not (type(tau) is np.ndarray and tau.dtype == F8 and tau.ndim == 1):
            tau = _f8(tau, "tau")
        lo = s.tau_lower
        if not (type(lo) is np.ndarray and lo.dtype == F8 and lo.ndim == 1):
            lo = _f8(lo, "tau_lower")
        hi = s.tau_upper
        if not (type(hi) is np.ndarray and hi.dtype == F8 and hi.ndim == 1):
            hi = _f8(hi, "tau_upper")
        key = (fd.shape[0], f.shape[0], tau.shape[0], lo.shape[0], hi.shape[0])
        h = self._hdrs.get(key) or self._headers(key)
        ratio, angle = _ratio_angle(f, fd, memo)
        # Fields of fixed size first (driving always present), the variable ones last: any
        # field order is valid protobuf, and this one lets the reader decode in bulk.
        parts = [
            self.name_driving if s.driving else self.name_not_driving,
            h[0],
            fd.tobytes(),
            h[1],
            f.tobytes(),
            h[2],
            tau.tobytes(),
            h[3],
            lo.tobytes(),
            h[4],
            hi.tobytes(),
            _PACK_3D(0x59, s.solve_time_s, 0x71, ratio, 0x79, angle),
        ]
        lam = s.contact_forces
        if lam is not None or s.cone_violation:
            # fixed-size within a run (the contacts do not change): still a leading field
            if lam is not None:
                lam = _contact_vector(lam, self.contact_rows, "ControllerSample.contact_forces")
                parts.append(_packed_hdr2(b"\x82\x01", lam.shape[0]))
                parts.append(lam.tobytes())
            parts.append(_PACK_CONE(0x89, 0x01, _as_float(s.cone_violation, "cone_violation")))
        if s.task_desired is not None or s.task_achieved is not None or s.task_tracking_error is not None:
            parts.extend(self._task_fields(s))
        lim = s.limits_hit
        if len(lim):
            payload = b"".join([_varint(int(i)) for i in lim])
            parts.append(b"\x42" + _varint(len(payload)) + payload)
        st = self._status.get(s.status)
        parts.append(st if st is not None else self.status_field(s.status))
        it = int(s.iterations)
        if it:
            parts.append(b"\x50" + _varint(it))
        if s.fallback:
            parts.append(b"\x60\x01")
        if s.damped:
            parts.append(b"\x68\x01")
        return b"".join(parts)


def _packed(tag: int, a: np.ndarray) -> bytes:
    """A packed repeated double field (nothing for an empty array: the proto3 default)."""
    n = a.shape[0]
    return _packed_hdr(tag, n) + a.tobytes() if n else b""


def encode_plant(p: PlantSample, contact_rows: int | None = None) -> bytes:
    """One ``wbc.PlantState`` message (protobuf wire format) from a plant sample; ``contact_rows``
    is the run's stacked contact-force size (None: no contacts)."""
    ee = as_f8(p.ee_position, "ee_position")
    tg = as_f8(p.target_position, "target_position")
    mom = as_f8(p.momentum, "momentum")
    q = as_f8(p.q, "q")
    v = as_f8(p.v, "v")
    parts = [
        _PACK_D(0x09, p.time_s),
        _packed(0x12, ee),
        _packed(0x1A, tg),
        _PACK_D(0x21, p.tracking_error),
        _packed(0x2A, mom),
        _PACK_D(0x31, p.kinetic_energy),
        _packed(0x3A, q),
        _packed(0x42, v),
    ]
    lam = p.contact_forces
    if lam is not None:
        lam = _contact_vector(lam, contact_rows, "PlantSample.contact_forces")
        parts.append(_packed(0x4A, lam))
    if p.contact_slip is not None:
        parts.append(_packed(0x52, as_f8(p.contact_slip, "contact_slip")))
    if p.contact_lift is not None:
        parts.append(_packed(0x5A, as_f8(p.contact_lift, "contact_lift")))
    if p.joint_limit_excess is not None or p.joint_limit_violations is not None:
        parts.extend(_limit_fields(p))
    return b"".join(parts)


def _count(x: Any, what: str) -> int:
    if isinstance(x, (bool, float, str, bytes)) or not isinstance(x, (int, np.integer)) or x < 0:
        raise InvalidInputError(f"{what} must be an int >= 0 (a number of joints), got {x!r}")
    return int(x)


def _limit_fields(p: PlantSample) -> list[bytes]:
    """Fields 12-15: the two excesses (fixed size, always written) then the two counts (varints,
    omitted when 0), so that the fixed-size prefix of the message stays the same at every step."""
    pos = _count(p.joint_limit_violations or 0, "joint_limit_violations")
    vel = _count(p.velocity_limit_violations or 0, "velocity_limit_violations")
    out = [
        _PACK_D(0x69, _as_float(p.joint_limit_excess or 0.0, "joint_limit_excess")),
        _PACK_D(0x79, _as_float(p.velocity_limit_excess or 0.0, "velocity_limit_excess")),
    ]
    if pos:
        out.append(b"\x60" + _varint(pos))
    if vel:
        out.append(b"\x70" + _varint(vel))
    return out


_FT_FDS: bytes | None = None


def frame_transforms_fds() -> bytes:
    """The serialized FileDescriptorSet of ``foxglove.FrameTransforms`` (built once, on first use)."""
    global _FT_FDS
    if _FT_FDS is None:
        from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
        from mcap_protobuf.schema import build_file_descriptor_set

        _FT_FDS = build_file_descriptor_set(FrameTransforms).SerializeToString()
    return _FT_FDS
