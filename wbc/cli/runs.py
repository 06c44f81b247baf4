"""Sub-commands for simulation runs: ``scenarios``, ``run``, ``compare``, ``demo``, ``inspect``."""

from __future__ import annotations

import argparse
import datetime as _dt
import math
from pathlib import Path

from wbc.cli.registry import print_table, register_command
from wbc.sim.scenario import KNOWN_CONTROLLERS, PLANTS, list_scenarios, load_scenario

DEMO_SCENARIO = "space_arm_reach"
DEMO_DURATION = 3.0
"""`wbc demo` = `wbc compare space_arm_reach --duration 3` into ./logs/."""


def _default_out(scenario_name: str, what: str) -> Path:
    """``logs/<scenario>-<what>-YYYYmmdd-HHMMSS.mcap``, made file-system safe; made unique when
    the recording is created (``-2``, ``-3``, … for runs started in the same second)."""
    from wbc.util.outputs import default_name

    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("logs") / default_name(f"{scenario_name}-{what}-{stamp}", ".mcap")


def run_inputs(setup) -> list:
    """The files a run reads, which its output must never replace: scenario TOML and URDF."""
    src = setup.scenario.source
    return [src if src and Path(src).exists() else None, setup.robot.urdf_path]


def _fmt(x: float, scale: float = 1.0, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x * scale:.{digits}g}"


def _range(lo: float, hi: float) -> str:
    a, b = _fmt(lo, digits=3), _fmt(hi, digits=3)
    return a if a == b else f"{a}–{b}"


def print_metrics(results, wide: bool = False) -> None:
    """The metrics table, one row per driving controller: the columns that fit 100 characters, or
    every column with ``wide`` (``--wide``)."""
    if wide:
        _print_wide(results)
    else:
        head = (
            ("", "final", "RMS", "settle", "|F|/|Fd|", "|F|/|Fd|", "angle", "limit", "QP p99"),
            ("driver", "err (m)", "err (m)", "(s)", "mean", "min–max", "max (°)", "hits", "(µs)"),
        )
        body = [
            (
                m.driver,
                _fmt(m.final_error, digits=3),
                _fmt(m.rms_error, digits=3),
                _fmt(m.settling_time, digits=3),
                _fmt(m.force_ratio_mean, digits=3),
                _range(m.force_ratio_min, m.force_ratio_max),
                _fmt(m.angle_max_deg, digits=3),
                str(m.limit_hit_steps),
                _fmt(m.qp_solve_p99_us, digits=3),
            )
            for m in results
        ]
        print_table(head, body)
    _print_contact_metrics(results, wide)
    _print_joint_limits(results)
    _print_task_metrics(results)


def _print_wide(results) -> None:
    head = (
        "driver",
        "final err (m)",
        "RMS err (m)",
        "settle (s)",
        "|F|/|Fd| mean",
        "min",
        "max",
        "angle mean (deg)",
        "max",
        "limit-hit steps",
        "QP median (us)",
        "QP p99 (us)",
    )
    body = []
    for m in results:
        body.append(
            (
                m.driver,
                _fmt(m.final_error),
                _fmt(m.rms_error),
                _fmt(m.settling_time),
                _fmt(m.force_ratio_mean),
                _fmt(m.force_ratio_min),
                _fmt(m.force_ratio_max),
                _fmt(m.angle_mean_deg, digits=3),
                _fmt(m.angle_max_deg, digits=3),
                str(m.limit_hit_steps),
                _fmt(m.qp_solve_median_us, digits=3),
                _fmt(m.qp_solve_p99_us, digits=3),
            )
        )
    print_table(head, body)


def _print_contact_metrics(results, wide: bool) -> None:
    contact = [m for m in results if not math.isnan(m.contact_drift_max)]
    if not contact:
        return
    print()
    names = list(contact[0].per_controller_cone_violation)
    if wide:
        head = (
            "driver",
            "cone violation max (N)",
            "violating steps",
            "min normal force (N)",
            "contact drift max (m)",
            "base height change max (m)",
            *(f"{n} predicted violation max (N)" for n in names),
        )
    else:  # the per-controller predictions only with --wide
        head = (
            ("", "cone violation", "violating", "min normal", "contact drift", "base height"),
            ("driver", "max (N)", "steps", "force (N)", "max (m)", "change max (m)"),
        )
    body = [
        (
            m.driver,
            _fmt(m.contact_cone_violation_max, digits=3),
            str(m.contact_violation_steps),
            _fmt(m.contact_normal_force_min, digits=4),
            _fmt(m.contact_drift_max, digits=2),
            _fmt(m.base_height_change_max, digits=3),
            *(
                (_fmt(m.per_controller_cone_violation.get(n, float("nan")), digits=3) for n in names)
                if wide
                else ()
            ),
        )
        for m in contact
    ]
    print_table(head, body)


