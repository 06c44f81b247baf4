"""The sweep file: parsing, validation and its expansion into runs, each with its identity.

A sweep file names a base scenario (shipped name or path), the driving controllers, and the
scenario keys to vary, by their dotted TOML names::

    scenario = "space_arm_reach"
    controllers = ["generalized_transpose", "ideal", "qp"]
    [set]                           # applied to every run
    duration = 0.5
    [vary]                          # lists; the grid is their product
    "gains.kp" = [200.0, 400.0]
    "model_error.inertia_noise" = [0.0, 0.1, 0.2]
    [random]                        # seeded draws, zipped together (one n), crossed with the grid
    "model_error.seed" = { integers = [0, 1000000], n = 8, seed = 0 }

Every (grid point, draw, controller) is one run (:class:`RunSpec`), driven by that controller (as
``wbc compare`` does, one run per driver); its resolved scenario is the base scenario with the
point's values set and that controller as the only one. A run is identified by a hash of that
scenario (canonical TOML), its driver, seed and robot file (:func:`run_hash`): what lets a sweep
resume (:mod:`wbc.studies.sweep`). A key the scenario schema does not know, or a controller the
scenario cannot run, is refused here, with the file's line, rather than failing every run.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wbc.exceptions import ScenarioError, UnknownScenarioError, WbcError
from wbc.sim.scenario import KNOWN_CONTROLLERS, SCENARIOS_DIR, WHOLEBODY, list_scenarios, parse_scenario
from wbc.sim.wholebody_spec import WHOLEBODY_KEYS

SWEEPS_DIR = SCENARIOS_DIR.parent / "sweeps"
"""Folder holding the shipped sweep files."""

RUN_SEED = "seed"
"""The dotted key that sets a run's seed (the initial-state perturbation), not a scenario key."""

DISTRIBUTIONS = ("uniform", "normal", "integers", "choice")

MAX_RUNS = 1_000_000
"""Most runs in one sweep (each is a Dask task and a part file)."""


