"""``wbc bench --fuzz``: the solve time of the QP controllers on random, extreme and hostile inputs.

A control loop at 1 kHz needs every ``solve`` to return within a bound whatever it is given. This
benchmark calls ``solve`` N times per *case* — a controller on a robot — with inputs drawn as a
careless or hostile user would give them, and reports per case: the calls, the CPU time of the
solving thread (``time.thread_time``: the solve's own cost, without waits for a core) as median,
p99 and maximum, the largest wall-clock time, how many calls took more than 2 ms, non-finite
torques, torque-limit violations, what each call returned (status, backend status, fallback) and
the time per code path, and the slowest inputs in full, so that they can be replayed
(:func:`replay`, ``wbc bench --fuzz-replay JSON``).

Cases (:func:`fuzz_cases`): :class:`~wbc.control.qp.QPController` on every shipped robot with its
default task, and on Panda and Talos of example-robot-data when installed;
:class:`~wbc.control.contact_qp.ContactQPController` on the standing humanoid (both soles, surface
contacts with friction and CoP limits), the dual-arm satellite braced by a grasp, and Talos standing
(example-robot-data). Each case builds one controller per torque-limit scale (1, 0.1 and 0.01 times
the robot's limits: limits that bind), kept across the calls as a control loop keeps it.

One input (:func:`draw_input`):

* q: a random configuration (:meth:`wbc.model.robot.Robot.random_configuration`), or the neutral,
  stretched (singular) pose plus noise of 1e-14 … 1e-1, or (contact cases) the scenario's stance
  plus joint noise of 1e-6 … 1e-1;
* v: Gaussian times 10^U(−3, 3) (m/s, rad/s), zero in 5 % of the calls;
* F_d: a random direction times a magnitude that is zero (3 %), subnormal or the smallest normal
  float (3 %), log-uniform in 1e-300 … 1e300 (47 %) or in 1e-3 … 1e6 N (47 %);
* Γ₀ in 30 % of the calls, drawn as F_d;
* the torque-limit scale: 1 (70 %), 0.1 (15 %), 0.01 (15 %).

Every call of a case goes to the same controllers in sequence, so that the warm start carries over
from one random input to the next (the worst case of a persistent controller). The first
:data:`WARMUP` calls of each controller, on a moderate input, are not counted (imports and
first-call allocations). A benchmark, not a test: the times depend on the machine and its load.
"""

from __future__ import annotations

import collections
import json
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wbc.exceptions import InvalidInputError, WbcError

__all__ = [
    "BOUND_S",
    "FuzzCase",
    "FuzzInput",
    "FuzzResult",
    "draw_input",
    "format_fuzz",
    "norm",
    "fuzz_case",
    "fuzz_cases",
    "fuzz_document",
    "replay",
    "run_fuzz",
]

BOUND_S = 2e-3
"""The per-solve bound a 1 kHz loop needs, s: calls above it are counted."""
DEFAULT_N = 100_000
"""Inputs per case of ``wbc bench --fuzz``."""
QUICK_N = 500
"""Inputs per case with ``--quick``."""
WARMUP = 3
"""Uncounted first calls of each controller."""
LIMIT_SCALES = (1.0, 0.1, 0.01)
"""Torque limits of a case's controllers, times the robot's."""
LIMIT_WEIGHTS = (0.7, 0.15, 0.15)
KEEP_WORST = 5
"""Slowest inputs kept per case (with the input before each, for the warm start)."""
EXTRA_ROBOTS = ("example-robot-data:panda", "example-robot-data:talos")
CONTACT_SCENARIOS = ("humanoid_standing_push", "dual_arm_satellite_braced", "talos_standing_push")
TINY = (5e-324, 1e-310, 2.2250738585072014e-308)
"""Subnormal forces and the smallest normal float64."""


# ---------------------------------------------------------------------------------- cases


@dataclass(frozen=True)
class FuzzCase:
    """One controller on one robot: ``kind`` is ``"qp"`` (free floating, ``target`` a robot name)
    or ``"contact_qp"`` (``target`` a scenario with contacts)."""

    kind: str
    target: str

    @property
    def name(self) -> str:
        return f"{self.kind}:{self.target}"

    @property
    def controller(self) -> str:
        return "QPController" if self.kind == "qp" else "ContactQPController"


