"""The time series of a wbc recording, one model for the Rerun view and the Markdown report.

:func:`extract_series` reads a recording (:func:`wbc.logs.reader.read_recording`) once into a
:class:`Series`: per run, what the driving controller did (:class:`RunSeries`), per controller the
outputs it computed at every step (:class:`ControllerSeries`), per contact the forces
(:class:`ContactSeries`), per task of a controller with declared tasks (the whole-body controller)
its desired and achieved values and tracking error along each run (:class:`TaskTrace`).
:mod:`wbc.viz.replay` logs these to Rerun and :mod:`wbc.viz.report` plots them with matplotlib,
both in the colours defined here (:data:`CONTROLLER_COLORS`), so the two views of one recording
always agree.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wbc.exceptions import InvalidRecordingError

__all__ = [
    "APPLICATION_ID",
    "CONTROLLER_COLORS",
    "ContactSeries",
    "ControllerSeries",
    "DESIRED_FORCE_COLOR",
    "LIMIT_COLOR",
    "PANELS",
    "RunSeries",
    "Series",
    "TARGET_COLOR",
    "TIMELINE",
    "TaskTrace",
    "contact_components",
    "contact_names",
    "controller_color",
    "extract_series",
    "force_axes",
    "joint_label",
    "line_width",
    "load_recording",
    "task_color",
    "task_vectors",
]

APPLICATION_ID = "wbc_replay"
TIMELINE = "sim_time"

#: One colour per controller, everywhere (3-D robots, arrows, every plot, the report's PNGs).
#: Okabe & Ito's colour-blind-safe palette: orange, blue, bluish green.
CONTROLLER_COLORS: dict[str, tuple[int, int, int]] = {
    "generalized_transpose": (230, 159, 0),
    "ideal": (0, 114, 178),
    "qp": (0, 158, 115),
}
# Further names get the rest of the palette, in order of first appearance.
_EXTRA_COLORS = [(204, 121, 167), (213, 94, 0), (86, 180, 233), (240, 228, 66), (0, 0, 0)]
_extra_assigned: dict[str, tuple[int, int, int]] = {}

#: Colours of a task's components (x, y, z, … or joints), in order, repeated beyond eight.
TASK_COMPONENT_COLORS = [
    (213, 94, 0),
    (0, 114, 178),
    (0, 158, 115),
    (204, 121, 167),
    (230, 159, 0),
    (86, 180, 233),
    (120, 120, 120),
    (0, 0, 0),
]


def task_color(component: int, desired: bool = False) -> tuple[int, int, int]:
    """The colour of a task's component ``component``; its desired series is a light tint of it."""
    c = TASK_COMPONENT_COLORS[component % len(TASK_COMPONENT_COLORS)]
    if not desired:
        return c
    return (c[0] + (255 - c[0]) * 3 // 5, c[1] + (255 - c[1]) * 3 // 5, c[2] + (255 - c[2]) * 3 // 5)


DESIRED_FORCE_COLOR = (200, 200, 200)
"""Arrows of the desired force: light grey (the produced force is in the controller colour)."""
LIMIT_COLOR = (140, 140, 140)
TARGET_COLOR = (220, 40, 40)


def line_width(index: int, base: float = 1.0) -> float:
    """Width of the ``index``-th series of a panel: the first drawn widest, so that identical
    series (ideal and qp often are) stay visible as a coloured rim around one another."""
    return base * (2.6, 1.9, 1.2)[index] if index < 3 else base * 1.0


def controller_color(name: str) -> tuple[int, int, int]:
    """The colour of controller ``name`` (:data:`CONTROLLER_COLORS`, else a stable extra one)."""
    c = CONTROLLER_COLORS.get(name)
    if c is not None:
        return c
    c = _extra_assigned.get(name)
    if c is None:
        c = _EXTRA_COLORS[len(_extra_assigned) % len(_EXTRA_COLORS)]
        _extra_assigned[name] = c
    return c


# --------------------------------------------------------------------------------------------
# Series (shared with wbc.viz.report)

#: Time-series panels: key -> (title, unit). ``torque`` is one panel per actuated joint.
PANELS: dict[str, tuple[str, str]] = {
    "force_ratio": ("‖F‖ / ‖F_desired‖", "-"),
    "force_angle": ("angle between F and F_desired", "deg"),
    "tracking_error": ("tracking error ‖x_target − x‖", "m"),
    "torque": ("joint torque and its limits", "N·m"),
    "qp_iterations": ("QP iterations", "-"),
    "solve_time": ("solve time", "ms"),
    "momentum_linear": ("linear momentum ‖p‖ of the robot", "kg·m/s"),
    "momentum_angular": ("angular momentum ‖L‖ of the robot (about its CoM)", "kg·m²/s"),
    "contact_normal": ("contact normal force f_n", "N"),
    "contact_friction": ("contact ‖f_t‖ / f_n against μ (inside the cone: below μ)", "-"),
    "cone_violation": ("friction-cone violation of the controller's λ", "N"),
    "contact_slip": ("contact frame slip (horizontal distance from its start)", "m"),
    "contact_lift": ("contact frame height above the floor (lift-off > 0)", "m"),
    "task": ("task: desired (light) and achieved", "-"),
    "task_tracking": ("task tracking error (distance from its target)", "-"),
}


@dataclass
class ControllerSeries:
    """One controller's outputs along the run it drives (closed loop) or, when it drives none,
    along the first run that evaluated it (then ``closed_loop`` is False)."""

    controller: str
    run: str
    closed_loop: bool
    time: np.ndarray
    force_ratio: np.ndarray
    force_angle_deg: np.ndarray
    tau: np.ndarray  # (N, k)
    tau_lower: np.ndarray
    tau_upper: np.ndarray
    iterations: np.ndarray  # float, NaN where missing
    solve_time_s: np.ndarray
    limits_hit_count: np.ndarray
    fallback: np.ndarray
    cone_violation: np.ndarray | None = None  # (N,) N; None: the run has no contacts

    @property
    def label(self) -> str:
        return self.controller if self.closed_loop else f"{self.controller} (along run {self.run})"

    @property
    def color(self) -> tuple[int, int, int]:
        return controller_color(self.controller)


class _DrivenRun:
    """Colour and legend label of a series that belongs to a run (``run``, ``driver``)."""

    run: str
    driver: str

    @property
    def color(self) -> tuple[int, int, int]:
        return controller_color(self.driver)

    @property
    def label(self) -> str:
        return self.run if self.run == self.driver else f"{self.run} (driven by {self.driver})"


@dataclass
class RunSeries(_DrivenRun):
    """The plant of one run; ``driver`` is the controller whose torques drove it."""

    run: str
    driver: str
    time: np.ndarray
    tracking_error: np.ndarray
    momentum: np.ndarray  # (N, 6) linear then angular
    ee_position: np.ndarray
    target_position: np.ndarray
    kinetic_energy: np.ndarray
    force_desired: np.ndarray  # the driver's (N, m)
    force: np.ndarray


@dataclass
class ContactSeries(_DrivenRun):
    """One contact of one run: the simulator's contact force λ at the frame ``contact``
    (its frame's axes, normal +z), as the normal force and the friction ratio."""

    run: str
    driver: str
    contact: str
    dim: int
    friction: float  # μ, NaN when not recorded
    time: np.ndarray
    normal: np.ndarray  # f_n = λ_z, N
    friction_ratio: np.ndarray  # ‖(λ_x, λ_y)‖ / f_n; NaN where f_n <= 0
    slip: np.ndarray | None = None  # m, horizontal distance from the start; None: not recorded
    lift: np.ndarray | None = None  # m, height above the floor; None: not recorded


def contact_components(lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3 or 6) contact forces -> (normal force λ_z, ‖(λ_x, λ_y)‖ / λ_z), the ratio NaN where
    the normal force is not positive (the contact pulls, or is not recorded)."""
    lam = np.asarray(lam, dtype=np.float64)
    fn = lam[:, 2].copy()
    ft = np.hypot(lam[:, 0], lam[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(fn > 0, ft / np.where(fn > 0, fn, 1.0), np.nan)
    return fn, ratio


@dataclass
class TaskTrace(_DrivenRun):
    """One task of ``controller`` along run ``run`` (recorded per task: ``run/<run>/tasks/…``).

    ``desired`` and ``achieved`` are (N, dim) in the task's ``units`` per component (force tasks
    N or N·m; motion tasks their acceleration, m/s² or rad/s²); ``tracking_error`` (N,) is its
    distance from its target in ``tracking_unit`` (NaN: no target). ``closed_loop``: the
    controller drives this run."""

    run: str
    driver: str
    controller: str
    task: str
    kind: str
    type: str
    level: int
    components: tuple[str, ...]
    units: tuple[str, ...]
    tracking_unit: str
    time: np.ndarray
    desired: np.ndarray
    achieved: np.ndarray
    tracking_error: np.ndarray

    @property
    def closed_loop(self) -> bool:
        return self.driver == self.controller

    @property
    def unit(self) -> str:
        """The units of its components, each named once (``"N"``, ``"N, N m"``, ``"m/s^2"``)."""
        return ", ".join(dict.fromkeys(u for u in self.units if u))

    @property
    def has_target(self) -> bool:
        return bool(self.tracking_unit) and bool(np.isfinite(self.tracking_error).any())


@dataclass
class Series:
    """Everything the views plot, from one recording: per run, per controller and per contact."""

    controllers: list[ControllerSeries]
    runs: list[RunSeries]
    joint_labels: list[str]  # one per torque column
    force_axes: list[int | None]  # task force column -> world axis 0..2 (None: not linear)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    contacts: list[ContactSeries] = field(default_factory=list)  # per run, per contact
    tasks: list[TaskTrace] = field(default_factory=list)  # per run, per controller, per task


def _driver_of(run: Any) -> str:
    best, best_n = None, -1
    for name, c in run.controllers.items():
        n = int(np.count_nonzero(np.asarray(c.get("driving", ()), dtype=bool)))
        if n > best_n:
            best, best_n = name, n
    if best_n > 0:
        return best  # type: ignore[return-value]
    if run.name in run.controllers:
        return run.name
    return next(iter(run.controllers), run.name)


def _toml(metadata: Mapping[str, Mapping[str, str]]) -> dict[str, Any]:
    text = metadata.get("scenario", {}).get("toml")
    if not text:
        return {}
    try:
        import tomllib
    except ImportError:  # pragma: no cover - Python 3.10
        try:
            import tomli as tomllib  # type: ignore[no-redef]
        except ImportError:
            return {}
    try:
        return tomllib.loads(text)
    except Exception:  # a damaged scenario text is not a reason to refuse the replay
        return {}


def _catalog_spec(metadata: Mapping[str, Mapping[str, str]]) -> Any:
    robot = metadata.get("parameters", {}).get("robot") or _toml(metadata).get("robot")
    if not robot:
        return None
    try:
        from wbc.model.catalog import ROBOTS
    except Exception:  # pragma: no cover - pinocchio missing: fall back to the defaults
        return None
    return ROBOTS.get(str(robot))


def force_axes(metadata: Mapping[str, Mapping[str, str]], m: int) -> list[int | None]:
    """World axis (0, 1, 2 = x, y, z) of each of the ``m`` task force components, None for an
    angular row. The task rows come from the scenario's ``[task] axes`` (``"linear"``,
    ``"angular"``, ``"full"`` or row indices into [linear; angular]), else from the robot's
    catalog default; when neither fits ``m``, rows 0..m-1 are assumed."""
    named = {"linear": (0, 1, 2), "angular": (3, 4, 5), "full": (0, 1, 2, 3, 4, 5)}
    axes = _toml(metadata).get("task", {}).get("axes")
    if axes is None:
        spec = _catalog_spec(metadata)
        axes = getattr(spec, "task_axes", None)
    rows: tuple[int, ...] | None = None
    if isinstance(axes, str):
        rows = named.get(axes)
    elif isinstance(axes, (list, tuple)) and all(isinstance(a, int) for a in axes):
        rows = tuple(int(a) for a in axes)
    if rows is None or len(rows) != m:
        rows = tuple(range(m))
    return [r if 0 <= r <= 2 else None for r in rows]


def _joint_labels(metadata: Mapping[str, Mapping[str, str]], joint_names: Sequence[str], k: int) -> list[str]:
    passive = _toml(metadata).get("passive")
    if passive is None:
        spec = _catalog_spec(metadata)
        passive = getattr(spec, "unactuated", ())
    actuated = [j for j in joint_names if j not in set(passive or ())]
    if len(actuated) == k:
        return actuated
    if len(joint_names) == k:
        return list(joint_names)
    return [f"tau[{i}]" for i in range(k)]


def _f(a: Any, n: int, width: int | None = None) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if width is None:
        return arr.reshape(n) if arr.size == n else np.full(n, np.nan)
    return arr.reshape(n, width) if arr.size == n * width else np.full((n, width), np.nan)


def extract_series(recording: Any) -> Series:
    """The series shown by the replay and the report (see :class:`ControllerSeries` and
    :class:`RunSeries`)."""
    runs = list(recording.runs.values())
    if not runs:
        raise InvalidRecordingError(f"{str(recording.path)!r} holds no run: nothing to replay")
    md = recording.metadata
    run_series: list[RunSeries] = []
    drives: dict[str, Any] = {}
    for run in runs:
        n = run.n_steps
        driver = _driver_of(run)
        drives.setdefault(driver, run)
        dc = run.controllers.get(driver, {})
        fd = np.asarray(dc.get("force_desired", np.zeros((n, 0))), dtype=np.float64)
        f = np.asarray(dc.get("force", np.zeros((n, 0))), dtype=np.float64)
        p = run.plant
        run_series.append(
            RunSeries(
                run=run.name,
                driver=driver,
                time=np.asarray(run.time, dtype=np.float64),
                tracking_error=_f(p.get("tracking_error", ()), n),
                momentum=_f(p.get("momentum", ()), n, 6),
                ee_position=_f(p.get("ee_position", ()), n, 3),
                target_position=_f(p.get("target_position", ()), n, 3),
                kinetic_energy=_f(p.get("kinetic_energy", ()), n),
                force_desired=fd.reshape(n, -1) if fd.size else np.zeros((n, 0)),
                force=f.reshape(n, -1) if f.size else np.zeros((n, 0)),
            )
        )

    names: list[str] = []
    for run in runs:
        for c in run.controllers:
            if c not in names:
                names.append(c)
    ctrl_series: list[ControllerSeries] = []
    for c in names:
        run = drives.get(c)
        closed = run is not None
        if run is None:
            run = next(r for r in runs if c in r.controllers)
        d = run.controllers[c]
        n = run.n_steps
        tau = np.asarray(d.get("tau", np.zeros((n, 0))), dtype=np.float64).reshape(n, -1)
        k = tau.shape[1]
        ctrl_series.append(
            ControllerSeries(
                controller=c,
                run=run.name,
                closed_loop=closed,
                time=np.asarray(run.time, dtype=np.float64),
                force_ratio=_f(d.get("force_ratio", ()), n),
                force_angle_deg=np.degrees(_f(d.get("force_angle_rad", ()), n)),
                tau=tau,
                tau_lower=_f(d.get("tau_lower", ()), n, k) if k else np.zeros((n, 0)),
                tau_upper=_f(d.get("tau_upper", ()), n, k) if k else np.zeros((n, 0)),
                iterations=_f(d.get("iterations", ()), n),
                solve_time_s=_f(d.get("solve_time_s", ()), n),
                limits_hit_count=_f(d.get("limits_hit_count", ()), n),
                fallback=np.asarray(d.get("fallback", np.zeros(n, bool)), dtype=bool).reshape(-1),
                cone_violation=(
                    _f(d.get("cone_violation", ()), n) if getattr(run, "contacts", None) else None
                ),
            )
        )
    contacts: list[ContactSeries] = []
    for run, rs in zip(runs, run_series, strict=True):
        for ci in getattr(run, "contacts", ()) or ():
            lam = np.asarray(run.plant.get("contact_forces", np.zeros((run.n_steps, 0))))
            if lam.ndim != 2 or lam.shape[1] < ci.stop:
                continue
            fn, ratio = contact_components(lam[:, ci.start : ci.stop])
            index = run.contacts.index(ci)
            motion = {}
            for key in ("contact_slip", "contact_lift"):  # per contact frame, from plants that slip
                col = np.asarray(run.plant.get(key, np.zeros((run.n_steps, 0))))
                ok = col.ndim == 2 and col.shape[1] > index and np.isfinite(col[:, index]).any()
                motion[key] = col[:, index].copy() if ok else None
            contacts.append(
                ContactSeries(
                    run=run.name,
                    driver=rs.driver,
                    contact=ci.frame,
                    dim=ci.dim,
                    friction=float(ci.friction),
                    time=rs.time,
                    normal=fn,
                    friction_ratio=ratio,
                    slip=motion["contact_slip"],
                    lift=motion["contact_lift"],
                )
            )
    k = max((s.tau.shape[1] for s in ctrl_series), default=0)
    m = max((r.force_desired.shape[1] for r in run_series), default=0)
    tasks: list[TaskTrace] = []
    for run, rs in zip(runs, run_series, strict=True):
        for ctrl, channels in (getattr(run, "tasks", None) or {}).items():
            for tc in channels:
                ts = run.task_series(tc.name, ctrl)
                tasks.append(
                    TaskTrace(
                        run=run.name,
                        driver=rs.driver,
                        controller=ctrl,
                        task=tc.name,
                        kind=tc.kind,
                        type=tc.type,
                        level=tc.level,
                        components=tc.components,
                        units=tc.units,
                        tracking_unit=tc.tracking_unit,
                        time=rs.time,
                        desired=np.asarray(ts["desired"], dtype=np.float64),
                        achieved=np.asarray(ts["achieved"], dtype=np.float64),
                        tracking_error=np.asarray(ts["tracking_error"], dtype=np.float64),
                    )
                )
    return Series(
        controllers=ctrl_series,
        runs=run_series,
        joint_labels=_joint_labels(md, runs[0].joint_names, k),
        force_axes=force_axes(md, m),
        metadata=dict(md),
        contacts=contacts,
        tasks=tasks,
    )


def task_vectors(forces: np.ndarray, axes: Sequence[int | None]) -> np.ndarray:
    """(N, m) task forces -> (N, 3) world vectors (components on angular rows are dropped)."""
    n = forces.shape[0]
    out = np.zeros((n, 3))
    for j, a in enumerate(axes):
        if a is not None and j < forces.shape[1]:
            out[:, a] = forces[:, j]
    return out


def load_recording(source: Any) -> Any:
    """``source`` itself when it is already a read recording, else :func:`wbc.logs.reader.read_recording`
    of that path."""
    if hasattr(source, "runs") and hasattr(source, "urdf_text"):
        return source
    from wbc.logs.reader import read_recording

    return read_recording(source)


def contact_names(series: Series) -> list[str]:
    """The contacts of the recording's runs, in order of first appearance."""
    out: list[str] = []
    for cs in series.contacts:
        if cs.contact not in out:
            out.append(cs.contact)
    return out


def joint_label(series: Series, j: int) -> str:
    """The name of actuated joint ``j`` in plots (the recorded label, else ``tau[j]``)."""
    return series.joint_labels[j] if j < len(series.joint_labels) else f"tau[{j}]"
