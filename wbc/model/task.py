"""The end-effector task: which frame, and which rows of its 6-D Jacobian.

Rows follow Pinocchio's frame Jacobian in ``LOCAL_WORLD_ALIGNED``: 0–2 linear (x, y, z, world
axes, at the frame origin), 3–5 angular. A ``"linear"`` task is a 3-D force (N), ``"angular"`` a 3-D
moment (N·m), ``"full"`` a 6-D wrench ``[force; moment]``.
"""

from __future__ import annotations

from dataclasses import dataclass

from wbc.exceptions import InvalidInputError
from wbc.util.validation import short_repr

AXES = {"linear": (0, 1, 2), "angular": (3, 4, 5), "full": (0, 1, 2, 3, 4, 5)}


@dataclass(frozen=True)
class Task:
    """A force task at frame ``frame`` on the rows ``axes`` of its 6-D frame Jacobian.

    Args:
        frame: name of a frame of the model (checked when first used with a robot). A name shared
            by a link and a joint (ANYmal C's ``LF_HAA``) is the link's ``BODY`` frame, where a
            force acts on a body; ``"joint:LF_HAA"`` asks for the joint's frame (prefixes
            ``body:``, ``joint:``, ``fixed_joint:``, ``op_frame:``, ``sensor:``, see
            :func:`wbc.model.frames.resolve_frame`).
        axes: ``"linear"``, ``"angular"``, ``"full"`` or a tuple of distinct row indices in 0–5.
    """

    frame: str
    axes: str | tuple[int, ...] = "linear"

    def __post_init__(self) -> None:
        if not isinstance(self.frame, str) or not self.frame:
            raise InvalidInputError(
                f"task frame must be a non-empty frame name, got {short_repr(self.frame)}"
            )
        if isinstance(self.axes, str):
            if self.axes not in AXES:
                raise InvalidInputError(
                    f"task axes {short_repr(self.axes)} unknown; valid: 'linear', 'angular', 'full' or a "
                    "tuple of row indices in 0..5 of [linear; angular]"
                )
            return
        if isinstance(self.axes, (bytes, bytearray)) or any(
            isinstance(r, (str, bytes, bool)) for r in _iter_or_empty(self.axes)
        ):
            raise InvalidInputError(
                f"task axes must be a name or integer row indices, got {short_repr(self.axes)}"
            )
        try:
            rows = tuple(int(r) for r in self.axes)
        except (TypeError, ValueError, OverflowError) as exc:
            raise InvalidInputError(
                f"task axes must be a name or row indices, got {short_repr(self.axes)}"
            ) from exc
        if not all(_is_integral(r) for r in self.axes):
            raise InvalidInputError(f"task axes must be integer row indices, got {short_repr(self.axes)}")
        if not rows or any(r < 0 or r > 5 for r in rows) or len(set(rows)) != len(rows):
            raise InvalidInputError(
                f"task axes {short_repr(self.axes)} must be distinct row indices in 0..5 "
                "(0-2 linear x, y, z; 3-5 angular x, y, z)"
            )
        object.__setattr__(self, "axes", rows)

    @property
    def rows(self) -> tuple[int, ...]:
        """Row indices of the 6-D ``[linear; angular]`` frame Jacobian used by this task."""
        return AXES[self.axes] if isinstance(self.axes, str) else self.axes  # type: ignore[index]

    @property
    def dim(self) -> int:
        """Task dimension m (size of the force vector)."""
        return len(self.rows)


def _is_integral(value) -> bool:
    try:
        return float(value) == int(value)
    except (TypeError, ValueError, OverflowError):
        return False


def _iter_or_empty(value) -> tuple:
    """``tuple(value)``, or ``()`` when ``value`` is not iterable (the caller reports that)."""
    try:
        return tuple(value)
    except TypeError:
        return ()
