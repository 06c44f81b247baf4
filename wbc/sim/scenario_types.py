"""What a parsed scenario is: :class:`Scenario` and its parts (:class:`Target`,
:class:`ModelPerturbation`), and the names and bounds its keys take (controllers, plants,
integrators, target types, the longest run).

Units: SI (s, m, N, N·m, kg). :func:`wbc.sim.scenario.parse_scenario` builds a Scenario from TOML
(``docs/scenarios.md`` for every key); the ``wholebody`` controller's part is
:class:`wbc.sim.wholebody_spec.WholeBodySpec`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from wbc.exceptions import ScenarioError
from wbc.model.contacts import Contact
from wbc.sim.wholebody_spec import WholeBodySpec

CONTROLLERS = ("generalized_transpose", "ideal", "qp")
"""Controller names, used everywhere: code, CLI, recordings."""

WHOLEBODY = "wholebody"
"""The whole-body controller (:mod:`wbc.sim.wholebody_spec`): a scenario runs it only when its
``controllers`` name it (it is not among the defaults, so that no existing run changes)."""

KNOWN_CONTROLLERS = (*CONTROLLERS, WHOLEBODY)
"""Every controller name a scenario may list."""

CONTACT_CONTROLLERS = ("ideal", "qp")
"""Controllers of a scenario with contacts (the default there): the generalized Jacobian is not
defined when the environment holds the robot."""

DEFAULT_BAUMGARTE = (2500.0, 100.0)
"""Baumgarte gains (K_p in 1/s², K_d in 1/s) of the contact simulation: critically damped, 20 ms
time constant (``[contact_settings] baumgarte_kp``, ``baumgarte_kd``)."""

INTEGRATORS = ("rk4", "semi_implicit_euler")
PLANTS = ("pinocchio", "mujoco")
"""Simulators a run can use: our Pinocchio plants (default) or MuJoCo (``wbc.sim.mujoco_plant``)."""
TARGET_TYPES = ("point", "circle", "force")

MAX_DURATION = 1e6
"""Longest run, s."""

MAX_STEPS = 10_000_000
"""Most control steps in one run (duration / dt): the run keeps per-step metrics in memory
(about 60 bytes a step and controller) and records ~1 kB a step."""


@dataclass(frozen=True)
class Target:
    """What the end effector should do.

    Attributes:
        type: ``"point"`` (regulate to a fixed point: F = Kp (x_t − x) − Kd ẋ, the paper's Section
            6 setting), ``"circle"`` (track a circle: F = Kp (x_t − x) + Kd (ẋ_t − ẋ)) or
            ``"force"`` (open loop: F_desired(t) = force + amplitude · sin(2π t / period)).
        position: absolute target position, m (point); None means ``offset`` from the start.
        offset: target relative to the initial end-effector position, m (point), or the circle
            centre relative to it (circle).
        radius: circle radius, m.
        period: circle period, or force-profile period, s.
        normal: circle plane normal (world axes).
        force: constant desired force, N or N·m (force).
        amplitude: sinusoidal part of the force profile, N or N·m (force).
    """

    type: str = "point"
    position: tuple[float, ...] | None = None
    offset: tuple[float, ...] = (0.0, 0.0, 0.0)
    radius: float = 0.1
    period: float = 4.0
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    force: tuple[float, ...] = ()
    amplitude: tuple[float, ...] = ()


@dataclass(frozen=True)
class ModelPerturbation:
    """The ``[model_error]`` table: how the plant's robot differs from the controllers' model
    (applied by :mod:`wbc.sim.model_error`).

    Attributes:
        mass_scale: every body's mass and rotational inertia × this (> 0; 1 = none).
        inertia_noise: relative noise n in [0, 0.9] of each body's mass and principal second
            moments (factors 1 + n·u, u ~ U(−1, 1)).
        com_offset: distance each body's centre of mass is moved along a random direction, m.
        seed: seed of the random draws.
    """

    mass_scale: float = 1.0
    inertia_noise: float = 0.0
    com_offset: float = 0.0
    seed: int = 0

    @property
    def active(self) -> bool:
        """True when the plant differs from the model."""
        return self.mass_scale != 1.0 or self.inertia_noise > 0 or self.com_offset > 0


@dataclass(frozen=True)
class Scenario:
    """A parsed, validated scenario (units: SI).

    ``robot`` is a shipped robot's name, ``"example-robot-data:NAME"`` (a robot of that package,
    :mod:`wbc.model.catalog`) or a URDF path (relative to the scenario file);
    ``allow_invalid_inertia`` loads a robot whose inertias no rigid body has, with a warning naming
    each such body (:meth:`wbc.Robot.from_urdf`).

    Contact fields: ``contacts`` (the ``[[contacts]]`` entries, :class:`wbc.model.contacts.Contact`),
    ``ground`` (``[initial] ground``: shift the free-flyer base vertically so that the lowest
    contact frame is at z = 0), ``baumgarte`` ((K_p 1/s², K_d 1/s) of the contact simulation's
    drift stabilisation), ``null_stiffness`` (1/s², posture stiffness in the null space of the task
    force; 0 = none).

    Model fields: ``base_mass_scale`` (``[model]``: the base body's mass and inertia × this, in
    both the controllers' model and the plant), ``base_mass_ratio`` (``[model]``: the same
    scaling, chosen so that the base's mass over the rest of the robot's is this) and
    ``model_error`` (``[model_error]``: the plant only, :class:`ModelPerturbation`).
    """

    name: str
    robot: str
    source: str = ""
    description: str = ""
    free_flyer: bool | None = None
    passive: tuple[str, ...] | None = None
    allow_invalid_inertia: bool = False
    gravity: bool = False
    dt: float = 0.001
    duration: float = 5.0
    integrator: str = "rk4"
    plant: str = "pinocchio"
    controllers: tuple[str, ...] = CONTROLLERS
    driver: str = "ideal"
    frame: str | None = None
    axes: str | tuple[int, ...] | None = None
    initial_joints: dict[str, float] = field(default_factory=dict)
    initial_q: tuple[float, ...] | None = None
    initial_v: tuple[float, ...] | None = None
    base_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    base_orientation_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    perturbation: float = 0.0
    target: Target = field(default_factory=Target)
    kp: float | tuple[float, ...] = 100.0
    kd: float | tuple[float, ...] = 20.0
    null_damping: float = 0.0
    null_stiffness: float = 0.0
    contacts: tuple[Contact, ...] = ()
    ground: bool = False
    baumgarte: tuple[float, float] = DEFAULT_BAUMGARTE
    torque_limits: tuple[float, ...] | None = None
    torque_limit_scale: float = 1.0
    settle_tolerance: float = 0.01
    base_mass_scale: float = 1.0
    base_mass_ratio: float | None = None
    model_error: ModelPerturbation = field(default_factory=ModelPerturbation)
    wholebody: WholeBodySpec = field(default_factory=WholeBodySpec)
    toml_text: str = ""

    def with_duration(self, duration: float) -> Scenario:
        """A copy with another duration (s; dt <= duration <= 1e6, at most 1e7 steps)."""
        try:
            value = float(duration)
        except (TypeError, ValueError, OverflowError):
            raise ScenarioError(
                f"duration must be a number of seconds, got {duration!r}", key="duration"
            ) from None
        if not 0 < value <= MAX_DURATION:  # also rejects NaN
            raise ScenarioError(
                f"duration must be > 0 s and <= {MAX_DURATION:g} s, got {duration}", key="duration"
            )
        problem = steps_problem(self.dt, value)
        if problem:
            raise ScenarioError(f"duration {value:g} s: {problem}", key="duration")
        return replace(self, duration=value)

    def with_plant(self, plant: str) -> Scenario:
        """A copy run on another plant (one of :data:`PLANTS`)."""
        if plant not in PLANTS:
            raise ScenarioError(f"plant must be one of {', '.join(PLANTS)}, got {plant!r}", key="plant")
        return replace(self, plant=plant)

    @property
    def steps(self) -> int:
        """Number of control steps: round(duration / dt)."""
        return max(1, round(self.duration / self.dt))


def steps_problem(dt: float, duration: float) -> str:
    """Why (dt, duration) is not a usable run, or ""."""
    if duration < dt * (1 - 1e-9):
        return f"the duration must be at least one time step (dt = {dt:g} s)"
    steps = duration / dt
    if steps > MAX_STEPS:
        return (
            f"duration / dt = {duration:g} s / {dt:g} s = {steps:.3g} steps, more than the "
            f"{MAX_STEPS:.0e} a run can hold; increase dt or shorten the run"
        )
    return ""
