"""Run metadata of a recording: the checks of run, controller and contact names, and the MCAP
metadata records that describe a run's contacts, tasks and checked joint limits once.

A recording is read without the robot: what a reader needs to interpret the per-step arrays (the
stacking order and units of the contact forces, of the task series, which joints the limit counts
refer to) is written once per run as string-to-string metadata records, built here.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from wbc.exceptions import InvalidInputError
from wbc.logs.samples import JointLimitInfo, TaskInfo

#: Names of runs and controllers: they become topic components and Rerun entity paths.
NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")
RESERVED_METADATA = ("wbc.recording", "wbc.recording.end")


def check_name(kind: str, name: Any) -> str:
    """``name`` if it is a valid run or controller name (it becomes part of the MCAP topic)."""
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise InvalidInputError(
            f"invalid {kind} name {name!r}: use letters, digits, '_', '.', '-' "
            "(it becomes part of the MCAP topic)"
        )
    return name


def check_str_dict(what: str, d: Any) -> dict[str, str]:
    """``d`` as a plain ``dict[str, str]`` (what an MCAP metadata record holds)."""
    if not isinstance(d, Mapping):
        raise InvalidInputError(f"{what} must be a dict[str, str], got {type(d).__name__}")
    out: dict[str, str] = {}
    for k, v in d.items():
        if not isinstance(k, str) or not isinstance(v, str):
            raise InvalidInputError(
                f"{what} must be a dict[str, str]; entry {k!r}: {v!r} is "
                f"{type(k).__name__}: {type(v).__name__}"
            )
        out[k] = v
    return out


#: Rows of the contact force of each contact kind (``wbc.model.contacts``): point 3, surface / grasp 6.
CONTACT_DIMS = (3, 6)


def check_contacts(contacts: Any) -> list[tuple[str, int, float | None]]:
    if isinstance(contacts, (str, bytes)) or not isinstance(contacts, Sequence):
        raise InvalidInputError(
            f"contacts must be a sequence of (frame, dim) or (frame, dim, friction), got {contacts!r}"
        )
    out: list[tuple[str, int, float | None]] = []
    for c in contacts:
        if isinstance(c, (str, bytes)) or not isinstance(c, Sequence) or len(c) not in (2, 3):
            raise InvalidInputError(f"a contact is (frame, dim) or (frame, dim, friction), got {c!r}")
        name, dim = c[0], c[1]
        mu = c[2] if len(c) == 3 else None
        if not isinstance(name, str) or not name:
            raise InvalidInputError(f"contact frame names must be non-empty strings, got {name!r}")
        if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or int(dim) not in CONTACT_DIMS:
            raise InvalidInputError(
                f"contact {name!r}: dim must be 3 (point) or 6 (surface, grasp), got {dim!r}"
            )
        if mu is not None:
            if (
                isinstance(mu, bool)
                or not isinstance(mu, (int, float, np.floating, np.integer))
                or not (math.isfinite(float(mu)) and float(mu) > 0)
            ):
                raise InvalidInputError(
                    f"contact {name!r}: friction must be a positive number or None, got {mu!r}"
                )
            mu = float(mu)
        out.append((name, int(dim), mu))
    names = [n for n, _, _ in out]
    if len(set(names)) != len(names):
        raise InvalidInputError(f"duplicate contact frames: {names}")
    return out


def contacts_metadata(contacts: list[tuple[str, int, float | None]]) -> dict[str, str]:
    """The record ``run/<run>/contacts``: frames, rows and friction in the order of the stacked λ."""
    return {
        "contacts": json.dumps([{"frame": n, "dim": d, "friction": mu} for n, d, mu in contacts]),
        "rows": str(sum(d for _, d, _ in contacts)),
        "convention": "lambda stacked in this order, [force; moment] per contact in the contact "
        "frame (normal +z), N and N m",
    }


def check_tasks(tasks: Any, controllers: Sequence[str]) -> dict[str, list[TaskInfo]]:
    """``{controller: [TaskInfo, ...]}`` checked: declared controllers, distinct task names,
    kinds and dimensions that make sense, as many components and units as rows."""
    if tasks is None:
        return {}
    if not isinstance(tasks, Mapping):
        raise InvalidInputError(f"tasks must map controller names to lists of TaskInfo, got {tasks!r}")
    out: dict[str, list[TaskInfo]] = {}
    for ctrl, items in tasks.items():
        if ctrl not in controllers:
            raise InvalidInputError(f"tasks of controller {ctrl!r}, which is not among {list(controllers)}")
        if isinstance(items, (str, bytes)) or not isinstance(items, Sequence):
            raise InvalidInputError(f"tasks of {ctrl!r} must be a sequence of TaskInfo, got {items!r}")
        checked = []
        for t in items:
            if not isinstance(t, TaskInfo):
                raise InvalidInputError(f"tasks of {ctrl!r} must be TaskInfo objects, got {t!r}")
            if not isinstance(t.name, str) or not t.name:
                raise InvalidInputError(f"task names must be non-empty strings, got {t.name!r}")
            if t.kind not in ("force", "motion"):
                raise InvalidInputError(f"task {t.name!r}: kind must be 'force' or 'motion', got {t.kind!r}")
            if isinstance(t.dim, bool) or not isinstance(t.dim, (int, np.integer)) or t.dim < 0:
                raise InvalidInputError(f"task {t.name!r}: dim must be an int >= 0, got {t.dim!r}")
            if isinstance(t.level, bool) or not isinstance(t.level, (int, np.integer)) or t.level < 0:
                raise InvalidInputError(f"task {t.name!r}: level must be an int >= 0, got {t.level!r}")
            for what in ("type", "tracking_unit"):
                if not isinstance(getattr(t, what), str):
                    raise InvalidInputError(
                        f"task {t.name!r}: {what} must be a string, got {getattr(t, what)!r}"
                    )
            for what in ("components", "units"):
                vals = getattr(t, what)
                if len(vals) not in (0, t.dim) or not all(isinstance(x, str) for x in vals):
                    raise InvalidInputError(
                        f"task {t.name!r}: {what} must be {t.dim} strings (one per row) or empty"
                    )
            checked.append(t)
        names = [t.name for t in checked]
        if len(set(names)) != len(names):
            raise InvalidInputError(f"duplicate task names of controller {ctrl!r}: {names}")
        out[ctrl] = checked
    return out


def tasks_metadata(controller: str, tasks: list[TaskInfo]) -> dict[str, str]:
    """The record ``run/<run>/tasks/<controller>``: each task's name, kind, level, rows and units."""
    items = [
        {
            "name": t.name,
            "kind": t.kind,
            "type": t.type,
            "level": int(t.level),
            "dim": int(t.dim),
            "components": list(t.components) or [str(i) for i in range(t.dim)],
            "units": list(t.units),
            "tracking_unit": t.tracking_unit,
        }
        for t in tasks
    ]
    return {
        "controller": controller,
        "tasks": json.dumps(items),
        "rows": str(sum(t.dim for t in tasks)),
        "convention": "task_desired and task_achieved stacked in this order (dim rows per task): "
        "force tasks N and N m, motion tasks their acceleration m/s^2 and rad/s^2; "
        "task_tracking_error one per task (m or rad, tracking_unit), NaN: no target",
    }


