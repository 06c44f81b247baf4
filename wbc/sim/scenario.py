"""Scenarios: TOML files that describe a closed-loop simulation run.

A scenario names the robot, its passive joints, the initial state, gravity, the end-effector task,
the target (a fixed point, a trajectory, or a force profile), gains, torque limits, the time step
and duration, and the controllers to evaluate. Unknown keys and out-of-range values are errors that
name the key and the line of the file. See ``docs/scenarios.md`` for every key.

Example (``scenarios/space_arm_reach.toml``)::

    name = "space_arm_reach"
    robot = "space_arm"
    gravity = false
    dt = 0.001          # s
    duration = 5.0      # s

    [initial]
    joints = { joint2 = 0.6, joint4 = -1.2, joint6 = 0.8 }

    [task]
    frame = "ee"
    axes = "linear"

    [target]
    type = "point"
    offset = [0.3, -0.2, -0.3]   # m, from the initial end-effector position

    [gains]
    kp = 200.0   # N/m
    kd = 150.0   # N·s/m

The scenario's types and key names are in :mod:`wbc.sim.scenario_types`, the line-numbered checks
in :mod:`wbc.sim.scenario_checks`, the ``wholebody`` controller's keys in
:mod:`wbc.sim.wholebody_spec`; this module parses and loads (the names of all four are importable
from here).
"""

from __future__ import annotations

import os
import re
import tomllib
from pathlib import Path
from typing import Any

from wbc.data import data_dir
from wbc.exceptions import InvalidInputError, ScenarioError, UnknownScenarioError
from wbc.model.contacts import KINDS as CONTACT_KINDS
from wbc.model.contacts import Contact, as_contacts
from wbc.sim.scenario_checks import ScenarioChecker, contact_line
from wbc.sim.scenario_types import (
    CONTACT_CONTROLLERS,
    CONTROLLERS,
    DEFAULT_BAUMGARTE,
    INTEGRATORS,
    KNOWN_CONTROLLERS,
    MAX_DURATION,
    MAX_STEPS,
    PLANTS,
    TARGET_TYPES,
    WHOLEBODY,
    ModelPerturbation,
    Scenario,
    Target,
    steps_problem,
)
from wbc.sim.wholebody_spec import WholeBodySpec, parse_wholebody

__all__ = [
    "CONTACT_CONTROLLERS",
    "CONTROLLERS",
    "DEFAULT_BAUMGARTE",
    "INTEGRATORS",
    "KNOWN_CONTROLLERS",
    "MAX_DURATION",
    "MAX_STEPS",
    "PLANTS",
    "SCENARIOS_DIR",
    "TARGET_TYPES",
    "WHOLEBODY",
    "ModelPerturbation",
    "Scenario",
    "Target",
    "WholeBodySpec",
    "contact_line",
    "list_scenarios",
    "load_scenario",
    "parse_scenario",
]

SCENARIOS_DIR: Path = data_dir("scenarios")
"""Folder holding the shipped scenarios."""


def _task_dim(robot: str, axes) -> int:
    """Task dimension of a scenario: its axes, else the catalog robot's default, else linear (3)."""
    if axes is None:
        from wbc.model.catalog import ROBOTS

        axes = ROBOTS[robot].task_axes if robot in ROBOTS else "linear"
    return 3 if axes in ("linear", "angular") else 6 if axes == "full" else len(axes)