def _print_joint_limits(results) -> None:
    """The plant's URDF joint-limit violations per run (steps beyond a limit, worst excess)."""
    measured = [m for m in results if not math.isnan(m.joint_limit_excess_max)]
    if not measured:
        return
    print()
    head = (
        ("", "position limits", "worst excess", "velocity limits", "worst excess"),
        ("driver", "violating steps", "(rad or m)", "violating steps", "(rad/s or m/s)"),
    )
    body = [
        (
            m.driver,
            str(m.joint_limit_violation_steps),
            _fmt(m.joint_limit_excess_max, digits=3),
            str(m.velocity_limit_violation_steps),
            _fmt(m.velocity_limit_excess_max, digits=3),
        )
        for m in results
        if m in measured
    ]
    print_table(head, body)


def _clip(text: str, width: int) -> str:
    return text if len(text) <= width else text[: width - 1] + "…"


def _print_task_metrics(results) -> None:
    """Per task of the whole-body controller, in every run: ‖achieved − desired‖ (RMS, max) and
    the tracking error (RMS, final)."""
    rows = [(m, tm) for m in results for tm in m.tasks]
    if not rows:
        return
    print()
    print("tasks of the whole-body controller (error = |achieved - desired|; in a run another")
    print("controller drives: what it would have commanded there)")
    head = (
        ("", "", "", "", "error", "error", "", "tracking", "tracking", ""),
        ("driver", "task", "type", "lvl", "RMS", "max", "unit", "RMS", "final", "unit"),
    )
    body = [
        (
            _clip(m.driver, 12),
            _clip(tm.name if tm.controller == "wholebody" else f"{tm.controller}:{tm.name}", 16),
            _clip(tm.type, 10),
            str(tm.level),
            _fmt(tm.error_rms, digits=3),
            _fmt(tm.error_max, digits=3),
            _clip(tm.unit, 9),
            _fmt(tm.tracking_rms, digits=3),
            _fmt(tm.tracking_final, digits=3),
            tm.tracking_unit or "-",
        )
        for m, tm in rows
    ]
    print_table(head, body)


def execute(scenario_ref: str, drivers: list[str], args, what: str) -> int:
    """Run ``scenario_ref`` once per driver into one recording; print metrics and where it is."""
    from wbc.logs.recorder import Recorder
    from wbc.sim.run import RunInterrupted, prepare, run_metadata, simulate
    from wbc.util.progress import progress_bar

    scenario = load_scenario(scenario_ref)
    if args.duration is not None:
        scenario = scenario.with_duration(args.duration)
    if getattr(args, "plant", None):
        scenario = scenario.with_plant(args.plant)
    for d in drivers:
        if d not in scenario.controllers:
            from wbc.exceptions import ScenarioError

            raise ScenarioError(
                f"controller {d!r} is not in the scenario's controllers {list(scenario.controllers)}",
                path=scenario.source,
                key="controllers",
            )
    setup = prepare(scenario, seed=args.seed)  # every error before anything is written
    from wbc.util.outputs import check_output

    inputs = run_inputs(setup)
    force = bool(getattr(args, "force", False))
    if args.out:
        out = check_output(args.out, replace=force, inputs=inputs, what="recording")
    else:
        out = _default_out(scenario.name, what)
    check_free_space(out, estimate_recording_bytes(setup, len(drivers)))
    metadata = run_metadata(scenario, args.seed, drivers)
    urdf_path = setup.robot.urdf_path
    if urdf_path is not None:  # where the replay looks for the URDF's relative meshes
        metadata["urdf"] = {"path": str(Path(urdf_path).resolve())}
    attachments = _mesh_attachments(setup.robot) if getattr(args, "embed_meshes", False) else {}
    results = []
    quiet = args.quiet
    # written to <out>.partial, named when finalized (also after Ctrl-C or an error of the run; a
    # write error leaves the .partial file, which the message names); nothing left if this raises
    rec = Recorder(
        out,
        urdf_text=setup.robot.urdf_text or "",
        metadata=metadata,
        attachments=attachments,
        overwrite=force,
        unique=not args.out,
    )
    try:
        with rec:
            for d in drivers:
                show = not quiet and scenario.steps * scenario.dt > 1.0
                with progress_bar(
                    scenario.steps, f"{scenario.name} [{d}]", quiet=not show, unit="step"
                ) as bar:
                    try:
                        results.append(
                            simulate(
                                setup,
                                d,
                                recorder=rec,
                                run_name=d,
                                progress=lambda done, total: bar.update_to(done),
                            )
                        )
                    except RunInterrupted as exc:
                        results.append(exc.metrics)
                        raise
    except RunInterrupted:
        print_metrics(results, wide=args.wide)
        print(f"interrupted: recording finalized at {rec.path}")
        raise
    out = rec.path
    if not quiet:
        print(
            f"scenario {scenario.name}: {scenario.steps} steps of {scenario.dt * 1e3:g} ms, "
            f"robot {scenario.robot}, plant {scenario.plant}, controllers evaluated every step: "
            f"{', '.join(scenario.controllers)}"
        )
    print_metrics(results, wide=args.wide)
    print(f"recording: {out}")
    print(f"replay:    wbc replay {out}")
    return 0


