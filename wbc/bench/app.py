"""The ``wbc bench`` driver: :func:`run_bench` runs the measurements a
:class:`~wbc.bench.settings.BenchConfig` asks for and fills a :class:`~wbc.bench.report.Report`;
:func:`main` parses the options, re-runs itself with OpenBLAS on one thread when needed
(:data:`wbc.bench.ENV_SET_FIRST`), prints the report and writes it as JSON.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from wbc.bench import ENV_SET_FIRST
from wbc.bench.default_env import bench_default_env, child_steps
from wbc.bench.fuzz import DEFAULT_N, QUICK_N
from wbc.bench.peer_placo import bench_placo
from wbc.bench.peer_standing import bench_standing_peers
from wbc.bench.pipeline import child, run_child, summarize_pipeline
from wbc.bench.profiles import format_profiles, run_profiles
from wbc.bench.report import Report, evaluate_targets, format_report
from wbc.bench.settings import (
    ALL_SCENARIOS,
    ALL_TERMS,
    BENCH_SCENARIOS,
    FLOOR,
    FLOOR_AJ,
    PIPELINE_SCENARIO,
    PLACO_ROBOTS,
    BenchConfig,
)
from wbc.bench.states import States, capture_states
from wbc.bench.system import child_env, cpu_model, loadavg
from wbc.bench.timing import MIN_CPU_SHARE, bench_controllers, bench_sweep, growth
from wbc.util.provenance import git_commit, package_versions

__all__ = ["add_arguments", "config_from_args", "main", "run_bench"]


# ---------------------------------------------------------------------------------- driver


def machine_info() -> dict[str, Any]:
    """The machine, its load and the versions, for a report."""
    return {
        "date": _dt.datetime.now().isoformat(timespec="seconds"),
        "cpu": cpu_model(),
        "cpus": os.cpu_count(),
        "load_start": loadavg(),
        "load_end": [],
        "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "versions": package_versions(),
        "platform": platform.platform(),
        "git": git_commit(),
    }


def run_bench(cfg: BenchConfig, log: Callable[[str], None] = print) -> Report:
    """Everything in order; returns the report (also written as JSON by :func:`main`)."""
    t_start = time.perf_counter()
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    machine = machine_info()
    config = {
        "steps": cfg.steps,
        "warmup": cfg.warmup,
        "robots": list(cfg.robots),
        "sweep_joints": list(cfg.sweep_joints),
        "sweep_states": cfg.sweep_states,
        "pipeline_durations": list(cfg.pipeline_durations),
        "quick": cfg.quick,
        "seed": cfg.seed,
    }
    rep = Report(config=config, machine=machine)
    scen = dict(ALL_SCENARIOS)
    cases: dict[str, tuple[Any, States]] = {}
    # 1. per step
    for name in cfg.robots:
        log(f"[bench] {name}: capturing {cfg.steps} closed-loop states ({scen[name]}) ...")
        setup, states = capture_states(scen[name], cfg.steps, cfg.seed, label=name)
        rep.capture[name] = states.capture_wall_s
        cases[name] = (setup, states)
        rows = bench_controllers(setup, states, cfg.warmup)
        rep.per_step += rows
        log(
            "[bench]   " + ", ".join(f"{r['controller']} {r['median_us']:.1f}" for r in rows) + " µs (median)"
        )
    fit_rows = [r for r in rep.per_step if r["robot"] in dict(BENCH_SCENARIOS)]
    rep.growth["robots"] = growth(
        [r for r in fit_rows if not r["controller"].startswith("pinocchio")]
        + [r for r in fit_rows if r["controller"] == FLOOR]
    )
    # 1b. the same controllers in a default environment, next to OPENBLAS_NUM_THREADS=1
    if cfg.default_env:
        log("[bench] default environment vs OPENBLAS_NUM_THREADS=1, in child processes ...")
        try:
            rep.default_env = bench_default_env(cfg.robots, min(cfg.steps, 1000), cfg.warmup, cfg.seed, log)
            log(
                f"[bench]   worst ratios: median {rep.default_env['worst_median_ratio']:.2f}, "
                f"p99 {rep.default_env['worst_p99_ratio']:.2f}"
            )
        except (RuntimeError, subprocess.SubprocessError) as exc:
            rep.default_env = {"skipped": str(exc).splitlines()[-1]}
            log(f"[bench]   failed: {exc}")
    # 2. growth sweep
    if cfg.sweep_joints:
        log(f"[bench] cost growth: random free-floating trees, n_joints {list(cfg.sweep_joints)}")
        rep.sweep = bench_sweep(
            cfg.sweep_joints,
            cfg.sweep_states,
            min(cfg.warmup, 20),
            cfg.seed,
            progress=lambda s: log(f"[bench]   {s}"),
        )
        rows = [r for r in rep.sweep if r["controller"] != FLOOR_AJ and r["controller"] != ALL_TERMS]
        rep.growth["sweep"] = growth(rows)
        nvs = sorted({r["nv"] for r in rows})
        if len(nvs) >= 3:
            big = set(nvs[-3:])
            rep.growth["sweep_large"] = growth([r for r in rows if r["nv"] in big])
    # 5. placo (right after the per-step passes: same kind of load)
    if cfg.placo:
        pcases = {n: cases[n] for n in PLACO_ROBOTS if n in cases}
        if pcases:
            log("[bench] placo DynamicsSolver on the same states ...")
            venv = cfg.placo_venv or (cfg.out_dir / "bench-placo-venv")
            rep.placo = bench_placo(pcases, venv, cfg.out_dir / "bench-placo", cfg.warmup, log)
            if rep.placo.get("skipped"):
                log(f"[bench]   placo skipped: {rep.placo['skipped']}")
        if "humanoid+contacts" in cases:
            log("[bench] placo and TSID on the standing humanoid's states (own venvs) ...")
            setup, states = cases["humanoid+contacts"]
            rep.standing_peers = bench_standing_peers(setup, states, cfg.out_dir, cfg.warmup, log)
    else:
        rep.placo = {"skipped": "disabled (--no-placo)"}
    # 3. pipeline, 4. replay
    mcaps = []
    if cfg.pipeline:
        for d in cfg.pipeline_durations:
            out = cfg.out_dir / f"bench-pipeline-{d:g}s-{stamp}.mcap"
            log(f"[bench] pipeline: {PIPELINE_SCENARIO} {d:g} s at 1 kHz, recorded, own process ...")
            try:
                r = run_child("pipeline", {"duration": d, "out": str(out), "seed": cfg.seed})
                if r["cpu_share"] < MIN_CPU_SHARE:  # preempted by other processes: once more
                    log(f"[bench]   CPU share {r['cpu_share']:.2f} (busy machine): once more")
                    r2 = run_child("pipeline", {"duration": d, "out": str(out), "seed": cfg.seed})
                    r = r2 if r2["cpu_share"] > r["cpu_share"] else r
            except (RuntimeError, subprocess.SubprocessError) as exc:
                log(f"[bench]   failed: {exc}")
                continue
            rep.pipeline.append(r)
            mcaps.append(out)
            log(
                f"[bench]   {r['wall_s']:.2f} s wall, {r['sim_s_per_wall_s']:.2f}x real time, "
                f"{r['mcap_bytes_per_step']:.0f} B/step, peak RSS {(r['vmhwm_kb'] or 0) / 1024:.0f} MB"
            )
        rep.pipeline_summary = summarize_pipeline(rep.pipeline)
        if cfg.replay and rep.pipeline:
            longest = max(rep.pipeline, key=lambda r: r["steps"])
            rrd = Path(longest["path"]).with_suffix(".rrd")
            log(f"[bench] replay conversion of the {longest['steps']}-step recording ...")
            try:
                rep.replay = run_child("replay", {"mcap": longest["path"], "rrd": str(rrd)})
                rep.replay["source_steps"] = longest["steps"]
                log(f"[bench]   {rep.replay['method']}: {rep.replay['wall_s']:.2f} s")
            except (RuntimeError, subprocess.SubprocessError) as exc:
                rep.replay = {"error": str(exc).splitlines()[-1], "source_steps": longest["steps"]}
            if not cfg.keep_files and rrd.exists():
                rrd.unlink()
        if not cfg.keep_files:
            for p in mcaps:
                if p.exists():
                    p.unlink()
    rep.machine["load_end"] = loadavg()
    rep.targets = evaluate_targets(rep)
    rep.wall_s = time.perf_counter() - t_start
    return rep


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``wbc bench`` and ``tools/bench.py``."""
    p.add_argument(
        "--quick",
        action="store_true",
        help="small sizes (300 states, sweep to nv 38, 1 s + 3 s pipeline runs): ~1 min",
    )
    p.add_argument("--steps", type=int, help="closed-loop states per robot (default 2000)")
    p.add_argument(
        "--robots",
        nargs="+",
        choices=[r for r, _ in ALL_SCENARIOS],
        help="rows of the per-step table (default: all; space_arm+limits is the space "
        "arm with binding torque limits)",
    )
    p.add_argument("--no-sweep", action="store_true", help="skip the random-robot growth sweep")
    p.add_argument(
        "--no-pipeline", action="store_true", help="skip the recorded pipeline runs and the replay conversion"
    )
    p.add_argument("--no-replay", action="store_true", help="skip the replay conversion")
    p.add_argument("--no-placo", action="store_true", help="skip placo")
    p.add_argument(
        "--no-default-env",
        action="store_true",
        help="skip the per-step rows in a default environment (no OPENBLAS_NUM_THREADS)",
    )
    p.add_argument(
        "--placo-venv", type=Path, help="venv for placo (default logs/bench-placo-venv; created on first use)"
    )
    p.add_argument(
        "--pipeline-durations",
        type=float,
        nargs="+",
        metavar="S",
        help="simulated seconds of the pipeline runs (default 10 60)",
    )
    p.add_argument("--out-dir", type=Path, default=Path("logs"), help="where files go (logs/)")
    p.add_argument("--json", type=Path, help="JSON path (default logs/bench-<time>.json)")
    p.add_argument("--keep-files", action="store_true", help="keep the pipeline recordings and the .rrd")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--profile",
        action="store_true",
        help="instead of the benchmark: sample the worst misses (humanoid ideal and qp "
        "warm, the binding space-arm qp, the recorded pipeline) with py-spy and print "
        "the top functions in µs per step",
    )
    p.add_argument(
        "--fuzz",
        type=int,
        nargs="?",
        const=0,
        default=None,
        metavar="N",
        help="instead of the benchmark: the solve time of QPController and ContactQPController on "
        f"N random, extreme and hostile inputs per robot (default {DEFAULT_N}, with --quick {QUICK_N}); "
        "per robot CPU median/p99/max, calls over 2 ms, NaN, limit violations, statuses, the worst input",
    )
    p.add_argument(
        "--fuzz-cases",
        nargs="+",
        metavar="CASE",
        help="only these fuzz cases: qp:<robot> or contact_qp:<scenario> (default: all)",
    )
    p.add_argument(
        "--fuzz-replay",
        type=Path,
        metavar="JSON",
        help="solve the worst inputs of a --fuzz report again (after the input before each); print the times",
    )
    p.add_argument(
        "--py-spy",
        default=None,
        metavar="PATH",
        help="py-spy executable for --profile (default: py-spy on PATH; install it with pip install py-spy)",
    )