# ---------------------------------------------------------------- schema
_TOP = {
    "name": str,
    "description": str,
    "robot": str,
    "allow_invalid_inertia": bool,
    "free_flyer": bool,
    "passive": list,
    "gravity": bool,
    "dt": float,
    "duration": float,
    "integrator": str,
    "plant": str,
    "controllers": list,
    "driver": str,
    "null_damping": float,
    "null_stiffness": float,
    "settle_tolerance": float,
    "initial": dict,
    "task": dict,
    "target": dict,
    "gains": dict,
    "limits": dict,
    "contacts": list,
    "contact_settings": dict,
    "model": dict,
    "model_error": dict,
    "tasks": list,
    "wholebody": dict,
    "joint_limits": bool,
}
_INITIAL = {
    "joints": dict,
    "q": list,
    "v": list,
    "base_position": list,
    "base_orientation_xyzw": list,
    "perturbation": float,
    "ground": bool,
}
_CONTACT = {
    "frame": str,
    "kind": str,
    "friction": float,
    "half_length": float,
    "half_width": float,
    "min_normal_force": float,
    "friction_sides": int,
}
_CONTACT_SETTINGS = {"baumgarte_kp": float, "baumgarte_kd": float}
_TASK = {"frame": str, "axes": (str, list)}
_TARGET = {
    "type": str,
    "position": list,
    "offset": list,
    "radius": float,
    "period": float,
    "normal": list,
    "force": list,
    "amplitude": list,
}
_GAINS = {"kp": (float, list), "kd": (float, list)}
_LIMITS = {"torque": list, "scale": float}
_MODEL = {"base_mass_scale": float, "base_mass_ratio": float}
_MODEL_ERROR = {"mass_scale": float, "inertia_noise": float, "com_offset": float, "seed": int}
MAX_MASS_SCALE = 100.0
"""Largest ``[model_error] mass_scale`` and ``[model] base_mass_scale`` (and smallest: 1/100)."""
MAX_INERTIA_NOISE = 0.9
"""Largest ``[model_error] inertia_noise``: factors 1 ± n stay positive."""
MAX_COM_OFFSET = 1.0
"""Largest ``[model_error] com_offset``, m."""


MAX_NAME_LENGTH = 100
"""Longest scenario name accepted, characters (it is part of the recording's file name)."""
MAX_GAIN = 1e9
"""Largest gain accepted (N/m for kp, N·s/m for kd): far beyond any stable 1 kHz loop, far below
the float64 overflow of Kp (x_target − x)."""