def joint_limits_metadata(info: JointLimitInfo) -> dict[str, str]:
    """The record ``run/<run>/joint_limits``: the joints checked, their limits and tolerances."""
    if not isinstance(info, JointLimitInfo):
        raise InvalidInputError(f"joint_limits must be a JointLimitInfo, got {info!r}")
    n_pos, n_vel = len(info.position_joints), len(info.velocity_joints)
    if len(info.lower) != n_pos or len(info.upper) != n_pos or len(info.velocity) != n_vel:
        raise InvalidInputError(
            f"joint_limits: {n_pos} position joints with {len(info.lower)} lower and {len(info.upper)} "
            f"upper limits, {n_vel} velocity joints with {len(info.velocity)} limits (one per joint)"
        )
    try:
        for x in (info.position_tolerance, info.velocity_tolerance, *info.lower, *info.upper, *info.velocity):
            float(x)
    except (TypeError, ValueError) as e:
        raise InvalidInputError(f"joint_limits: limits and tolerances must be numbers ({e})") from None
    return {
        "position": json.dumps(
            [
                {"joint": j, "lower": lo, "upper": hi}
                for j, lo, hi in zip(info.position_joints, info.lower, info.upper, strict=True)
            ]
        ),
        "velocity": json.dumps(
            [{"joint": j, "limit": vm} for j, vm in zip(info.velocity_joints, info.velocity, strict=True)]
        ),
        "position_tolerance": repr(float(info.position_tolerance)),
        "velocity_tolerance": repr(float(info.velocity_tolerance)),
        "convention": "per step: joints beyond a limit by more than the tolerance (rad or m; "
        "rad/s or m/s) and the largest excess (0 inside)",
    }