def config_from_args(args: argparse.Namespace) -> BenchConfig:
    """The :class:`~wbc.bench.settings.BenchConfig` of parsed ``wbc bench`` options."""
    kw: dict[str, Any] = {
        "out_dir": args.out_dir,
        "json_path": args.json,
        "seed": args.seed,
        "keep_files": args.keep_files,
        "placo": not args.no_placo,
        "default_env": not args.no_default_env,
        "placo_venv": args.placo_venv,
        "pipeline": not args.no_pipeline,
        "replay": not args.no_replay,
    }
    if args.steps:
        kw["steps"] = args.steps
    if args.robots:
        kw["robots"] = tuple(r for r, _ in ALL_SCENARIOS if r in args.robots)
    if args.no_sweep:
        kw["sweep_joints"] = ()
    if args.pipeline_durations:
        kw["pipeline_durations"] = tuple(args.pipeline_durations)
    cfg = BenchConfig.quick_config(**kw) if args.quick else BenchConfig(**kw)
    cfg.warmup = min(cfg.warmup, max(1, cfg.steps // 4))
    return cfg


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    return str(o)


def write_json(rep: Report, path: Path) -> Path:
    """Write the report as JSON to ``path`` (parents created, an existing file replaced once the
    new one is complete); returns the path."""
    return write_doc(rep.to_json(), Path(path))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``wbc bench`` / ``tools/bench.py`` / ``python -m wbc.bench``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "--_child":  # internal: one pipeline run / replay in its own process
        a = json.loads(argv[2])
        if argv[1] == "default_env":  # the per-step rows in the child's own environment
            out = child_steps(
                a["robots"], a["steps"], a["warmup"], a.get("seed", 0), a.get("in_process", False)
            )
        else:
            out = child(argv[1], a)
        print(json.dumps(out, default=_json_default))
        return 0
    if not ENV_SET_FIRST:
        # NumPy was imported before OPENBLAS_NUM_THREADS=1: run in a child process that has it
        cmd = [sys.executable, "-m", "wbc.bench", *argv]
        return subprocess.run(cmd, env=child_env()).returncode
    parser = argparse.ArgumentParser(prog="wbc bench", description=__doc__.split("\n")[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    cfg = config_from_args(args)
    cfg.out_dir.mkdir(parents=True, exist_ok=True)
    if args.fuzz is not None or args.fuzz_replay is not None:
        return _main_fuzz(args, cfg)
    if args.profile:
        spy = args.py_spy or shutil.which("py-spy")
        if spy is None:
            print("wbc bench --profile needs py-spy: pip install py-spy (or --py-spy PATH)", file=sys.stderr)
            return 2
        res = run_profiles(
            spy,
            cfg.out_dir / "bench-profiles",
            steps=min(cfg.steps, 2000),
            reps=2 if cfg.quick else 8,
            log=lambda s: print(s, file=sys.stderr, flush=True),
        )
        print(format_profiles(res))
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        path = cfg.json_path or cfg.out_dir / f"bench-profile-{stamp}.json"
        path.write_text(json.dumps(res, indent=1, default=_json_default))
        print(f"\nJSON: {path}")
        return 0
    rep = run_bench(cfg, log=lambda s: print(s, file=sys.stderr, flush=True))
    text = format_report(rep)
    print(text)
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    path = write_json(rep, cfg.json_path or cfg.out_dir / f"bench-{stamp}.json")
    print(f"\nJSON: {path}")
    return 0


def _main_fuzz(args: argparse.Namespace, cfg: BenchConfig) -> int:
    """``--fuzz [N]`` and ``--fuzz-replay JSON``: tables on stdout, the report as JSON."""
    from wbc.bench import fuzz
    from wbc.exceptions import WbcError

    def log(s: str) -> None:
        print(s, file=sys.stderr, flush=True)

    try:
        cases = [fuzz.case_by_name(c) for c in args.fuzz_cases] if args.fuzz_cases else None
        if args.fuzz_replay is not None:
            rows = fuzz.replay(args.fuzz_replay, [c.name for c in cases or ()])
            print(fuzz.format_replay(rows))
            return 0
        n = args.fuzz or (QUICK_N if cfg.quick else DEFAULT_N)
        if cfg.json_path is not None:  # refused now, not after a run of hours
            from wbc.util.outputs import check_output

            check_output(cfg.json_path, replace=True, what="fuzz report")
        machine = machine_info()
        t0 = time.perf_counter()
        results = fuzz.run_fuzz(n, cfg.seed, cases, log=log)
    except WbcError as exc:
        print(f"wbc bench: error: {exc}", file=sys.stderr)
        return 2
    machine["load_end"] = loadavg()
    config = {
        "n": n,
        "seed": cfg.seed,
        "cases": [r.case.name for r in results],
        "wall_s": time.perf_counter() - t0,
    }
    doc = fuzz.fuzz_document(results, config, machine)
    print(fuzz.format_fuzz(doc["results"]))
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    try:
        path = write_doc(
            doc, cfg.json_path or cfg.out_dir / f"bench-fuzz-{stamp}.json", unique=cfg.json_path is None
        )
    except WbcError as exc:
        print(f"wbc bench: error: {exc}", file=sys.stderr)
        return 2
    print(f"\nJSON: {path}")
    return 0


def write_doc(doc: dict[str, Any], path: Path, *, unique: bool = False) -> Path:
    """Write ``doc`` as JSON through :func:`wbc.util.outputs.create_output` (a default name is
    made unique; a name given is replaced); returns the path written."""
    from wbc.util.outputs import create_output

    data = json.dumps(doc, indent=1, default=_json_default).encode()
    out = create_output(path, replace=not unique, unique=unique, what="benchmark report")
    try:
        assert out.file is not None
        out.file.write(data)
    except BaseException:
        out.discard()
        raise
    return out.commit()