@dataclass(frozen=True)
class RandomDraw:
    """``[random] KEY = {DIST = [a, b], n = N, seed = S}``: N seeded draws of one key.

    ``uniform = [low, high]``, ``normal = [mean, std]``, ``integers = [low, high)`` or
    ``choice = [values...]``.
    """

    key: str
    distribution: str
    arguments: tuple[Any, ...]
    n: int
    seed: int

    def values(self) -> list[Any]:
        """The N draws (numpy's default generator, seeded)."""
        rng = np.random.default_rng(self.seed)
        a = self.arguments
        if self.distribution == "uniform":
            out = rng.uniform(a[0], a[1], self.n).tolist()
        elif self.distribution == "normal":
            out = rng.normal(a[0], a[1], self.n).tolist()
        elif self.distribution == "integers":
            out = [int(x) for x in rng.integers(a[0], a[1], self.n)]
        else:
            out = [a[int(i)] for i in rng.integers(0, len(a), self.n)]
        return out


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: what a worker needs, and its identity.

    Attributes:
        hash: 16 hex digits of SHA-256 over the resolved scenario TOML, driver and seed.
        point: index of the parameter point (grid × draws).
        draw: index of the random draw, -1 without ``[random]``.
        params: the varied keys and their values at this point.
        controller: the driving controller.
        seed: the run's seed (initial-state perturbation).
        toml: the resolved scenario.
        source: the base scenario's path (for messages).
    """

    hash: str
    point: int
    draw: int
    params: dict[str, Any]
    controller: str
    seed: int
    toml: str
    source: str


@dataclass(frozen=True)
class Sweep:
    """A parsed sweep file.

    Attributes:
        name: the sweep's name (file stem unless given).
        scenario: the base scenario as given (a shipped name or a path).
        scenario_path: its file.
        controllers: the driving controllers.
        fixed: ``[set]`` overrides applied to every run.
        grid: ``[vary]`` key → values (the product is the grid).
        random: ``[random]`` draws (zipped, crossed with the grid).
        seed: run seed when not varied.
        source: the sweep file.
        text: its TOML.
    """

    name: str
    scenario: str
    scenario_path: Path
    controllers: tuple[str, ...]
    fixed: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, list[Any]] = field(default_factory=dict)
    random: tuple[RandomDraw, ...] = ()
    seed: int = 0
    description: str = ""
    source: str = "<string>"
    text: str = ""

    @property
    def parameters(self) -> list[str]:
        """The varied keys: grid first, then random, in file order."""
        return [*self.grid, *(r.key for r in self.random)]

    @property
    def draws(self) -> int:
        """Number of random draws (1 without ``[random]``)."""
        return self.random[0].n if self.random else 1

    def points(self) -> list[tuple[int, dict[str, Any]]]:
        """(draw index or -1, key → value) of every parameter point: grid × draws."""
        keys = list(self.grid)
        drawn = [r.values() for r in self.random]
        out = []
        for combo in itertools.product(*(self.grid[k] for k in keys)):
            base = dict(zip(keys, combo, strict=True))
            if not self.random:
                out.append((-1, base))
                continue
            for i in range(self.draws):
                out.append((i, {**base, **{r.key: v[i] for r, v in zip(self.random, drawn, strict=True)}}))
        return out

    def runs(self) -> list[RunSpec]:
        """Every run: parameter points × controllers, in that order."""
        base = _base_data(self.scenario_path)
        out = []
        for point, (draw, params) in enumerate(self.points()):
            for controller in self.controllers:
                values = {**self.fixed, **params}
                seed = int(values.pop(RUN_SEED, self.seed))
                data = run_scenario_data(base, values, controller)
                text = _dump_toml(data)
                out.append(
                    RunSpec(
                        hash=run_hash(text, controller, seed, robot_digest(data.get("robot"))),
                        point=point,
                        draw=draw,
                        params=params,
                        controller=controller,
                        seed=seed,
                        toml=text,
                        source=str(self.scenario_path),
                    )
                )
        return out


def run_scenario_data(base: Mapping[str, Any], values: Mapping[str, Any], controller: str) -> dict[str, Any]:
    """The resolved scenario of one run, as a TOML dictionary: ``base`` with the dotted keys of
    ``values`` set and ``controller`` its only controller and driver. A run of another controller
    than ``wholebody`` leaves out the keys only that one reads (``[[tasks]]``, ``[wholebody]``,
    ``joint_limits``: a scenario without it refuses them), so that one sweep compares the whole-body
    controller with the others on a scenario written for it."""
    data = _with_overrides(base, values)
    if controller != WHOLEBODY:
        for key in WHOLEBODY_KEYS:
            data.pop(key, None)
    data["controllers"] = [controller]
    data["driver"] = controller
    return data


def run_hash(scenario_toml: str, driver: str, seed: int, robot: str = "") -> str:
    """The identity of a run: SHA-256 of its resolved scenario, driver, seed and the digest of its
    robot's URDF (16 hex digits)."""
    payload = json.dumps(
        {"scenario": scenario_toml, "driver": driver, "seed": int(seed), "robot": robot}, sort_keys=True
    )
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def _dump_toml(data: dict) -> str:
    """Canonical TOML of a scenario dictionary (keys sorted at every level: the hash does not depend
    on the order the keys were written or set in)."""
    import tomli_w

    def canonical(value):
        if isinstance(value, dict):
            return {k: canonical(value[k]) for k in sorted(value)}
        if isinstance(value, list):
            return [canonical(v) for v in value]
        return value

    return tomli_w.dumps(canonical(data))


def _base_data(path: Path) -> dict[str, Any]:
    """The base scenario as a TOML dictionary, with a relative robot path made absolute (the
    resolved scenario no longer depends on where its file was)."""
    text = path.read_text()
    data = tomllib.loads(text)
    robot = data.get("robot")
    if isinstance(robot, str) and not Path(robot).is_absolute() and (path.parent / robot).is_file():
        data["robot"] = str((path.parent / robot).resolve())
    return data


def _file_digest(path: str) -> str:
    try:
        stat = os.stat(path)
    except OSError:
        return ""
    return _digest(path, stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=256)