def fuzz_cases() -> list[FuzzCase]:
    """Every case, in order: the free-floating QP on the shipped robots and two of
    example-robot-data, then the contact QP on the contact scenarios."""
    from wbc.model.catalog import ROBOTS

    free = [FuzzCase("qp", r) for r in (*ROBOTS, *EXTRA_ROBOTS)]
    return free + [FuzzCase("contact_qp", s) for s in CONTACT_SCENARIOS]


def case_by_name(name: str) -> FuzzCase:
    """The case ``"qp:<robot>"`` or ``"contact_qp:<scenario>"``.

    Raises:
        InvalidInputError: another form, or a kind that does not exist.
    """
    kind, _, target = name.partition(":")
    if kind not in ("qp", "contact_qp") or not target:
        known = ", ".join(c.name for c in fuzz_cases())
        raise InvalidInputError(
            f"unknown fuzz case {name!r}: use qp:<robot> or contact_qp:<scenario> ({known})"
        )
    return FuzzCase(kind, target)


@dataclass
class _Setup:
    """A case, built: its robot, task rows, one controller per limit scale and (contact cases)
    the scenario's stance."""

    robot: Any
    m: int
    controllers: dict[float, Any]
    stance: np.ndarray | None = None


def build_case(case: FuzzCase) -> _Setup:
    """Robot, task and controllers of a case.

    Raises:
        WbcError: the robot or scenario is not available (e.g. example-robot-data missing).
    """
    import wbc

    if case.kind == "qp":
        from wbc.model.catalog import load_robot, robot_spec

        spec = robot_spec(case.target)
        if spec.end_effector is None:
            raise WbcError(f"{case.target} has no default end effector")
        robot = load_robot(case.target, gravity=False)
        task = wbc.Task(spec.end_effector, spec.task_axes)

        def make(limits):
            return wbc.QPController(robot, task, limits)

        stance = None
    else:
        from wbc.sim.contact_plant import contact_initial_state
        from wbc.sim.run import prepare
        from wbc.sim.scenario import load_scenario

        setup = prepare(load_scenario(case.target), seed=0)
        sc, robot, task = setup.scenario, setup.robot, setup.task
        stance, _ = contact_initial_state(robot, sc, 0)

        def make(limits):
            return wbc.ContactQPController(robot, task, sc.contacts, limits)

    lower, upper = robot.torque_lower, robot.torque_upper
    ctrls = {s: make(None if s == 1.0 else (lower * s, upper * s)) for s in LIMIT_SCALES}
    return _Setup(robot, task.dim, ctrls, stance)


# ---------------------------------------------------------------------------------- inputs