def parse_scenario(text: str, source: str = "<string>") -> Scenario:
    """Parse and validate a scenario from TOML text.

    Raises:
        ScenarioError: invalid TOML, unknown key, wrong type, out-of-range value — the message names
            the key and the line.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        match = re.search(r"line (\d+)", str(exc))
        raise ScenarioError(
            f"invalid TOML: {exc}", path=source, line=int(match.group(1)) if match else None
        ) from exc
    except RecursionError:
        raise ScenarioError(
            "invalid TOML: arrays or tables nested too deeply (a scenario needs at most 3 levels)",
            path=source,
        ) from None
    c = ScenarioChecker(text, source)
    c.table(data, _TOP, "")
    if "robot" not in data:
        raise ScenarioError(
            "missing required key 'robot' (a shipped robot name, \"example-robot-data:NAME\" or a URDF path)",
            path=source,
            key="robot",
        )
    if "name" in data and (
        not data["name"].strip()
        or re.search(r"[/\\\x00-\x1f\x7f]", data["name"])
        or data["name"].strip(".") == ""
        or len(data["name"]) > MAX_NAME_LENGTH
    ):
        raise c.error(
            "",
            "name",
            f"must be a non-empty name of at most {MAX_NAME_LENGTH} characters without path "
            f"separators or control characters (it names the recording file), got "
            f"{data['name'][:80]!r}{'…' if len(data['name']) > 80 else ''}",
        )
    kw: dict[str, Any] = {
        "name": data.get("name", Path(source).stem),
        "robot": data["robot"],
        "source": source,
        "toml_text": text,
    }
    for key in ("description", "free_flyer", "gravity", "driver", "allow_invalid_inertia"):
        if key in data:
            kw[key] = data[key]
    if "passive" in data:
        if not all(isinstance(x, str) for x in data["passive"]):
            raise c.error("", "passive", "must be an array of joint names")
        kw["passive"] = tuple(data["passive"])
    if "dt" in data:
        kw["dt"] = c.positive(data["dt"], "", "dt", upper=0.1)
    if "duration" in data:
        kw["duration"] = c.positive(data["duration"], "", "duration", upper=MAX_DURATION)
    problem = steps_problem(kw.get("dt", Scenario.dt), kw.get("duration", Scenario.duration))
    if problem:
        raise c.error("", "duration" if "duration" in data else "dt", problem)
    if "null_damping" in data:
        kw["null_damping"] = c.positive(data["null_damping"], "", "null_damping", allow_zero=True)
    if "null_stiffness" in data:
        kw["null_stiffness"] = c.positive(data["null_stiffness"], "", "null_stiffness", allow_zero=True)
    if "contacts" in data:
        kw["contacts"] = _parse_contacts(c, data["contacts"])
    settings = c.table(data.get("contact_settings", {}), _CONTACT_SETTINGS, "contact_settings")
    if settings:
        if not kw.get("contacts"):
            key = next(iter(settings))
            raise c.error("contact_settings", key, "contact settings without any [[contacts]] entry")
        kp = settings.get("baumgarte_kp", DEFAULT_BAUMGARTE[0])
        kd = settings.get("baumgarte_kd", DEFAULT_BAUMGARTE[1])
        kw["baumgarte"] = (
            c.positive(kp, "contact_settings", "baumgarte_kp", allow_zero=True),
            c.positive(kd, "contact_settings", "baumgarte_kd", allow_zero=True),
        )
    if "settle_tolerance" in data:
        kw["settle_tolerance"] = c.positive(data["settle_tolerance"], "", "settle_tolerance")
    if "integrator" in data:
        if data["integrator"] not in INTEGRATORS:
            raise c.error(
                "", "integrator", f"must be one of {', '.join(INTEGRATORS)}, got {data['integrator']!r}"
            )
        kw["integrator"] = data["integrator"]
    if "plant" in data:
        if data["plant"] not in PLANTS:
            raise c.error("", "plant", f"must be one of {', '.join(PLANTS)}, got {data['plant']!r}")
        kw["plant"] = data["plant"]
    if "controllers" in data:
        ctrls = data["controllers"]
        bad = [x for x in ctrls if x not in KNOWN_CONTROLLERS]
        if bad or not ctrls or len(set(ctrls)) != len(ctrls):
            raise c.error(
                "",
                "controllers",
                f"must be distinct names among {', '.join(KNOWN_CONTROLLERS)}, got {ctrls!r}",
            )
        if kw.get("contacts") and "generalized_transpose" in ctrls:
            raise c.error(
                "",
                "controllers",
                "generalized_transpose is not defined for a robot in contact with its "
                "environment (the generalized Jacobian assumes a free-floating system); "
                f"use {list(CONTACT_CONTROLLERS)}",
            )
        kw["controllers"] = tuple(ctrls)
    elif kw.get("contacts"):
        kw["controllers"] = CONTACT_CONTROLLERS
    controllers = kw.get("controllers", CONTROLLERS)
    driver = kw.get("driver", "ideal" if "ideal" in controllers else controllers[0])
    if driver not in controllers:
        raise c.error(
            "", "driver", f"must be one of the scenario's controllers {list(controllers)}, got {driver!r}"
        )
    kw["driver"] = driver

    initial = c.table(data.get("initial", {}), _INITIAL, "initial")
    if "joints" in initial:
        joints = initial["joints"]
        for name, value in joints.items():
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise c.error("initial", "joints", f"value of joint {name!r} must be a number (rad or m)")
            if not abs(value) < float("inf"):
                raise c.error("initial", "joints", f"value of joint {name!r} must be finite, got {value}")
        kw["initial_joints"] = {k: float(v) for k, v in joints.items()}
    if "q" in initial:
        kw["initial_q"] = c.numbers(initial["q"], "initial", "q")
    if "v" in initial:
        kw["initial_v"] = c.numbers(initial["v"], "initial", "v")
    if "base_position" in initial:
        kw["base_position"] = c.numbers(initial["base_position"], "initial", "base_position", 3)
    if "base_orientation_xyzw" in initial:
        quat = c.numbers(initial["base_orientation_xyzw"], "initial", "base_orientation_xyzw", 4)
        norm = sum(x * x for x in quat) ** 0.5
        if abs(norm - 1) > 1e-6:
            raise c.error(
                "initial", "base_orientation_xyzw", f"must be a unit quaternion, norm is {norm:.6g}"
            )
        kw["base_orientation_xyzw"] = quat
    if "perturbation" in initial:
        kw["perturbation"] = c.positive(initial["perturbation"], "initial", "perturbation", allow_zero=True)
    if initial.get("ground"):
        if not kw.get("contacts"):
            raise c.error(
                "initial",
                "ground",
                "needs at least one [[contacts]] entry (the lowest contact frame is put at z = 0)",
            )
        if "q" in initial:
            raise c.error(
                "initial", "ground", "cannot be combined with [initial] q (give the base height in q instead)"
            )
        kw["ground"] = True

    task = c.table(data.get("task", {}), _TASK, "task")
    if "frame" in task:
        kw["frame"] = task["frame"]
    if "axes" in task:
        axes = task["axes"]
        if isinstance(axes, list):
            if (
                not all(isinstance(a, int) and not isinstance(a, bool) and 0 <= a <= 5 for a in axes)
                or len(set(axes)) != len(axes)
                or not axes
            ):
                raise c.error("task", "axes", f"row indices must be distinct integers in 0..5, got {axes!r}")
            axes = tuple(axes)
        elif axes not in ("linear", "angular", "full"):
            raise c.error("task", "axes", f"must be 'linear', 'angular', 'full' or row indices, got {axes!r}")
        kw["axes"] = axes

    target = c.table(data.get("target", {}), _TARGET, "target")
    tkw: dict[str, Any] = {}
    if "type" in target:
        if target["type"] not in TARGET_TYPES:
            raise c.error(
                "target", "type", f"must be one of {', '.join(TARGET_TYPES)}, got {target['type']!r}"
            )
        tkw["type"] = target["type"]
    for key in ("position", "offset", "normal"):
        if key in target:
            tkw[key] = c.numbers(target[key], "target", key, 3)
    for key in ("force", "amplitude"):
        if key in target:
            tkw[key] = c.numbers(target[key], "target", key)
    for key in ("radius", "period"):
        if key in target:
            tkw[key] = c.positive(target[key], "target", key)
    if tkw.get("type") == "force" and "force" not in tkw:
        raise c.error("target", "type", "a 'force' target needs target.force (N or N·m per task row)")
    if "normal" in tkw and not any(tkw["normal"]):
        raise c.error("target", "normal", "the circle's plane normal must not be the zero vector")
    kw["target"] = Target(**tkw)

    gains = c.table(data.get("gains", {}), _GAINS, "gains")
    for key in ("kp", "kd"):
        if key in gains:
            value = gains[key]
            if isinstance(value, list):
                value = c.numbers(value, "gains", key)
                if any(not 0 <= x <= MAX_GAIN for x in value):
                    raise c.error("gains", key, f"must be >= 0 and <= {MAX_GAIN:g}")
            else:
                value = c.positive(value, "gains", key, allow_zero=True, upper=MAX_GAIN)
            kw[key] = value

    # lengths that depend on the task dimension m: checked here, with the line, rather than when
    # the run starts (after its recording is created)
    m = _task_dim(kw["robot"], kw.get("axes"))
    for key in ("kp", "kd"):
        value = kw.get(key)
        if isinstance(value, tuple) and len(value) not in (1, m):
            raise c.error(
                "gains", key, f"must be a number or {m} numbers (one per task row), got {len(value)} numbers"
            )
    tg = kw["target"]
    if tg.type == "force":
        if len(tg.force) != m:
            raise c.error(
                "target", "force", f"must have {m} values (N or N·m, one per task row), got {len(tg.force)}"
            )
        if tg.amplitude and len(tg.amplitude) != m:
            raise c.error(
                "target",
                "amplitude",
                f"must have {m} values (N or N·m, one per task row), got {len(tg.amplitude)}",
            )

    limits = c.table(data.get("limits", {}), _LIMITS, "limits")
    if "torque" in limits:
        values = c.numbers(limits["torque"], "limits", "torque")
        if any(x < 0 for x in values):
            raise c.error("limits", "torque", "symmetric limits must be >= 0 (N or N·m)")
        kw["torque_limits"] = values
    if "scale" in limits:
        kw["torque_limit_scale"] = c.positive(limits["scale"], "limits", "scale")
    _parse_model(c, data, kw)
    parse_wholebody(c, data, kw)
    return Scenario(**kw)


def _parse_model(c: ScenarioChecker, data: dict, kw: dict[str, Any]) -> None:
    """The ``[model]`` and ``[model_error]`` tables into ``kw``."""

    def scale(table: str, key: str, value: float) -> float:
        value = float(value)
        if not 1.0 / MAX_MASS_SCALE <= value <= MAX_MASS_SCALE:  # also rejects NaN
            raise c.error(
                table,
                key,
                f"must be a factor in [{1 / MAX_MASS_SCALE:g}, {MAX_MASS_SCALE:g}] (> 0: a mass "
                f"cannot vanish or turn negative), got {value}",
            )
        return value

    model = c.table(data.get("model", {}), _MODEL, "model")
    if "base_mass_scale" in model:
        kw["base_mass_scale"] = scale("model", "base_mass_scale", model["base_mass_scale"])
    if "base_mass_ratio" in model:
        if "base_mass_scale" in model:
            raise c.error("model", "base_mass_ratio", "give base_mass_scale or base_mass_ratio, not both")
        kw["base_mass_ratio"] = c.positive(model["base_mass_ratio"], "model", "base_mass_ratio", upper=1e4)
    error = c.table(data.get("model_error", {}), _MODEL_ERROR, "model_error")
    pkw: dict[str, Any] = {}
    if "mass_scale" in error:
        pkw["mass_scale"] = scale("model_error", "mass_scale", error["mass_scale"])
    if "inertia_noise" in error:
        pkw["inertia_noise"] = c.positive(
            error["inertia_noise"], "model_error", "inertia_noise", allow_zero=True, upper=MAX_INERTIA_NOISE
        )
    if "com_offset" in error:
        pkw["com_offset"] = c.positive(
            error["com_offset"], "model_error", "com_offset", allow_zero=True, upper=MAX_COM_OFFSET
        )
    if "seed" in error:
        if error["seed"] < 0:
            raise c.error("model_error", "seed", f"must be an integer >= 0, got {error['seed']}")
        pkw["seed"] = int(error["seed"])
    kw["model_error"] = ModelPerturbation(**pkw)


def _parse_contacts(c: ScenarioChecker, entries: list) -> tuple[Contact, ...]:
    """The ``[[contacts]]`` array of tables as Contact objects (line-numbered errors)."""
    out = []
    for _, entry, error in c.entries("contacts", entries, _CONTACT):
        if "frame" not in entry:
            raise error(None, "missing required key 'frame' (the robot frame held by the environment)")
        if not entry["frame"].strip():
            raise error("frame", "must be a non-empty frame name")
        kind = entry.get("kind", "surface")
        if kind not in CONTACT_KINDS:
            raise error("kind", f"must be one of {', '.join(CONTACT_KINDS)}, got {kind!r}")
        values: dict[str, Any] = {"frame": entry["frame"], "kind": kind}
        for key in ("friction", "half_length", "half_width", "min_normal_force"):
            if key in entry:
                value = float(entry[key])
                zero_ok = key == "min_normal_force"
                if not (value >= 0 if zero_ok else value > 0) or value == float("inf"):
                    raise error(
                        key,
                        f"must be a finite number {'>= 0' if zero_ok else '> 0'} "
                        f"({'N' if zero_ok else 'm' if 'half' in key else 'dimensionless'}), "
                        f"got {entry[key]!r}",
                    )
                values[key] = value
        if "friction_sides" in entry:
            if entry["friction_sides"] < 3:
                raise error("friction_sides", f"must be an integer >= 3, got {entry['friction_sides']}")
            values["friction_sides"] = entry["friction_sides"]
        try:
            out.append(Contact(**values))
        except InvalidInputError as exc:
            raise error(None, str(exc)) from None
    try:
        return as_contacts(out)
    except InvalidInputError as exc:
        frames = [x.frame for x in out]
        dup = next(i for i, f in enumerate(frames) if f in frames[:i])
        raise c.entry_error("contacts", dup, "frame", str(exc)) from None


def load_scenario(name_or_path: str | os.PathLike) -> Scenario:
    """A shipped scenario by name, or a TOML file by path.

    Raises:
        UnknownScenarioError: neither a shipped name nor an existing file (lists shipped names).
        ScenarioError: the file is invalid.
    """
    path = Path(name_or_path)
    if not path.is_file():
        shipped = SCENARIOS_DIR / f"{name_or_path}.toml"
        if shipped.is_file():
            path = shipped
        else:
            raise UnknownScenarioError(str(name_or_path), list_scenarios())
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"cannot read scenario: {exc}", path=str(path)) from exc
    return parse_scenario(text, str(path))


def list_scenarios() -> list[str]:
    """Names of the shipped scenarios."""
    return sorted(p.stem for p in SCENARIOS_DIR.glob("*.toml"))
