"""Frames by name: the rule that picks one frame when a URDF link and joint share a name.

URDF links and joints live in separate namespaces, so one name can be both (ANYmal C's ``LF_HAA``);
Pinocchio then has several frames of that name. :func:`resolve_frame` picks the link's body frame,
and ``"TYPE:NAME"`` asks for another (``"joint:LF_HAA"``).
"""

from __future__ import annotations

import collections

import pinocchio as pin

from wbc.exceptions import UnknownFrameError

FRAME_TYPES: dict[str, pin.FrameType] = {
    "body": pin.FrameType.BODY,
    "joint": pin.FrameType.JOINT,
    "fixed_joint": pin.FrameType.FIXED_JOINT,
    "op_frame": pin.FrameType.OP_FRAME,
    "sensor": pin.FrameType.SENSOR,
}
"""The ``type:`` prefixes of a frame name and the Pinocchio frame types they select, in the order
of preference used when a name is shared by frames of several types (a link's ``BODY`` frame
first: a force acts on a body)."""


def resolve_frame(model: pin.Model, name: str) -> int:
    """Index of the frame ``name`` in ``model``.

    URDF links and joints live in separate namespaces, so one name can be both (ANYmal C's link
    and joint ``LF_HAA``, Z1's ``gripperStator``); Pinocchio then has several frames of that name
    and needs their type. The rule: a name that is the name of exactly one frame is that frame; a
    name shared by frames of several types is the first of them in :data:`FRAME_TYPES` order —
    the link's ``BODY`` frame when the link exists. ``"TYPE:NAME"`` with ``TYPE`` a key of
    :data:`FRAME_TYPES` (``"joint:LF_HAA"``) asks for the frame of that type. A frame whose own
    name contains a colon is found by its full name first.

    Raises:
        UnknownFrameError: no frame of that name (and type); the message lists the valid names.
    """
    if not isinstance(name, str):
        raise UnknownFrameError(str(name), frame_choices(model))
    matches = [i for i, f in enumerate(model.frames) if f.name == name]
    if not matches and ":" in name:
        prefix, base = name.split(":", 1)
        kind = FRAME_TYPES.get(prefix)
        if kind is not None:
            typed = [i for i, f in enumerate(model.frames) if f.name == base and f.type == kind]
            if typed:
                return typed[0]
            kinds = [
                k for k, v in FRAME_TYPES.items() if any(f.name == base and f.type == v for f in model.frames)
            ]
            spelled = " or ".join(repr(f"{k}:{base}") for k in kinds)
            note = (
                f"{base!r} is a {' and a '.join(kinds)} frame, not a {prefix} frame: write {spelled}"
                if kinds
                else f"no {prefix} frame named {base!r}"
            )
            raise UnknownFrameError(name, frame_choices(model), note)
    if not matches:
        raise UnknownFrameError(name, frame_choices(model))
    if len(matches) == 1:
        return matches[0]
    order = list(FRAME_TYPES.values())
    return min(
        matches, key=lambda i: order.index(model.frames[i].type) if model.frames[i].type in order else 99
    )


def frame_choices(model: pin.Model) -> list[str]:
    """Every frame name once, in model order, followed by the typed spellings (``"joint:X"``,
    ``"body:X"``) of the names shared by frames of several types."""
    counts = collections.Counter(f.name for f in model.frames)
    unique = list(counts)
    shared = {n for n, count in counts.items() if count > 1}
    rank = {kind: i for i, kind in enumerate(FRAME_TYPES.values())}
    typed = [
        f"{frame_type_name(f.type)}:{f.name}"
        for f in sorted(model.frames, key=lambda f: rank.get(f.type, len(rank)))
        if f.name in shared
    ]
    return unique + typed


def frame_type_name(kind: pin.FrameType) -> str:
    return next((k for k, v in FRAME_TYPES.items() if v == kind), str(kind))