def _digest(path: str, mtime_ns: int, size: int) -> str:
    """SHA-256 of a file, cached per (path, modification time, size)."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return ""


def robot_digest(robot: Any) -> str:
    """SHA-256 of the URDF a scenario's ``robot`` names (a catalog name or a path), "" when it
    names none: a changed robot file makes new runs, not a resumed sweep."""
    if not isinstance(robot, str):
        return ""
    try:
        from wbc.model.catalog import robot_spec

        path = str(robot_spec(robot).urdf)
    except WbcError:
        path = robot
    return _file_digest(path)


def _with_overrides(base: Mapping[str, Any], values: Mapping[str, Any]) -> dict[str, Any]:
    """A deep copy of ``base`` with dotted keys set (tables created as needed)."""
    data = json.loads(json.dumps(base))  # TOML values are JSON values (dates aside: none in scenarios)
    for dotted, value in values.items():
        parts = dotted.split(".")
        table = data
        for part in parts[:-1]:
            table = table.setdefault(part, {})
            if not isinstance(table, dict):
                raise ScenarioError(f"{dotted}: {part!r} of the scenario is not a table", key=dotted)
        table[parts[-1]] = value
    return data


def _line(text: str, key: str) -> int | None:
    """1-based line where ``key`` (quoted or bare) is assigned in a sweep file."""
    for n, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped.startswith((f'"{key}"', f"'{key}'", f"{key} ", f"{key}=")) and "=" in stripped:
            return n
    return None


_SWEEP_KEYS = {
    "name": str,
    "description": str,
    "scenario": str,
    "controllers": list,
    "seed": int,
    "set": dict,
    "vary": dict,
    "random": dict,
}


def parse_sweep(text: str, source: str = "<string>") -> Sweep:
    """Parse and validate a sweep file.

    Raises:
        ScenarioError: invalid TOML, unknown keys (of the sweep or of the scenario), empty lists,
            bad distributions, too many runs — with the file, key and line.
        UnknownScenarioError: the base scenario is neither shipped nor a file.
    """

    def error(key: str, message: str) -> ScenarioError:
        return ScenarioError(f"{key}: {message}", path=source, key=key, line=_line(text, key))

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"invalid TOML: {exc}", path=source) from exc
    for key, value in data.items():
        if key not in _SWEEP_KEYS:
            raise error(key, f"unknown key; valid keys of a sweep file: {', '.join(_SWEEP_KEYS)}")
        want = _SWEEP_KEYS[key]
        if not isinstance(value, want) or isinstance(value, bool):
            kind = {str: "string", list: "array", int: "integer", dict: "table"}[want]
            raise error(key, f"must be a {kind}, got {type(value).__name__} {value!r}")
    if "scenario" not in data:
        raise ScenarioError(
            "missing required key 'scenario' (a shipped scenario name or a path)", path=source, key="scenario"
        )
    path = Path(data["scenario"])
    if not path.is_absolute() and source not in ("<string>", "") and (Path(source).parent / path).is_file():
        path = Path(source).parent / path
    if not path.is_file():
        shipped = SCENARIOS_DIR / f"{data['scenario']}.toml"
        if not shipped.is_file():
            raise UnknownScenarioError(data["scenario"], list_scenarios())
        path = shipped
    base_text = path.read_text()
    base = parse_scenario(base_text, str(path))
    controllers = data.get("controllers", list(base.controllers))
    bad = [c for c in controllers if c not in KNOWN_CONTROLLERS]
    if bad or not controllers or len(set(controllers)) != len(controllers):
        raise error(
            "controllers", f"must be distinct names among {', '.join(KNOWN_CONTROLLERS)}, got {controllers!r}"
        )
    if data.get("seed", 0) < 0:
        raise error("seed", f"must be an integer >= 0, got {data['seed']}")

    reserved = ("controllers", "driver", "name")
    fixed = dict(data.get("set", {}))
    grid: dict[str, list[Any]] = {}
    for key, values in data.get("vary", {}).items():
        if not isinstance(values, list) or not values:
            raise error(key, f"[vary] values must be a non-empty array, got {values!r}")
        grid[key] = values
    random = []
    for key, spec in data.get("random", {}).items():
        random.append(_parse_draw(key, spec, error))
    if random and len({r.n for r in random}) > 1:
        raise error(
            random[1].key,
            f"every [random] entry must have the same n (draws are zipped), got {[r.n for r in random]}",
        )
    keys = [*fixed, *grid, *(r.key for r in random)]
    seen = set()
    for key in keys:
        if key in seen:
            raise error(key, "set in more than one of [set], [vary], [random]")
        seen.add(key)
        if key in reserved:
            raise error(key, "cannot be varied (the sweep sets it per run); use the sweep's `controllers`")
        if key == RUN_SEED:
            continue
        _check_key(base_text, path, key, error)
    seeds = grid.get(RUN_SEED, [fixed[RUN_SEED]] if RUN_SEED in fixed else [])
    for r in random:
        if r.key == RUN_SEED:
            if r.distribution not in ("integers", "choice"):
                raise error(RUN_SEED, "the run seed must be drawn with `integers` or `choice`")
            seeds = [*seeds, *(r.arguments if r.distribution == "choice" else ())]
            if r.distribution == "integers" and r.arguments[0] < 0:
                seeds.append(r.arguments[0])
    if any(not isinstance(v, int) or isinstance(v, bool) or v < 0 for v in seeds):
        raise error(RUN_SEED, f"the run seed must be integers >= 0, got {seeds!r}")
    _check_controllers(controllers, fixed, path, data["scenario"], error)
    n = math.prod(len(v) for v in grid.values()) * (random[0].n if random else 1) * len(controllers)
    if n > MAX_RUNS:
        raise ScenarioError(f"the sweep has {n} runs, more than {MAX_RUNS}", path=source)
    return Sweep(
        name=data.get("name", Path(source).stem if source not in ("<string>", "") else "sweep"),
        description=data.get("description", ""),
        scenario=data["scenario"],
        scenario_path=path,
        controllers=tuple(controllers),
        fixed=fixed,
        grid=grid,
        random=tuple(random),
        seed=data.get("seed", 0),
        source=source,
        text=text,
    )


def _parse_draw(key: str, spec: Any, error) -> RandomDraw:
    if not isinstance(spec, dict):
        raise error(key, f"must be a table {{uniform = [a, b], n = N, seed = S}}, got {spec!r}")
    dists = [d for d in DISTRIBUTIONS if d in spec]
    extra = set(spec) - {*DISTRIBUTIONS, "n", "seed"}
    if len(dists) != 1 or extra:
        raise error(key, f"needs exactly one of {', '.join(DISTRIBUTIONS)} plus n and seed, got {spec!r}")
    dist = dists[0]
    args = spec[dist]
    n, seed = spec.get("n"), spec.get("seed", 0)
    if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= MAX_RUNS:
        raise error(key, f"n must be an integer in [1, {MAX_RUNS}], got {n!r}")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise error(key, f"seed must be an integer >= 0, got {seed!r}")
    if not isinstance(args, list) or not args:
        raise error(key, f"{dist} must be a non-empty array, got {args!r}")
    if dist != "choice":
        numeric = all(
            isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a) for a in args
        )
        if len(args) != 2 or not numeric:
            raise error(key, f"{dist} must be two finite numbers, got {args!r}")
        if dist in ("uniform", "integers") and not args[0] < args[1]:
            raise error(key, f"{dist} = [low, high] needs low < high, got {args!r}")
        if dist == "normal" and args[1] < 0:
            raise error(key, f"normal = [mean, std] needs std >= 0, got {args!r}")
        if dist == "integers" and not all(isinstance(a, int) for a in args):
            raise error(key, f"integers = [low, high) must be integers, got {args!r}")
    return RandomDraw(key, dist, tuple(args), n, seed)


def _check_key(base_text: str, path: Path, key: str, error) -> None:
    """Refuse a dotted key the scenario schema does not know (a typo would fail every run)."""
    try:
        data = _with_overrides(tomllib.loads(base_text), {key: _PROBE})
    except ScenarioError as exc:
        raise error(key, str(exc)) from None
    try:
        parse_scenario(_dump_toml(data), str(path))
    except ScenarioError as exc:
        known = exc.key is not None and (key == exc.key or key.startswith(exc.key + "."))
        message = str(exc)
        if "unknown key" in message and known:  # the probe's own path and line would mislead
            raise error(key, f"not a scenario key ({message[message.index('unknown key') :]})") from None
    except WbcError:
        pass


def _check_controllers(controllers, fixed: Mapping[str, Any], path: Path, name: str, error) -> None:
    """Refuse a controller the scenario (with the ``[set]`` values) cannot run, e.g. the
    generalized transpose with ``[[contacts]]`` (each of its runs would fail)."""
    values = {k: v for k, v in fixed.items() if k != RUN_SEED}
    base = _base_data(path)
    for controller in controllers:
        try:
            parse_scenario(_dump_toml(run_scenario_data(base, values, controller)), str(path))
        except ScenarioError as exc:
            if exc.key == "controllers":
                reason = str(exc).split("controllers: ", 1)[-1]
                raise error("controllers", f"{controller!r} cannot run scenario {name!r}: {reason}") from None
        except WbcError:
            pass


_PROBE = "__wbc_probe__"
"""A value no scenario key accepts: parsing then fails on the key name or on the value's type."""


def load_sweep(name_or_path: str | os.PathLike) -> Sweep:
    """A shipped sweep by name (``wbc/data/sweeps``), or a sweep file by path.

    Raises:
        ScenarioError: the file is missing or invalid.
    """
    path = Path(name_or_path)
    if not path.is_file():
        shipped = SWEEPS_DIR / f"{name_or_path}.toml"
        if not shipped.is_file():
            names = ", ".join(list_sweeps())
            raise ScenarioError(
                f"sweep {str(name_or_path)!r} is neither a file nor a shipped sweep ({names})",
                path=str(name_or_path),
            )
        path = shipped
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"cannot read sweep file: {exc}", path=str(path)) from exc
    return parse_sweep(text, str(path))


def list_sweeps() -> list[str]:
    """Names of the shipped sweeps."""
    return sorted(p.stem for p in SWEEPS_DIR.glob("*.toml"))