def _mesh_attachments(robot) -> dict[str, bytes]:
    """The URDF's mesh files by reference, for ``--embed-meshes``; the missing ones named once."""
    import sys

    from wbc.viz.meshes import collect_mesh_files

    files, missing = collect_mesh_files(robot.urdf_text or "", robot.urdf_path)
    for ref in missing:
        print(f"wbc: mesh not found, not embedded: {ref}", file=sys.stderr)
    return files


BYTES_PER_LINK_STEP = 60
BYTES_PER_CONTROLLER_STEP = 250
BYTES_FIXED_PER_STEP = 400
"""A generous model of a recording's size per simulated step (zstd-compressed; measured 760-900
B/step for the 7-DoF space arm with three controllers)."""


def estimate_recording_bytes(setup, runs: int) -> int:
    """Upper estimate of the MCAP size of ``runs`` runs of the scenario, bytes."""
    n_links = len(setup.robot.model.frames)
    per_step = (
        BYTES_FIXED_PER_STEP
        + BYTES_PER_LINK_STEP * n_links
        + BYTES_PER_CONTROLLER_STEP * len(setup.scenario.controllers)
    )
    return runs * setup.scenario.steps * per_step + len(setup.robot.urdf_text or "") + 65536


def check_free_space(out: Path, needed: int) -> None:
    """Raise RecordingError before the run when the output's file system cannot hold it."""
    import os
    import shutil

    from wbc.exceptions import RecordingError

    if os.environ.get("WBC_SPACE_CHECK") == "0":  # lets tests exercise a disk filling mid-run
        return
    folder = out.resolve().parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not os.access(folder, os.W_OK):
        return  # the recorder says why it cannot write there
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return  # unknown: the recorder reports any write error itself
    if free < needed:
        raise RecordingError(
            f"No space left on device for the recording {str(out)!r}: it needs about "
            f"{needed / 1e6:.1f} MB and {free / 1e6:.1f} MB are free on {str(folder)!r}; "
            "free some space, write elsewhere with --out, or shorten the run with --duration"
        )


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--out", help="recording path (default: logs/<scenario>-<what>-<time>.mcap, never an existing file)"
    )
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    p.add_argument("--duration", type=float, help="override the scenario's duration, s")
    p.add_argument("--seed", type=int, default=0, help="seed of the initial-state perturbation")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--wide", action="store_true", help="every metric column (wider than 100 characters)")
    p.add_argument(
        "--embed-meshes",
        action="store_true",
        help="store the URDF's mesh files in the recording (MCAP attachments), for a replay elsewhere",
    )
    p.add_argument(
        "--plant", choices=PLANTS, help="simulator (default: the scenario's plant, else pinocchio)"
    )


@register_command
def _register(sub) -> None:
    p = sub.add_parser("scenarios", help="list the shipped scenarios")
    p.set_defaults(func=_cmd_scenarios)

    p = sub.add_parser("run", help="run a scenario closed-loop with one controller, record MCAP")
    p.add_argument("scenario", help="shipped scenario name or path to a TOML file")
    p.add_argument(
        "--controller", choices=KNOWN_CONTROLLERS, help="driving controller (default: the scenario's driver)"
    )
    _add_run_options(p)
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("compare", help="run a scenario once per controller into one recording")
    p.add_argument("scenario", help="shipped scenario name or path to a TOML file")
    _add_run_options(p)
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser(
        "demo", help=f"compare on the default scenario ({DEMO_SCENARIO}, {DEMO_DURATION:g} s) into ./logs/"
    )
    _add_run_options(p)
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("inspect", help="print a recording's channels, counts, duration, metadata")
    p.add_argument("log", help="MCAP recording")
    p.set_defaults(func=_cmd_inspect)


def _cmd_scenarios(args) -> int:
    rows = []
    for name in list_scenarios():
        sc = load_scenario(name)
        rows.append((name, sc.robot, sc.target.type, f"{sc.duration:g}", sc.driver, sc.description))
    print_table(("scenario", "robot", "target", "duration (s)", "driver", "description"), rows)
    return 0


def _cmd_run(args) -> int:
    scenario = load_scenario(args.scenario)
    driver = args.controller or scenario.driver
    return execute(args.scenario, [driver], args, f"run-{driver}")


def _cmd_compare(args) -> int:
    scenario = load_scenario(args.scenario)
    return execute(args.scenario, list(scenario.controllers), args, "compare")


def _cmd_demo(args) -> int:
    if args.duration is None:
        args.duration = DEMO_DURATION
    return _cmd_compare(argparse.Namespace(**{**vars(args), "scenario": DEMO_SCENARIO}))


def _cmd_inspect(args) -> int:
    from wbc.logs.inspect import inspect_recording

    print(inspect_recording(args.log))
    return 0
