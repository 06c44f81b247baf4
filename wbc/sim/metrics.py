"""Per-run metrics of a closed-loop simulation: force ratio and angle, tracking error, settling time,
limit hits, solve-time statistics, the plant's joint-limit violations and the whole-body
controller's per-task errors, accumulated step by step in bounded memory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from wbc.control.controllers import Command

# ---------------------------------------------------------------- building the robot


# ---------------------------------------------------------------- metrics


@dataclass
class TaskMetrics:
    """One task of a whole-body controller over a run (:mod:`wbc.sim.task_series`).

    Attributes:
        controller, name, type, kind, level, dim: which task (level 1 = highest).
        unit: the unit(s) of its values (``"N"``; ``"m/s^2"`` …); tracking_unit: of its tracking
            error (``""``: no target).
        error_rms, error_max: RMS and largest ‖achieved − desired‖ over the steps, in ``unit``.
        tracking_rms, tracking_final: RMS and last tracking error (NaN without target).
    """

    controller: str
    name: str
    type: str
    kind: str
    level: int
    dim: int
    unit: str
    tracking_unit: str
    error_rms: float
    error_max: float
    tracking_rms: float
    tracking_final: float


@dataclass
class RunMetrics:
    """Summary of one closed-loop run (driven by ``driver``).

    Attributes:
        final_error: tracking error at the end, m (NaN for force targets).
        rms_error: RMS tracking error over the run, m.
        settling_time: first time after which the error stays below the tolerance, s (NaN: never).
        force_ratio_mean/min/max: ‖F‖/‖F_desired‖ of the driver's applied torques.
        angle_mean_deg/max_deg: angle between F and F_desired, degrees.
        limit_hit_steps: steps where the driver's torques reached a limit.
        qp_solve_median_us/p99_us: QP solve time (when the QP was evaluated), µs, from a
            log-spaced histogram (±6 %).
        qp_fallbacks: QP steps that fell back to scaled ideal torques.
        steps: steps simulated; wall_time: s; interrupted: stopped by Ctrl-C.
        contact_cone_violation_max: with contacts, the largest violation of the linearised
            friction cones / CoP limits by the simulator's contact forces, N (the rigid contacts
            of the simulator never slip or lift; a real contact would have where this is > 0).
        contact_violation_steps: steps where that violation exceeded 1e-3 N.
        contact_normal_force_min: smallest normal force of a unilateral contact, N (< 0: pulling).
        contact_drift_max: largest position drift of a contact frame from its anchor, m.
        base_height_change_max: largest |z − z₀| of the free-flyer base, m (contacts only).
        per_controller_cone_violation: largest cone violation that each controller's torques
            would have caused, N.
        joint_limit_violation_steps: steps at which a joint was outside its URDF position limits
            (beyond :data:`wbc.sim.joint_limits.POSITION_TOLERANCE`); joint_limit_excess_max: the
            largest distance beyond one, rad or m (NaN: not measured).
        velocity_limit_violation_steps, velocity_limit_excess_max: the same for the velocity
            limits, rad/s or m/s.
        tasks: per task of the whole-body controller, its errors (:class:`TaskMetrics`; empty
            without that controller).
    """

    driver: str
    steps: int = 0
    final_error: float = float("nan")
    rms_error: float = float("nan")
    settling_time: float = float("nan")
    force_ratio_mean: float = float("nan")
    force_ratio_min: float = float("nan")
    force_ratio_max: float = float("nan")
    angle_mean_deg: float = float("nan")
    angle_max_deg: float = float("nan")
    limit_hit_steps: int = 0
    qp_solve_median_us: float = float("nan")
    qp_solve_p99_us: float = float("nan")
    qp_fallbacks: int = 0
    damped_steps: int = 0
    wall_time: float = 0.0
    interrupted: bool = False
    per_controller_force_ratio: dict[str, float] = field(default_factory=dict)
    contact_cone_violation_max: float = float("nan")
    contact_violation_steps: int = 0
    contact_normal_force_min: float = float("nan")
    contact_drift_max: float = float("nan")
    base_height_change_max: float = float("nan")
    per_controller_cone_violation: dict[str, float] = field(default_factory=dict)
    joint_limit_violation_steps: int = 0
    joint_limit_excess_max: float = float("nan")
    velocity_limit_violation_steps: int = 0
    velocity_limit_excess_max: float = float("nan")
    tasks: list[TaskMetrics] = field(default_factory=list)

    def as_strings(self) -> dict[str, str]:
        """Flat string dictionary (for MCAP metadata); a task's fields as
        ``task.<controller>.<task>.<field>``."""
        out = {}
        for key, value in self.__dict__.items():
            if key == "tasks":
                for tm in value:
                    prefix = f"task.{tm.controller}.{tm.name}."
                    for k, v in tm.__dict__.items():
                        if k not in ("controller", "name"):
                            out[prefix + k] = repr(v) if isinstance(v, float) else str(v)
            elif isinstance(value, dict):
                for k, v in value.items():
                    out[f"{key}.{k}"] = repr(float(v))
            else:
                out[key] = repr(value) if isinstance(value, float) else str(value)
        return out


class _Stream:
    """Running count, sum, sum of squares, min and max of a scalar series (constant memory)."""

    __slots__ = ("n", "total", "squares", "low", "high")

    def __init__(self) -> None:
        self.n, self.total, self.squares = 0, 0.0, 0.0
        self.low, self.high = math.inf, -math.inf

    def add(self, x: float) -> None:
        self.n += 1
        self.total += x
        self.squares += x * x
        if x < self.low:
            self.low = x
        if x > self.high:
            self.high = x

    def mean(self) -> float:
        return self.total / self.n if self.n else float("nan")

    def rms(self) -> float:
        return math.sqrt(self.squares / self.n) if self.n else float("nan")


class _LogHistogram:
    """Quantiles of positive durations in constant memory: 20 bins per decade, 1e-7 s to 10 s
    (each quantile within ±6 % of the exact value)."""

    def __init__(self) -> None:
        self.counts = [0] * (8 * 20 + 2)  # a list: one Python increment per sample
        self.n = 0

    def add(self, seconds: float) -> None:
        i = 0 if seconds <= 1e-7 else int((math.log10(seconds) + 7.0) * 20.0) + 1
        self.counts[min(i, 8 * 20 + 1)] += 1
        self.n += 1

    def quantile(self, p: float) -> float:
        if not self.n:
            return float("nan")
        i = int(np.searchsorted(np.cumsum(self.counts), p * self.n, side="left"))
        # geometric centre of bin i
        return 10.0 ** ((i - 0.5) / 20.0 - 7.0) if i > 0 else 1e-7


class _MetricsAccumulator:
    """Run metrics from streaming statistics: memory does not grow with run length."""

    def __init__(self, driver: str, steps: int, dt: float, tolerance: float, controllers):
        self.m = RunMetrics(driver)
        self.err, self.ratio, self.angle = _Stream(), _Stream(), _Stream()
        self.qp_time = _LogHistogram()
        self.ratio_by = {c: _Stream() for c in controllers}
        self.dt, self.tol = dt, tolerance
        self.n = 0
        self.last_error = float("nan")
        self.last_above = -1  # last step whose error exceeded the tolerance
        self.normal_rows: list[int] = []  # rows of λ holding the normal force of a unilateral contact

    def add(self, i: int, error: float, commands: dict[str, Command], fd: np.ndarray):
        if error == error:  # not NaN
            self.err.add(error)
            self.last_error = error
            if error > self.tol:
                self.last_above = i
        hypot = math.hypot
        nfd = hypot(*fd.tolist())
        driver = self.m.driver
        d = None
        nf = 0.0
        for name, cmd in commands.items():
            if name == driver:
                d = cmd
            if nfd > 1e-9:
                n = hypot(*cmd.force.tolist())
                self.ratio_by[name].add(n / nfd)
                if d is cmd:
                    nf = n
            if name == "qp":
                self.qp_time.add(cmd.solve_time)
                if cmd.fallback:
                    self.m.qp_fallbacks += 1
        if d is None:
            d = commands[driver]
        if nfd > 1e-9:
            self.ratio.add(nf / nfd)
            if nf > 1e-12:
                c = min(1.0, max(-1.0, float(d.force @ fd) / (nf * nfd)))
                self.angle.add(math.degrees(math.acos(c)))
        if d.limits_hit.size:
            self.m.limit_hit_steps += 1
        if d.damped:
            self.m.damped_steps += 1
        self.n = i + 1

    def add_contacts(self, plant, commands: dict[str, Command], q: np.ndarray, z0: float | None):
        """Contact statistics of one step: the simulator's forces, drift, base height, and the
        cone violation each controller's torques would have caused."""
        m = self.m
        if m.contact_drift_max != m.contact_drift_max:  # first call
            m.contact_cone_violation_max, m.contact_drift_max = 0.0, 0.0
            m.contact_normal_force_min = math.inf
            m.base_height_change_max = 0.0 if z0 is not None else float("nan")
        viol = plant.cone_violation()
        if viol > m.contact_cone_violation_max:
            m.contact_cone_violation_max = viol
        if viol > 1e-3:
            m.contact_violation_steps += 1
        lam = plant.contact_forces
        for row in self.normal_rows:
            if lam[row] < m.contact_normal_force_min:
                m.contact_normal_force_min = float(lam[row])
        fast = getattr(plant, "_position_drift_max", None)
        drift = fast(q) if fast is not None else plant.constraint_error(q)[0]
        if drift > m.contact_drift_max:
            m.contact_drift_max = drift
        if z0 is not None:
            dz = abs(float(q[2]) - z0)
            if dz > m.base_height_change_max:
                m.base_height_change_max = dz
        per = m.per_controller_cone_violation
        for name, cmd in commands.items():
            cv = getattr(cmd, "cone_violation", 0.0)
            if cv > per.get(name, 0.0) or name not in per:
                per[name] = float(cv)

    def add_limits(self, lim) -> None:
        """The plant's joint-limit violations at one step (:class:`wbc.sim.joint_limits.LimitViolations`)."""
        m = self.m
        if m.joint_limit_excess_max != m.joint_limit_excess_max:  # first call
            m.joint_limit_excess_max = m.velocity_limit_excess_max = 0.0
        if lim.position_count:
            m.joint_limit_violation_steps += 1
        if lim.position_excess > m.joint_limit_excess_max:
            m.joint_limit_excess_max = lim.position_excess
        if lim.velocity_count:
            m.velocity_limit_violation_steps += 1
        if lim.velocity_excess > m.velocity_limit_excess_max:
            m.velocity_limit_excess_max = lim.velocity_excess

    def finish(self, wall: float, interrupted: bool) -> RunMetrics:
        m, n = self.m, self.n
        m.steps, m.wall_time, m.interrupted = n, wall, interrupted
        if self.err.n:
            m.final_error = self.last_error
            m.rms_error = self.err.rms()
            if self.last_above < 0:
                m.settling_time = 0.0
            elif self.last_above < n - 1:
                m.settling_time = float((self.last_above + 1) * self.dt)
        if self.ratio.n:
            m.force_ratio_mean, m.force_ratio_min, m.force_ratio_max = (
                self.ratio.mean(),
                self.ratio.low,
                self.ratio.high,
            )
        if self.angle.n:
            m.angle_mean_deg, m.angle_max_deg = self.angle.mean(), self.angle.high
        if self.qp_time.n:
            m.qp_solve_median_us = self.qp_time.quantile(0.5) * 1e6
            m.qp_solve_p99_us = self.qp_time.quantile(0.99) * 1e6
        for name, stream in self.ratio_by.items():
            if stream.n:
                m.per_controller_force_ratio[name] = stream.mean()
        if m.contact_normal_force_min == math.inf:  # contacts, but none unilateral
            m.contact_normal_force_min = float("nan")
        return m
