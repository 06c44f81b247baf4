"""Closed-loop runs: every controller of the scenario is evaluated on the same state at every step
(what each would have commanded) and one of them, the *driver*, drives the plant.

With ``[[contacts]]`` the plant is :class:`wbc.sim.contact_plant.ContactPlant` (Pinocchio's
constrained dynamics, rigid contacts anchored where the contact frames are at the start, Baumgarte
stabilisation), the controllers are the contact-aware ones of :mod:`wbc.control.contact_controllers`,
and the run records the simulator's contact forces and those each controller's torques would cause.
Every run records the plant's joint-limit violations (:mod:`wbc.sim.joint_limits`) and, with the
whole-body controller, its per-task series (:mod:`wbc.sim.task_series`).
"""

from __future__ import annotations

import datetime as _dt
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from wbc.control.controllers import make_controller
from wbc.dynamics.terms import TaskTerms, compute_terms
from wbc.exceptions import ScenarioError, WbcError
from wbc.model.robot import Robot
from wbc.model.task import Task

# ---------------------------------------------------------------- building the robot
from wbc.sim.link_poses import LinkPoseComputer
from wbc.sim.metrics import RunMetrics, _MetricsAccumulator
from wbc.sim.plant import Plant, build_robot, initial_state, scenario_task
from wbc.sim.reference import Reference
from wbc.sim.scenario import Scenario
from wbc.sim.task_series import task_series_of
from wbc.util.provenance import git_commit, package_versions

# ---------------------------------------------------------------- the run


@dataclass
class RunSetup:
    """Everything a run needs, built once from the scenario."""

    scenario: Scenario
    robot: Robot
    task: Task
    seed: int = 0
    plant_robot: Robot | None = None
    """The simulated robot when it differs from the controllers' (``[model_error]``)."""


def prepare(scenario: Scenario, seed: int = 0) -> RunSetup:
    """Build the robot and task of a scenario and check that every controller can be built.

    The controllers get the robot with the ``[model]`` changes; the plant, in addition, the
    ``[model_error]`` perturbation (:mod:`wbc.sim.model_error`).
    """
    from wbc.sim.model_error import apply_model_changes, check_plant_supports_model_changes, plant_robot

    check_plant_supports_model_changes(scenario)
    robot = apply_model_changes(build_robot(scenario), scenario)
    plant = plant_robot(robot, scenario)
    plant = None if plant is robot else plant
    task = scenario_task(scenario)
    robot.frame_id(task.frame)
    if task.dim > robot.num_actuated:
        raise ScenarioError(
            f"task has {task.dim} rows but the robot has only {robot.num_actuated} actuated joints",
            path=scenario.source,
            key="task.axes",
        )
    if scenario.contacts:
        from wbc.dynamics.contact_terms import TaskBlockedError, build_contact_terms
        from wbc.sim.contact_plant import build_contact_plant, contact_initial_state

        q0, v0 = contact_initial_state(robot, scenario, seed)
        _controllers(scenario, robot, task, q0)
        build_contact_plant(plant or robot, scenario, q0)
        try:  # a task the contacts hold still: refused here, not at the first step of the run
            build_contact_terms(robot, q0, task, scenario.contacts, v0)._check_task()
        except TaskBlockedError as exc:
            raise ScenarioError(
                f"task.frame {task.frame!r} with these contacts: {exc}",
                path=scenario.source,
                key="task.frame",
            ) from None
        if scenario.plant == "mujoco":  # MuJoCo's compiler errors before anything is recorded
            from wbc.sim.mujoco_plant import build_mujoco_plant

            build_mujoco_plant(plant or robot, scenario, q0)
        return RunSetup(scenario, robot, task, seed, plant)
    if scenario.null_stiffness:
        raise ScenarioError(
            "null_stiffness (the posture spring) is used only with [[contacts]]; "
            "free-floating scenarios damp the null space with null_damping",
            path=scenario.source,
            key="null_stiffness",
        )
    q0, _ = initial_state(robot, scenario, seed)
    _controllers(scenario, robot, task, q0)
    if scenario.plant == "mujoco":
        from wbc.sim.mujoco_plant import build_mujoco_plant

        build_mujoco_plant(plant or robot, scenario, q0)
    return RunSetup(scenario, robot, task, seed, plant)


def _controllers(sc: Scenario, robot: Robot, task: Task, q0: np.ndarray) -> dict:
    """The scenario's controllers by name, in its order (the contact-aware ones with contacts; the
    whole-body controller built from ``[[tasks]]``, :mod:`wbc.sim.wholebody_spec`)."""
    from wbc.sim.scenario import WHOLEBODY
    from wbc.sim.wholebody_spec import build_wholebody

    names = [n for n in sc.controllers if n != WHOLEBODY]
    if sc.contacts:
        from wbc.control.contact_controllers import make_contact_controllers

        built = make_contact_controllers(
            names,
            robot,
            task,
            sc.contacts,
            null_damping=sc.null_damping,
            null_stiffness=sc.null_stiffness,
            posture=q0,
        )
    else:
        built = {n: make_controller(n, robot, task, sc.null_damping) for n in names}
    if WHOLEBODY in sc.controllers:
        built[WHOLEBODY] = build_wholebody(robot, sc, task, q0, sc.null_damping)
    return {n: built[n] for n in sc.controllers}