@dataclass
class FuzzInput:
    """One call: ``solve(q, v, force, tau0)`` on the controller with limits ``limit_scale`` × the
    robot's (N, N·m; m/s, rad/s)."""

    q: np.ndarray
    v: np.ndarray
    force: np.ndarray
    tau0: np.ndarray | None
    limit_scale: float = 1.0

    def to_json(self) -> dict[str, Any]:
        """Exact (float ``repr``) lists, for :meth:`from_json`."""
        return {
            "q": self.q.tolist(),
            "v": self.v.tolist(),
            "force": self.force.tolist(),
            "tau0": None if self.tau0 is None else self.tau0.tolist(),
            "limit_scale": self.limit_scale,
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> FuzzInput:
        tau0 = d.get("tau0")
        return cls(
            np.array(d["q"], dtype=float),
            np.array(d["v"], dtype=float),
            np.array(d["force"], dtype=float),
            None if tau0 is None else np.array(tau0, dtype=float),
            float(d.get("limit_scale", 1.0)),
        )

    def describe(self) -> str:
        t0 = "none" if self.tau0 is None else f"{norm(self.tau0):.3g}"
        return (
            f"|F| = {norm(self.force):.3g}, |tau0| = {t0}, |v| = {norm(self.v):.3g}, "
            f"limits x{self.limit_scale:g}"
        )


def norm(x: np.ndarray) -> float:
    """The Euclidean norm without overflow or underflow (inputs span 5e-324 … 1e300)."""
    top = float(np.abs(x).max(initial=0.0))
    return top * float(np.linalg.norm(x / top)) if top > 0 else 0.0


def _magnitude(rng: np.random.Generator) -> float:
    r = rng.random()
    if r < 0.03:
        return 0.0
    if r < 0.06:
        return float(TINY[rng.integers(len(TINY))])
    if r < 0.53:
        return float(10.0 ** rng.uniform(-300, 300))
    return float(10.0 ** rng.uniform(-3, 6))


def _vector(rng: np.random.Generator, n: int) -> np.ndarray:
    d = rng.normal(size=n)
    d /= np.linalg.norm(d) or 1.0
    return d * _magnitude(rng)


def _configuration(s: _Setup, rng: np.random.Generator) -> np.ndarray:
    robot = s.robot
    k = robot.nq - robot.nv  # 1 with a free flyer (its quaternion), else 0
    r = rng.random()
    if s.stance is not None and r < 0.5:  # near the scenario's stance
        q = s.stance.copy()
        q[7 if k else 0 :] += rng.normal(size=robot.nq - (7 if k else 0)) * 10.0 ** rng.uniform(-6, -1)
        return q
    if r < (0.7 if s.stance is not None else 0.2):  # at and near the stretched, singular pose
        q = robot.neutral().copy()
        start = 7 if k else 0
        q[start:] += rng.normal(size=robot.nq - start) * 10.0 ** rng.uniform(-14, -1)
        return q
    return robot.random_configuration(rng)


def draw_input(s: _Setup, rng: np.random.Generator) -> FuzzInput:
    """A random input of the case (module docstring)."""
    robot = s.robot
    q = _configuration(s, rng)
    v = np.zeros(robot.nv) if rng.random() < 0.05 else rng.normal(size=robot.nv) * 10.0 ** rng.uniform(-3, 3)
    force = _vector(rng, s.m)
    tau0 = _vector(rng, robot.num_actuated) if rng.random() < 0.3 else None
    scale = float(rng.choice(LIMIT_SCALES, p=LIMIT_WEIGHTS))
    return FuzzInput(q, v, force, tau0, scale)


# ---------------------------------------------------------------------------------- one call


@dataclass
class Call:
    """What one timed call gave: CPU and wall time (s), the code path, status, and checks."""

    cpu_s: float
    wall_s: float
    path: str
    status: str
    backend_s: float = 0.0
    iterations: int = 0
    nan: bool = False
    violation: float = 0.0
    message: str = ""


def _path(sol) -> str:
    p = str(sol.solver_status)
    if sol.fallback:
        p += f" -> fallback ({sol.status})"
    elif sol.polished and p not in ("skipped", "active_set"):
        p += " + polish"
    return p


def timed_call(ctrl, x: FuzzInput) -> Call:
    """``ctrl.solve`` on ``x``, timed, its answer checked (finite, within the limits)."""
    c0, w0 = time.thread_time(), time.perf_counter()
    try:
        sol = ctrl.solve(x.q, x.v, x.force, x.tau0)
    except WbcError as exc:
        cpu, wall = time.thread_time() - c0, time.perf_counter() - w0
        kind = "InvalidInputError" if isinstance(exc, InvalidInputError) else type(exc).__name__
        return Call(cpu, wall, f"raised {kind}", kind, message=str(exc)[:300])
    except Exception as exc:  # noqa: BLE001 (a crash of the controller is what the fuzz looks for)
        cpu, wall = time.thread_time() - c0, time.perf_counter() - w0
        return Call(cpu, wall, f"CRASH {type(exc).__name__}", "crash", message=str(exc)[:300])
    cpu, wall = time.thread_time() - c0, time.perf_counter() - w0
    tau = np.asarray(sol.tau, dtype=float)
    nan = not bool(np.isfinite(tau).all())
    lo, hi = ctrl.torque_lower, ctrl.torque_upper
    with np.errstate(invalid="ignore"):
        over = np.maximum(tau - hi, lo - tau) / np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
    worst = float(np.nanmax(over, initial=0.0)) if not nan else 0.0
    return Call(
        cpu,
        wall,
        _path(sol),
        str(sol.status),
        float(sol.solve_time or 0.0),
        int(sol.iterations or 0),
        nan,
        worst if worst > 1e-9 else 0.0,
        str(sol.message)[:300],
    )


# ---------------------------------------------------------------------------------- one case


@dataclass
class FuzzResult:
    """Everything measured on one case (:meth:`summary` is its JSON form)."""

    case: FuzzCase
    robot: str = ""
    nv: int = 0
    k: int = 0
    m: int = 0
    cpu: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wall: np.ndarray = field(default_factory=lambda: np.zeros(0))
    paths: list[str] = field(default_factory=list)
    backend: np.ndarray = field(default_factory=lambda: np.zeros(0))
    iterations: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    statuses: collections.Counter = field(default_factory=collections.Counter)
    nan: int = 0
    violations: int = 0
    worst_violation: float = 0.0
    errors: dict[str, dict[str, Any]] = field(default_factory=dict)
    worst: list[dict[str, Any]] = field(default_factory=list)
    skipped: str = ""
    wall_s: float = 0.0

    @property
    def calls(self) -> int:
        return int(self.cpu.size)

    def by_path(self) -> dict[str, dict[str, Any]]:
        """Per code path: calls, CPU median / max (ms), calls over the bound, the share of the
        path's wall time spent in the backend (or active-set) solve, the most iterations."""
        out: dict[str, dict[str, Any]] = {}
        paths = np.array(self.paths, dtype=object)
        for p in sorted(set(self.paths), key=lambda p: -int((paths == p).sum())):
            sel = paths == p
            c, w = self.cpu[sel], self.wall[sel]
            out[p] = {
                "calls": int(sel.sum()),
                "cpu_median_ms": float(np.median(c)) * 1e3,
                "cpu_max_ms": float(c.max()) * 1e3,
                "over_bound": int((c > BOUND_S).sum()),
                "cpu_total_s": float(c.sum()),
                "backend_share": float(self.backend[sel].sum() / w.sum()) if w.sum() > 0 else 0.0,
                "iterations_max": int(self.iterations[sel].max(initial=0)),
            }
        return out

    def summary(self) -> dict[str, Any]:
        """The JSON form: every count and statistic, and the worst inputs in full."""
        base = {"case": self.case.name, "controller": self.case.controller, "target": self.case.target}
        if self.skipped:
            return {**base, "skipped": self.skipped}
        c, w = self.cpu * 1e3, self.wall * 1e3
        return {
            **base,
            "robot": self.robot,
            "nv": self.nv,
            "k": self.k,
            "m": self.m,
            "calls": self.calls,
            "cpu_ms": {
                "median": float(np.median(c)),
                "p99": float(np.percentile(c, 99)),
                "p99.99": float(np.percentile(c, 99.99)),
                "max": float(c.max()),
            },
            "wall_ms": {"median": float(np.median(w)), "max": float(w.max())},
            "over_bound_cpu": int((self.cpu > BOUND_S).sum()),
            "over_bound_wall": int((self.wall > BOUND_S).sum()),
            "bound_ms": BOUND_S * 1e3,
            "nan": self.nan,
            "limit_violations": self.violations,
            "worst_violation_rel": self.worst_violation,
            "statuses": dict(self.statuses.most_common()),
            "paths": self.by_path(),
            "errors": self.errors,
            "worst": self.worst,
            "wall_s": self.wall_s,
        }


def fuzz_case(
    case: FuzzCase,
    n: int,
    rng: np.random.Generator,
    progress: Callable[[int], None] | None = None,
) -> FuzzResult:
    """``n`` random inputs on the case's controllers; a case that cannot be built is returned
    with ``skipped`` set to the reason."""
    res = FuzzResult(case)
    try:
        s = build_case(case)
    except WbcError as exc:
        res.skipped = str(exc).splitlines()[0]
        return res
    robot = s.robot
    res.robot, res.nv, res.k, res.m = robot.name, robot.nv, robot.num_actuated, s.m
    moderate = FuzzInput(
        s.stance if s.stance is not None else robot.neutral(), np.zeros(robot.nv), np.ones(s.m), None
    )
    for ctrl in s.controllers.values():
        for _ in range(WARMUP):
            timed_call(ctrl, moderate)
    cpu, wall, backend = np.empty(n), np.empty(n), np.empty(n)
    iters = np.zeros(n, dtype=int)
    previous: dict[float, FuzzInput] = {}
    worst: list[tuple[float, int, dict[str, Any]]] = []
    t0 = time.perf_counter()
    for i in range(n):
        x = draw_input(s, rng)
        r = timed_call(s.controllers[x.limit_scale], x)
        cpu[i], wall[i], backend[i], iters[i] = r.cpu_s, r.wall_s, r.backend_s, r.iterations
        res.paths.append(r.path)
        res.statuses[r.status] += 1
        res.nan += r.nan
        if r.violation:
            res.violations += 1
            res.worst_violation = max(res.worst_violation, r.violation)
        prev = previous.get(x.limit_scale)
        if r.path.startswith(("raised ", "CRASH ")):  # the first input of each error kind
            e = res.errors.setdefault(r.path, {"count": 0, "message": r.message, "input": x.to_json()})
            e["count"] += 1
        if len(worst) < KEEP_WORST or r.cpu_s > worst[-1][0]:
            entry = {
                "index": i,
                "cpu_ms": r.cpu_s * 1e3,
                "wall_ms": r.wall_s * 1e3,
                "path": r.path,
                "status": r.status,
                "iterations": r.iterations,
                "backend_ms": r.backend_s * 1e3,
                "message": r.message,
                "describe": x.describe(),
                "input": x.to_json(),
                "previous": None if prev is None else prev.to_json(),
            }
            worst.append((r.cpu_s, i, entry))
            worst.sort(key=lambda e: -e[0])
            del worst[KEEP_WORST:]
        previous[x.limit_scale] = x
        if progress is not None:
            progress(i + 1)
    res.wall_s = time.perf_counter() - t0
    res.cpu, res.wall, res.backend, res.iterations = cpu, wall, backend, iters
    res.worst = [e for _, _, e in worst]
    return res


# ---------------------------------------------------------------------------------- all cases


def run_fuzz(
    n: int,
    seed: int = 0,
    cases: Sequence[FuzzCase] | None = None,
    log: Callable[[str], None] = print,
    bar: bool = True,
) -> list[FuzzResult]:
    """``n`` inputs on each case (default: :func:`fuzz_cases`), each case with its own random
    stream (``seed`` and the case's position), with a progress bar on a terminal."""
    from wbc.util.progress import progress_bar

    if not isinstance(n, int) or n < 1:
        raise InvalidInputError(f"the fuzz needs at least one input per case, got {n!r}")
    out = []
    cases = list(fuzz_cases() if cases is None else cases)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # overflow of extreme inputs: counted, not shown
        for j, case in enumerate(cases):
            rng = np.random.default_rng([seed, j])
            with progress_bar(n, f"fuzz {case.name}", quiet=not bar, unit="solve") as pb:
                res = fuzz_case(case, n, rng, progress=pb.update_to)
            out.append(res)
            log(_one_line(res))
    return out


def _one_line(r: FuzzResult) -> str:
    if r.skipped:
        return f"[fuzz] {r.case.name}: skipped ({r.skipped})"
    c = r.cpu * 1e3
    return (
        f"[fuzz] {r.case.name}: {r.calls} calls, CPU median {np.median(c):.3f} ms, max {c.max():.2f} ms, "
        f"> {BOUND_S * 1e3:g} ms: {(r.cpu > BOUND_S).sum()}, NaN {r.nan}, violations {r.violations}"
    )


def format_fuzz(summaries: Iterable[dict[str, Any]]) -> str:
    """The text report of :meth:`FuzzResult.summary` dicts: one row per case, then per case the
    statuses, the time per code path and the slowest input."""
    summaries = list(summaries)
    bound = f"> {BOUND_S * 1e3:g} ms"
    head = (
        f"{'case':<44} {'calls':>7} {'CPU med':>8} {'p99':>8} {'max':>9} {'wall max':>9} "
        f"{bound + ' CPU':>11} {'wall':>6} {'NaN':>4} {'viol':>5}"
    )
    lines = [
        "Fuzz: solve time on random inputs "
        f"(ms; CPU = time.thread_time of the call; bound {BOUND_S * 1e3:g} ms)",
        head,
        "-" * len(head),
    ]
    for s in summaries:
        if "skipped" in s:
            lines.append(f"{s['case']:<44} skipped: {s['skipped']}")
            continue
        c = s["cpu_ms"]
        lines.append(
            f"{s['case']:<44} {s['calls']:>7} {c['median']:>8.3f} {c['p99']:>8.3f} {c['max']:>9.2f} "
            f"{s['wall_ms']['max']:>9.2f} {s['over_bound_cpu']:>11} {s['over_bound_wall']:>6} "
            f"{s['nan']:>4} {s['limit_violations']:>5}"
        )
    for s in summaries:
        if "skipped" in s:
            continue
        lines.append("")
        lines.append(f"{s['case']} ({s['controller']}, nv {s['nv']}, k {s['k']}, m {s['m']})")
        lines.append("  statuses: " + ", ".join(f"{k} {v}" for k, v in s["statuses"].items()))
        for p, d in s["paths"].items():
            lines.append(
                f"  {p:<42} {d['calls']:>7} calls, CPU median {d['cpu_median_ms']:.3f} ms, max "
                f"{d['cpu_max_ms']:.2f} ms, {bound}: {d['over_bound']}, in the solve "
                f"{100 * d['backend_share']:.0f} %, iterations <= {d['iterations_max']}"
            )
        for p, e in s["errors"].items():
            lines.append(f"  {p}: {e['count']} ({e['message'][:100]})")
        if s["worst"]:
            w = s["worst"][0]
            lines.append(
                f"  worst: {w['cpu_ms']:.2f} ms CPU ({w['wall_ms']:.2f} wall), call {w['index']}, "
                f"{w['path']}, {w['describe']}"
            )
    ok = [s for s in summaries if "skipped" not in s]
    if ok:
        w = max(ok, key=lambda s: s["cpu_ms"]["max"])
        lines.append("")
        lines.append(
            f"worst CPU time over all: {w['cpu_ms']['max']:.2f} ms ({w['case']}); calls {bound}: "
            f"{sum(s['over_bound_cpu'] for s in ok)} of {sum(s['calls'] for s in ok)}; NaN torques "
            f"{sum(s['nan'] for s in ok)}; limit violations {sum(s['limit_violations'] for s in ok)}"
        )
    return "\n".join(lines)


def fuzz_document(results: Sequence[FuzzResult], config: dict[str, Any], machine: dict[str, Any]) -> dict:
    """The report as one JSON-ready dict (the inputs exact: JSON floats are ``repr``)."""
    return {
        "kind": "wbc bench --fuzz",
        "config": config,
        "machine": machine,
        "results": [r.summary() for r in results],
    }


# ---------------------------------------------------------------------------------- replay


def replay(doc: dict[str, Any] | str | Path, cases: Sequence[str] = ()) -> list[dict[str, Any]]:
    """Solve the slowest inputs of a fuzz report again, each on fresh controllers after the
    input that preceded it (the warm start of the fuzz run, as far as one input carries it).

    Args:
        doc: the report (JSON path or its parsed form).
        cases: case names to replay (default: all).

    Returns:
        per input: case, the recorded CPU time and the replayed CPU and wall time (ms), path and
        status.
    """
    if not isinstance(doc, dict):
        try:
            doc = json.loads(Path(doc).read_text())
        except (OSError, ValueError) as exc:
            raise InvalidInputError(f"cannot read the fuzz report {str(doc)!r}: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("results"), list):
        raise InvalidInputError("not a fuzz report (wbc bench --fuzz JSON): no 'results' list")
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for s in doc.get("results", []):
            if "skipped" in s or (cases and s["case"] not in cases):
                continue
            try:
                case = case_by_name(s["case"])
                worst = list(s["worst"])
                inputs = [(w, FuzzInput.from_json(w["input"])) for w in worst]
            except (KeyError, TypeError, ValueError) as exc:
                raise InvalidInputError(f"malformed fuzz report entry {str(s)[:80]!r}: {exc!r}") from None
            for w, x in inputs:
                setup = build_case(case)
                ctrl = setup.controllers.get(x.limit_scale) or setup.controllers[1.0]
                moderate = FuzzInput(
                    setup.stance if setup.stance is not None else setup.robot.neutral(),
                    np.zeros(setup.robot.nv),
                    np.ones(setup.m),
                    None,
                )
                for _ in range(WARMUP):  # as in the fuzz run: first-call costs not counted
                    timed_call(ctrl, moderate)
                if w.get("previous") is not None:
                    timed_call(ctrl, FuzzInput.from_json(w["previous"]))
                r = timed_call(ctrl, x)
                out.append(
                    {
                        "case": case.name,
                        "index": w["index"],
                        "recorded_cpu_ms": w["cpu_ms"],
                        "cpu_ms": r.cpu_s * 1e3,
                        "wall_ms": r.wall_s * 1e3,
                        "path": r.path,
                        "status": r.status,
                        "iterations": r.iterations,
                        "describe": x.describe(),
                    }
                )
    return out


def format_replay(rows: Sequence[dict[str, Any]]) -> str:
    lines = ["Replayed worst inputs (ms): recorded CPU -> replayed CPU (wall), path"]
    for r in rows:
        lines.append(
            f"  {r['case']:<40} #{r['index']:<7} {r['recorded_cpu_ms']:9.2f} -> {r['cpu_ms']:9.2f} "
            f"({r['wall_ms']:.2f}) {r['path']}, {r['describe']}"
        )
    return "\n".join(lines)
