"""Sub-command ``bench``: per-step controller times, cost growth, pipeline throughput, memory,
replay conversion and placo as a peer (:mod:`wbc.bench`)."""

from __future__ import annotations

from wbc.cli.registry import register_command


@register_command
def _register(sub) -> None:
    from wbc.bench.app import add_arguments

    p = sub.add_parser(
        "bench",
        help="measure per-step controller times, pipeline throughput, memory, replay "
        "conversion and placo as a peer; table + JSON under logs/",
        description="Per control step (median/p99 µs) of generalized_transpose, ideal, qp (as "
        "shipped, warm, cold) on the shipped robots over the states of a closed-loop run, against "
        "the Pinocchio floor; growth with nv; a recorded 60 s space-arm run (throughput, MCAP "
        "bytes/step, peak RSS); the replay conversion; placo's DynamicsSolver in its own venv. "
        "Runs with OPENBLAS_NUM_THREADS=1 (in a child process if needed), and the per-step rows "
        "again in a default environment next to it. About 4-6 minutes; "
        "--quick about 1. --fuzz instead times the QP controllers on random, extreme and hostile inputs.",
    )
    add_arguments(p)
    p.set_defaults(func=_cmd_bench)


def _cmd_bench(args) -> int:
    import sys

    from wbc.bench.app import main

    argv = [a for a in sys.argv[1:] if a != "--debug"]
    if "bench" in argv:  # the options after the sub-command, as typed
        argv = argv[argv.index("bench") + 1 :]
    else:  # called programmatically: rebuild the options from the namespace
        argv = _argv_from(args)
    return main(argv)


def _argv_from(args) -> list[str]:
    out: list[str] = []
    for flag in (
        "quick",
        "no_sweep",
        "no_pipeline",
        "no_replay",
        "no_placo",
        "no_default_env",
        "keep_files",
        "profile",
    ):
        if getattr(args, flag, False):
            out.append("--" + flag.replace("_", "-"))
    fuzz = getattr(args, "fuzz", None)
    if fuzz is not None:
        out += ["--fuzz"] + ([str(fuzz)] if fuzz else [])
    for opt in ("steps", "placo_venv", "out_dir", "json", "seed", "py_spy", "fuzz_replay"):
        val = getattr(args, opt, None)
        if val is not None:
            out += ["--" + opt.replace("_", "-"), str(val)]
    for opt in ("robots", "pipeline_durations", "fuzz_cases"):
        val = getattr(args, opt, None)
        if val:
            out += ["--" + opt.replace("_", "-"), *map(str, val)]
    return out
