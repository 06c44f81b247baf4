"""Per-step controller times in a default environment next to ``OPENBLAS_NUM_THREADS=1``.

A user's process has whatever thread count NumPy's and SciPy's OpenBLAS pick (one per core); the
rest of ``wbc bench`` runs with one thread. This part times the same controllers, on the same
closed-loop states, in child processes with each environment: ``default`` has neither
``OPENBLAS_NUM_THREADS`` nor ``OMP_NUM_THREADS`` (every other variable, ``OPENBLAS_CORETYPE``
included, is left as it is) and enters the library as a user does (no thread guard around the
timed loop), ``one thread`` has both set to 1. The children alternate (one thread, default, one
thread, default, …, :data:`ROUNDS` runs each) so that both see the same load, and each row keeps,
for each statistic, the best of its runs (the median and the p99 separately: the least disturbed
run estimates each). The ratios default / one thread of the median and the p99 are the result: the
library is as fast as it is with the variable when they stay near 1 (targets: median ≤ 1.2, p99 ≤
1.5).

Two identical environments show how far apart such ratios fall by noise alone: the **A/A
control** compares the best of the odd one-thread runs with the best of the even ones (best of 2
against best of 2: half the runs of the main ratio's sides, so its spread is somewhat wider than
the main ratio's noise). A default/one-thread ratio within the control's spread is noise; the
BLAS worker ticks (the default child's other threads' CPU time) show directly whether BLAS left the
calling thread. The **in-process** comparison removes the process-to-process part of the noise:
the default child times each row again, interleaved per state, with its BLAS thread counts as
they are and with every BLAS set to one thread between the timed calls (:func:`_in_process`), so
that only the thread count differs between the two sides.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

AS_IS = "WBC_BENCH_BLAS_AS_IS"
"""Set in the default-environment child: :mod:`wbc.bench` then leaves the BLAS variables unset."""
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
TARGET_MEDIAN_RATIO = 1.2
TARGET_P99_RATIO = 1.5
ROUNDS = 4
"""Runs of each environment (even: the A/A control splits the one-thread runs in two interleaved
halves)."""
IN_PROCESS_REPEATS = 3
"""Controllers per side of the in-process comparison (a state's time: the least of its repeats)."""

__all__ = ["TARGET_MEDIAN_RATIO", "TARGET_P99_RATIO", "bench_default_env", "child_steps"]


def worker_cpu_ticks() -> int:
    """CPU time (clock ticks) of this process's threads other than the calling one, from
    ``/proc/self/task``: what BLAS worker threads spent (0 when they never ran); -1 off Linux."""
    import os
    import threading

    me = threading.get_native_id()
    try:
        tids = os.listdir("/proc/self/task")
    except OSError:
        return -1
    total = 0
    for tid in tids:
        if int(tid) == me:
            continue
        try:
            with open(f"/proc/self/task/{tid}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue  # the thread ended
        total += int(fields[11]) + int(fields[12])  # utime + stime
    return total


def child_steps(
    robots: Sequence[str], steps: int, warmup: int, seed: int, in_process: bool = False
) -> dict[str, Any]:
    """In the child: the BLAS thread counts it started with, and the per-step rows of each robot
    (with ``in_process``, each row also timed with BLAS set to one thread at run time)."""
    import numpy  # noqa: F401  (its BLAS loaded before the count is read)
    import scipy.linalg  # noqa: F401
    from threadpoolctl import threadpool_info

    from wbc.bench.settings import ALL_SCENARIOS
    from wbc.bench.states import capture_states
    from wbc.bench.timing import bench_controllers

    blas = [d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"]
    scen = dict(ALL_SCENARIOS)
    rows = []
    for name in robots:
        setup, states = capture_states(scen[name], steps, seed, label=name)
        contact = bool(setup.scenario.contacts)
        variants = ("ideal", "qp") if contact else ("generalized_transpose", "ideal", "qp")
        for variant in variants:
            ticks = worker_cpu_ticks()
            (r,) = bench_controllers(setup, states, warmup, variants=(variant,), floors=False)
            row = {k: r[k] for k in ("robot", "controller", "nv", "median_us", "p99_us", "cpu_share")}
            row["worker_ticks"] = worker_cpu_ticks() - ticks
            if in_process:
                row["in_process"] = _in_process(setup, states, warmup, variant)
            rows.append(row)
    return {"blas_threads": blas, "rows": rows}


def _in_process(setup, states, warmup: int, variant: str) -> dict[str, float]:
    """The row again in this process, interleaved per state: :data:`IN_PROCESS_REPEATS` controllers
    of the variant per side, each over the whole closed-loop sequence, one side timed with the BLAS
    thread counts as they are, the other with every BLAS set to one thread (set between the timed
    calls); the order alternates from call to call and the robot's state cache is cleared before
    each. A state's time on a side is the least of its repeats (what the state costs without an
    interruption: a preemption falls on one call, not on all three). Slow drifts of the machine
    then fall on both sides alike; only the thread count differs."""
    import numpy as np

    from wbc.bench.timing import make_contact_variant, make_variant
    from wbc.dynamics.terms import compute_terms
    from wbc.util.threads import blas_thread_counts, set_blas_thread_counts

    robot, task = setup.robot, setup.task
    contacts = bool(setup.scenario.contacts)
    as_is = blas_thread_counts()
    one = [1] * len(as_is)

    def make():
        if contacts:
            return make_contact_variant(variant, setup)
        return make_variant(variant, robot, task, setup.scenario.null_damping)

    def counts(single: bool) -> None:
        set_blas_thread_counts(one if single else as_is)

    ctrls = {side: [make() for _ in range(IN_PROCESS_REPEATS)] for side in ("as_is", "one")}

    def call(side: str, r: int, q, v, f) -> int:
        counts(side == "one")
        robot.state_cache.clear()
        t0 = time.perf_counter_ns()
        terms = compute_terms(robot, q, task, v)
        ctrls[side][r].command(terms, v, f)
        return time.perf_counter_ns() - t0

    n = len(states)
    raw = {side: np.empty((IN_PROCESS_REPEATS, n)) for side in ctrls}
    try:
        for i in range(max(0, n - warmup), n):
            for side in ctrls:
                for r in range(IN_PROCESS_REPEATS):
                    call(side, r, states.q[i], states.v[i], states.force[i])
        for i in range(n):
            for r in range(IN_PROCESS_REPEATS):
                order = ("as_is", "one") if (i + r) % 2 == 0 else ("one", "as_is")
                for side in order:
                    raw[side][r, i] = call(side, r, states.q[i], states.v[i], states.force[i])
    finally:
        counts(False)
        robot.state_cache.clear()
    times = {side: t.min(axis=0) for side, t in raw.items()}  # a state's cost without interference
    out = {
        f"{side}_{stat}": float(fn(t)) / 1e3
        for side, t in times.items()
        for stat, fn in (("median_us", np.median), ("p99_us", lambda t: np.percentile(t, 99)))
    }
    out["median_ratio"] = out["as_is_median_us"] / out["one_median_us"]
    out["p99_ratio"] = out["as_is_p99_us"] / out["one_p99_us"]
    return out


def _env(default: bool) -> dict[str, str]:
    from wbc.bench.system import child_env

    env = child_env()
    if default:
        for name in THREAD_VARIABLES:
            env.pop(name, None)
        env[AS_IS] = "1"
    return env


def _run(default: bool, args: dict[str, Any], timeout: float) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "wbc.bench", "--_child", "default_env", json.dumps(args)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=_env(default))
    if res.returncode != 0:
        tail = "\n".join((res.stderr or res.stdout).strip().splitlines()[-15:])
        raise RuntimeError(f"default-environment child failed (exit {res.returncode}):\n{tail}")
    return json.loads([ln for ln in res.stdout.splitlines() if ln.startswith("{")][-1])


def bench_default_env(
    robots: Sequence[str],
    steps: int,
    warmup: int,
    seed: int,
    log: Callable[[str], None] = print,
    timeout: float = 1800.0,
) -> dict[str, Any]:
    """Rows (robot, controller, median and p99 in each environment, their ratios) and the worst
    ratios; see the module doc."""
    args = {"robots": list(robots), "steps": steps, "warmup": warmup, "seed": seed}
    runs: dict[str, list[dict[tuple[str, str], dict[str, Any]]]] = {"default": [], "one": []}
    threads: dict[str, list[int]] = {}
    inproc: dict[tuple[str, str], dict[str, float] | None] = {}
    for rnd in range(ROUNDS):
        for label, default in (("one", False), ("default", True)):
            log(
                f"[bench]   {'default environment' if default else 'OPENBLAS_NUM_THREADS=1'} child, "
                f"round {rnd + 1}/{ROUNDS} ..."
            )
            in_process = default and rnd == 0  # once: it alternates its own passes
            out = _run(default, {**args, "in_process": in_process}, timeout)
            threads[label] = out["blas_threads"]
            runs[label].append({(r["robot"], r["controller"]): r for r in out["rows"]})
            if in_process:
                inproc = {(r["robot"], r["controller"]): r.get("in_process") for r in out["rows"]}
    best_one, best_default = _best(runs["one"]), _best(runs["default"])
    control_a, control_b = _best(runs["one"][0::2]), _best(runs["one"][1::2])  # interleaved halves
    rows = []
    for key, one in best_one.items():
        dflt = best_default.get(key)
        if dflt is None:
            continue
        a, b = control_a.get(key), control_b.get(key)
        rows.append(
            {
                "robot": key[0],
                "controller": key[1],
                "nv": one["nv"],
                "default_median_us": dflt["median_us"],
                "one_median_us": one["median_us"],
                "median_ratio": dflt["median_us"] / one["median_us"],
                "default_p99_us": dflt["p99_us"],
                "one_p99_us": one["p99_us"],
                "p99_ratio": dflt["p99_us"] / one["p99_us"],
                "default_worker_ticks": dflt.get("worker_ticks", -1),
                "control_median_ratio": _spread(a, b, "median_us"),
                "control_p99_ratio": _spread(a, b, "p99_us"),
                "in_process": inproc.get(key),
            }
        )
    worst_median = max((r["median_ratio"] for r in rows), default=float("nan"))
    worst_p99 = max((r["p99_ratio"] for r in rows), default=float("nan"))
    control_median = max((r["control_median_ratio"] for r in rows), default=float("nan"))
    control_p99 = max((r["control_p99_ratio"] for r in rows), default=float("nan"))
    inproc_rows = [r["in_process"] for r in rows if r["in_process"]]
    inproc_median = max((r["median_ratio"] for r in inproc_rows), default=float("nan"))
    inproc_p99 = max((r["p99_ratio"] for r in inproc_rows), default=float("nan"))
    return {
        "blas_threads_default": threads.get("default", []),
        "blas_threads_one": threads.get("one", []),
        "steps": steps,
        "rounds": ROUNDS,
        "rows": rows,
        "worst_median_ratio": worst_median,
        "worst_p99_ratio": worst_p99,
        "control_worst_median_ratio": control_median,
        "control_worst_p99_ratio": control_p99,
        "in_process_worst_median_ratio": inproc_median,
        "in_process_worst_p99_ratio": inproc_p99,
        "in_process_met": bool(inproc_median <= TARGET_MEDIAN_RATIO and inproc_p99 <= TARGET_P99_RATIO),
        "default_worker_ticks": max((r["default_worker_ticks"] for r in rows), default=-1),
        "met": bool(worst_median <= TARGET_MEDIAN_RATIO and worst_p99 <= TARGET_P99_RATIO),
    }


def _best(runs: list[dict[tuple[str, str], dict[str, Any]]]) -> dict[tuple[str, str], dict[str, Any]]:
    """Per row, the least median and the least p99 over ``runs`` (each statistic separately), and
    the most BLAS worker ticks of any of the runs."""
    out: dict[tuple[str, str], dict[str, Any]] = {}
    for run in runs:
        for key, r in run.items():
            old = out.get(key)
            if old is None:
                out[key] = dict(r)
                continue
            if r["median_us"] < old["median_us"]:
                old["median_us"] = r["median_us"]
            old["p99_us"] = min(old["p99_us"], r["p99_us"])
            old["worker_ticks"] = max(old.get("worker_ticks", -1), r.get("worker_ticks", -1))
    return out


def _spread(a: dict[str, Any] | None, b: dict[str, Any] | None, stat: str) -> float:
    """max(a/b, b/a) of one statistic of the two halves of the A/A control (≥ 1)."""
    if a is None or b is None or a[stat] <= 0 or b[stat] <= 0:
        return float("nan")
    return max(a[stat] / b[stat], b[stat] / a[stat])


def format_default_env(res: dict[str, Any], table: Callable[..., list[str]]) -> list[str]:
    """The report's section (``table`` is the report's table formatter)."""
    if not res:
        return []
    nan = float("nan")
    if res.get("skipped"):
        return ["", f"## Default environment: skipped ({res['skipped']})"]
    lines = [
        "",
        f"## Per control step (µs) in a default environment vs OPENBLAS_NUM_THREADS=1: {res['steps']} "
        f"states per robot, child processes alternating, {res['rounds']} runs each, each statistic "
        "the best of its runs",
        f"BLAS threads at start: default {res['blas_threads_default']}, with the variable "
        f"{res['blas_threads_one']}; targets: median ratio ≤ {TARGET_MEDIAN_RATIO}, p99 ratio ≤ "
        f"{TARGET_P99_RATIO}; BLAS worker ticks = CPU time (1/100 s) of the default child's other "
        "threads during the row's timed passes (0: BLAS never left the calling thread, whatever the load)",
        "",
    ]
    body = [
        (
            r["robot"],
            r["controller"],
            f"{r['default_median_us']:.1f}",
            f"{r['one_median_us']:.1f}",
            f"{r['median_ratio']:.2f}",
            f"{r['default_p99_us']:.1f}",
            f"{r['one_p99_us']:.1f}",
            f"{r['p99_ratio']:.2f}",
            str(r.get("default_worker_ticks", "-")),
            f"{r.get('control_median_ratio', nan):.2f} / {r.get('control_p99_ratio', nan):.2f}",
            _pair(r.get("in_process")),
        )
        for r in res["rows"]
    ]
    head = (
        "robot",
        "controller",
        "median dflt",
        "median 1 thr",
        "ratio",
        "p99 dflt",
        "p99 1 thr",
        "ratio",
        "BLAS worker ticks",
        "A/A med / p99",
        "in-process med / p99",
    )
    lines += table(head, body, set(range(2, 11)))
    lines.append(
        f"worst ratios: median {res['worst_median_ratio']:.2f}, p99 {res['worst_p99_ratio']:.2f} "
        f"({'met' if res['met'] else 'NOT met'}); BLAS worker ticks in the default environment: "
        f"{res.get('default_worker_ticks', -1)} at most"
    )
    if "control_worst_p99_ratio" in res:
        lines.append(
            "A/A control (one thread against one thread, halves of its runs): worst spread median "
            f"{res['control_worst_median_ratio']:.2f}, p99 {res['control_worst_p99_ratio']:.2f} — ratios "
            "within this spread are measurement noise"
        )
    if "in_process_worst_p99_ratio" in res:
        lines.append(
            "in-process (the default child, its BLAS as is against set to one thread at run time, "
            f"interleaved per state): worst ratios median {res['in_process_worst_median_ratio']:.2f}, p99 "
            f"{res['in_process_worst_p99_ratio']:.2f} ({'met' if res['in_process_met'] else 'NOT met'})"
        )
    return lines


def _pair(r: dict[str, float] | None) -> str:
    return "-" if not r else f"{r['median_ratio']:.2f} / {r['p99_ratio']:.2f}"