def simulate(
    setup: RunSetup,
    driver: str,
    *,
    recorder=None,
    run_name: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> RunMetrics:
    """Run the scenario closed-loop with ``driver`` driving the plant.

    Every controller of the scenario is evaluated at every step on the same state. With a
    ``recorder`` (:class:`wbc.recording.Recorder`), each step is written under the run
    ``run_name`` (default: the driver's name). Ctrl-C stops the run cleanly: the metrics so far are
    returned with ``interrupted=True`` and the KeyboardInterrupt is re-raised by the caller.
    """
    sc, robot, task = setup.scenario, setup.robot, setup.task
    if driver not in sc.controllers:
        raise ScenarioError(
            f"driver {driver!r} is not among the scenario's controllers {list(sc.controllers)}",
            path=sc.source,
            key="controllers",
        )
    contacts = sc.contacts
    if contacts:
        from wbc.sim.contact_plant import build_contact_plant, contact_initial_state

        q, v = contact_initial_state(robot, sc, setup.seed)
        controllers = _controllers(sc, robot, task, q)
        plant = build_contact_plant(setup.plant_robot or robot, sc, q)
    else:
        plant = Plant(setup.plant_robot or robot, sc.dt, sc.integrator)
        q, v = initial_state(robot, sc, setup.seed)
        controllers = _controllers(sc, robot, task, q)
    if sc.plant == "mujoco":
        from wbc.sim.mujoco_plant import build_mujoco_plant

        plant = build_mujoco_plant(setup.plant_robot or robot, sc, q)
    steps, dt = sc.steps, sc.dt
    motion = getattr(plant, "contact_motion", None)
    terms = compute_terms(robot, q, task, v)
    ref = Reference(sc, task, terms.frame_placement.translation.copy(), terms.frame_placement.rotation.copy())
    acc = _MetricsAccumulator(driver, steps, dt, sc.settle_tolerance, controllers)
    task_series = task_series_of(controllers, "" if ref.is_force else ("m" if ref.lin.size else "rad"))
    limit_check = getattr(plant, "limit_violations", None)
    z0 = float(q[2]) if contacts and robot.has_free_flyer else None
    row = 0
    for c in contacts:
        if c.unilateral:
            acc.normal_rows.append(row + 2)
        row += c.dim
    run = run_name or driver
    rec = recorder
    links = None
    model = robot.model
    act = robot.actuated_dofs
    nv = robot.nv
    items = list(controllers.items())
    lin = ref.lin
    xyz_error = lin.tolist() == [0, 1, 2]
    if rec is not None:
        from wbc.logs.samples import ControllerSample, PlantSample

        links = LinkPoseComputer(robot)
        joint_ids = [j for j in range(1, model.njoints) if model.nqs[j] == 1 and model.nvs[j] == 1]
        joint_names = [model.names[j] for j in joint_ids]
        jq = _index_or_slice([model.idx_qs[j] for j in joint_ids])
        jv = _index_or_slice([model.idx_vs[j] for j in joint_ids])
        rec.begin_run(
            run,
            joint_names=joint_names,
            controllers=list(sc.controllers),
            contacts=[(c.frame, c.dim, c.friction if c.unilateral else None) for c in contacts],
            tasks={ts.name: ts.infos for ts in task_series},
            joint_limits=plant.joint_limits.info() if limit_check is not None else None,
        )
        # one sample object per stream, refilled every step (the recorder encodes at once)
        plant_sample = PlantSample(
            time_s=0.0,
            q=q,
            v=v,
            ee_position=q,
            target_position=q,
            tracking_error=0.0,
            momentum=q,
            kinetic_energy=0.0,
        )
        samples = [
            ControllerSample(
                controller=n,
                driving=(n == driver),
                force_desired=q,
                force=q,
                tau=q,
                tau_lower=c.lower,
                tau_upper=c.upper,
            )
            for n, c in items
        ]
        record = list(zip(samples, [n for n, _ in items], strict=True))
        for ts in task_series:  # arrays refilled in place at every step
            s = samples[[n for n, _ in items].index(ts.name)]
            s.task_desired, s.task_achieved, s.task_tracking_error = ts.desired, ts.achieved, ts.tracking
    start = time.perf_counter()
    interrupted = False
    progress_every = max(1, steps // 200)
    nan = float("nan")
    try:
        for i in range(steps):
            t = i * dt
            terms = TaskTerms(robot, q, task, v)  # the plant's own state: already valid
            placement = terms.frame_placement
            p, rot = placement.translation, placement.rotation
            xdot = terms.jacobian @ v
            fd = ref.force_desired(t, p, rot, xdot)
            commands = {n: c.command(terms, v, fd) for n, c in items}
            drive = commands[driver]
            if ref.is_force:
                error, target = nan, p
            else:
                target = ref.position(t)[0]
                if xyz_error:
                    e = target - p
                    error = math.sqrt(e @ e)
                elif lin.size:
                    error = float(np.linalg.norm((target - p)[lin]))
                else:
                    error = float(np.linalg.norm(pin.log3(ref.r0 @ rot.T)))
            for ts in task_series:
                ts.step(q, error)
            lim = limit_check(q, v) if limit_check is not None else None
            tau_full = np.zeros(nv)
            tau_full[act] = drive.tau_applied
            # the plant first: with contacts its forces at (q, v, τ) are recorded with this step
            q_next, v_next = plant.step(q, v, tau_full)
            if rec is not None:
                ps = plant_sample
                ps.time_s, ps.q, ps.v, ps.ee_position, ps.target_position = t, q, v, p, target
                ps.tracking_error = 0.0 if error != error else error
                ps.momentum, ps.kinetic_energy = plant.momentum_and_energy(q, v)
                if lim is not None:
                    ps.joint_limit_violations, ps.joint_limit_excess = lim.position_count, lim.position_excess
                    ps.velocity_limit_violations = lim.velocity_count
                    ps.velocity_limit_excess = lim.velocity_excess
                if contacts:
                    ps.contact_forces = plant.contact_forces
                    if motion is not None:  # a plant whose contacts can slip and lift (MuJoCo)
                        slip_lift = motion(q)
                        ps.contact_slip, ps.contact_lift = slip_lift[:, 0], slip_lift[:, 1]
                for s, n in record:
                    c = commands[n]
                    s.force_desired, s.force, s.tau, s.limits_hit = fd, c.force, c.tau_applied, c.limits_hit
                    s.status, s.iterations, s.solve_time_s, s.fallback, s.damped = (
                        c.status,
                        c.iterations,
                        c.solve_time,
                        c.fallback,
                        c.damped,
                    )
                    if contacts:
                        s.contact_forces, s.cone_violation = c.contact_forces, c.cone_violation
                rec.write_step(
                    run,
                    t,
                    plant=ps,
                    links=links(q),
                    joint_positions=q[jq],
                    joint_velocities=v[jv],
                    joint_efforts=tau_full[jv],
                    controllers=samples,
                )
            # counted once written: a run stopped by Ctrl-C sums exactly the recorded steps
            acc.add(i, error, commands, fd)
            if contacts:
                acc.add_contacts(plant, commands, q, z0)
            if lim is not None:
                acc.add_limits(lim)
            for ts in task_series:
                ts.add()
            q, v = q_next, v_next
            # one dot product each; the exact test only when it fails (overflow of a finite state)
            if not math.isfinite(q @ q + v @ v) and not (np.isfinite(q).all() and np.isfinite(v).all()):
                raise WbcError(
                    f"the simulation diverged at t = {t + dt:.4f} s (non-finite state); "
                    "reduce dt or the gains"
                )
            if progress is not None and (i % progress_every == 0 or i == steps - 1):
                progress(i + 1, steps)
    except KeyboardInterrupt:
        interrupted = True
    metrics = acc.finish(time.perf_counter() - start, interrupted)
    metrics.tasks = [tm for ts in task_series for tm in ts.metrics()]
    if rec is not None:
        rec.end_run(run, metrics.as_strings(), completed=not interrupted)
    if interrupted:
        raise RunInterrupted(metrics)
    return metrics


def _index_or_slice(idx: list[int]) -> slice | np.ndarray:
    """A slice when the indices are consecutive (a view instead of a gather), else an array."""
    if idx and idx == list(range(idx[0], idx[0] + len(idx))):
        return slice(idx[0], idx[0] + len(idx))
    return np.array(idx, dtype=int)


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run; carries the metrics of the steps done."""

    def __init__(self, metrics: RunMetrics):
        super().__init__("run interrupted")
        self.metrics = metrics


def run_metadata(scenario: Scenario, seed: int, drivers: Sequence[str]) -> dict[str, dict[str, str]]:
    """MCAP metadata records of a recording: scenario, parameters, plant, model changes (when the
    scenario has ``[model]`` or ``[model_error]``), versions, git, start time."""
    from wbc.sim.model_error import model_metadata

    extra = {}
    if scenario.base_mass_scale != 1.0 or scenario.base_mass_ratio is not None or scenario.model_error.active:
        extra["model_error"] = model_metadata(scenario)
    plant = {"plant": scenario.plant}
    if scenario.plant == "mujoco":
        from wbc.sim.mujoco_plant import plant_metadata

        plant.update(plant_metadata(scenario))
    return {
        "scenario": {"name": scenario.name, "source": scenario.source, "toml": scenario.toml_text},
        "parameters": {
            "dt": repr(scenario.dt),
            "duration": repr(scenario.duration),
            "integrator": scenario.integrator,
            "gravity": str(scenario.gravity),
            "controllers": ",".join(scenario.controllers),
            "drivers": ",".join(drivers),
            "seed": str(seed),
            "robot": scenario.robot,
            "plant": scenario.plant,
        },
        **extra,
        "plant": plant,
        "versions": package_versions(),
        "git": {"commit": git_commit()},
        "start": {"utc": _dt.datetime.now(_dt.UTC).isoformat()},
    }
