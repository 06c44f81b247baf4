#!/usr/bin/env python
"""First solve of a new state with binding torque limits: ``QPController`` against direct solvers.

Not a test (nothing is asserted). For each robot it draws random states — q from
``random_configuration``, a desired force of random direction whose magnitude is 1.2 to 4 times
the one at which the ideal torques reach a limit, so that at least one limit binds — and times per
state, in microseconds:

* ``first``       — ``QPController.solve(q, None, F)`` on a state unrelated to the controller's
  previous one (its active-set warm start is from that other state), the dynamics terms included;
* ``first|terms`` — the same on a second controller, with the terms computed before the timer
  (``solve(..., terms=t)``, the lazy terms the QP reads forced): the QP's own cost;
* ``resolve``     — ``solve`` again at the same state (the warm start is this state's active set);
* ``daqp``        — ``daqp.solve`` of the same QP matrices (the controller's Jacobi-scaled ε-QP,
  :func:`wbc.control.qp_problem.scaled_qp`: ½ zᵀ H z + gᵀ z, lb ≤ z ≤ ub), the call alone;
* ``proxsuite``   — a ProxSuite dense box QP of the same matrices, ``init`` + ``solve`` (the
  controller's tolerances);
* ``ideal``       — ``wbc.ideal_torques`` (terms included, cache cleared).

For each: median, p90, p99; ``first|terms`` divided by the direct solvers' times (per state, then
the median and p99 of the ratio; and the ratio of the medians). Also how ``first`` was solved
(``solver_status`` shares) and how many of its answers pass ``Solution.check(1e-6)``.

Robots: ``panda`` (``example-robot-data:panda``, torque limits 5 % of the URDF efforts) and the
shipped ``humanoid`` (free-floating, 0.5 %). Each environment — the default one (no
``OPENBLAS_NUM_THREADS``) and ``OPENBLAS_NUM_THREADS=1`` — runs in its own subprocess.

Usage::

    python tools/bench_first_solve.py [--states 300] [--seed 0] [--robots panda humanoid]
        [--env default one] [--repeat R] [--profile ROBOT]

``--repeat R``: per state, the least time of R solves, each a first solve (the controller's warm
start forgotten, the caches cleared): the cost without the scheduler's preemptions on a loaded
machine. ``--profile ROBOT``: instead of the table, cProfile of the ``first`` solves of that robot
(in the current environment), the top functions by cumulative and internal time.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's wbc, not an installed one

ROBOTS = {"panda": ("example-robot-data:panda", 0.05), "humanoid": ("humanoid", 0.005)}


def setup(name: str, states: int, seed: int):
    """(robot, task, limits, [(q, F)]) of one robot: random states with binding limits."""
    import numpy as np

    import wbc
    from wbc.model.catalog import robot_spec

    key, fraction = ROBOTS[name]
    spec = robot_spec(key)
    robot = wbc.load_robot(key)
    task = wbc.Task(spec.end_effector, spec.task_axes)
    upper = fraction * robot.torque_upper
    lower = fraction * robot.torque_lower
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < states:
        q = robot.random_configuration(rng)
        direction = rng.normal(size=task.dim)
        direction /= np.linalg.norm(direction)
        try:
            tau = wbc.ideal_torques(robot, q, task, direction)
        except wbc.RankDeficientError:
            continue
        ratio = float(np.maximum(tau / upper, tau / lower).max())
        if not ratio > 1e-9:
            continue
        out.append((q, direction * rng.uniform(1.2, 4.0) / ratio))
    robot.state_cache.clear()
    return robot, task, (lower, upper), out


def _direct(pb_args, solver: str):
    """Seconds of one direct solve of the scaled ε-QP, and its answer in torques."""
    import numpy as np

    from wbc.control.qp_backends import BIG, PROXSUITE_DEFAULTS
    from wbc.control.qp_problem import scaled_qp

    sqp = scaled_qp(*pb_args)
    lb = np.where(np.isfinite(sqp.lb), sqp.lb, -BIG)
    ub = np.where(np.isfinite(sqp.ub), sqp.ub, BIG)
    n = lb.size
    if solver == "daqp":
        import daqp

        A = np.zeros((0, n))
        sense = np.zeros(n, dtype=np.int32)
        t0 = time.perf_counter()
        x, _, flag, _ = daqp.solve(sqp.H, sqp.g, A, ub, lb, sense)
        dt = time.perf_counter() - t0
        ok = flag == 1
    else:
        import proxsuite

        t0 = time.perf_counter()
        qp = proxsuite.proxqp.dense.QP(n, 0, 0, True)
        for k, val in PROXSUITE_DEFAULTS.items():
            setattr(qp.settings, k, val)
        qp.init(sqp.H, sqp.g, None, None, None, None, None, lb, ub)
        qp.solve()
        dt = time.perf_counter() - t0
        x = np.array(qp.results.x)
        ok = qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
    return dt, np.asarray(x) * sqp.sd, bool(ok)


def run(names: list[str], states: int, seed: int, repeat: int = 1) -> list[dict]:
    import numpy as np

    import wbc
    from wbc.control.qp import QPController
    from wbc.control.qp_problem import ReducedProblem

    clock = time.perf_counter
    rows = []
    for name in names:
        robot, task, limits, draw = setup(name, states, seed)
        full = QPController(robot, task, torque_limits=limits)
        pre = QPController(robot, task, torque_limits=limits)
        times = {k: [] for k in ("first", "first|terms", "resolve", "daqp", "proxsuite", "ideal")}
        status, ok, direct_ok, rounds = {}, 0, 0, []
        for i, (q, f) in enumerate(draw + draw[:10]):  # 10 warm-up states, then the timed ones
            best = dict.fromkeys(times, np.inf)
            for r in range(repeat):  # a repeat forgets the warm start: a first solve again
                if r:
                    full.reset()
                    pre.reset()
                robot.state_cache.clear()
                t0 = clock()
                sol = full.solve(q, None, f)
                t1 = clock()
                full.solve(q, None, f)
                t2 = clock()
                robot.state_cache.clear()
                t = wbc.compute_terms(robot, q, task)
                t.gram_cholesky, t.inverse_task_inertia  # noqa: B018
                t3 = clock()
                pre.solve(q, None, f, terms=t)
                t4 = clock()
                pb = ReducedProblem(t, full.secondary_weight, full.rcond)
                ideal = pb.ideal(f, None, full.damping)
                args = (pb, f, None, ideal, limits[0], limits[1], False)
                d_daqp, _, ok_d = _direct(args, "daqp")
                d_prox, _, ok_p = _direct(args, "proxsuite")
                robot.state_cache.clear()
                t5 = clock()
                wbc.ideal_torques(robot, q, task, f)
                t6 = clock()
                for key, val in (
                    ("first", t1 - t0),
                    ("resolve", t2 - t1),
                    ("first|terms", t4 - t3),
                    ("daqp", d_daqp),
                    ("proxsuite", d_prox),
                    ("ideal", t6 - t5),
                ):
                    best[key] = min(best[key], val)
            if i < 10:
                continue
            for key, val in best.items():
                times[key].append(val * 1e6)
            status[sol.solver_status] = status.get(sol.solver_status, 0) + 1
            rounds.append(sol.iterations)
            ok += bool(sol.check(1e-6).optimal)
            direct_ok += ok_d and ok_p
        arr = {k: np.array(v) for k, v in times.items()}
        stats = {
            k: [float(np.median(v)), float(np.percentile(v, 90)), float(np.percentile(v, 99))]
            for k, v in arr.items()
        }
        ratios = {}
        for ref in ("daqp", "proxsuite"):
            r = arr["first|terms"] / arr[ref]
            ratios[ref] = [
                float(np.median(r)),
                float(np.percentile(r, 99)),
                float(np.median(arr["first|terms"]) / np.median(arr[ref])),
            ]
        rows.append(
            {
                "robot": name,
                "k": robot.num_actuated,
                "nv": robot.nv,
                "states": len(draw),
                "stats": stats,
                "ratios": ratios,
                "status": status,
                "kkt_ok": ok,
                "rounds": [float(np.median(rounds)), float(np.mean(rounds)), int(max(rounds))],
                "direct_ok": direct_ok,
            }
        )
    return rows


def profile(name: str, states: int, seed: int) -> None:
    import cProfile
    import pstats

    from wbc.control.qp import QPController

    robot, task, limits, draw = setup(name, states, seed)
    ctrl = QPController(robot, task, torque_limits=limits)
    prof = cProfile.Profile()
    prof.enable()
    for q, f in draw:
        robot.state_cache.clear()
        ctrl.solve(q, None, f)
    prof.disable()
    st = pstats.Stats(prof)
    st.sort_stats("cumulative").print_stats(30)
    st.sort_stats("tottime").print_stats(25)


def print_table(env: str, header: str, rows: list[dict]) -> None:
    print(f"## {env}: {header}")
    print(
        f"{'robot':9s} {'k':>3s} {'':12s} {'median':>8s} {'p90':>8s} {'p99':>8s}   "
        "(µs; first|terms ÷ direct: median, p99 of the per-state ratio, ratio of medians)"
    )
    for row in rows:
        for key, (med, p90, p99) in row["stats"].items():
            extra = ""
            if key == "first|terms":
                extra = "   " + "  ".join(
                    f"÷{ref} {a:.2f} / {b:.2f} / {c:.2f}" for ref, (a, b, c) in row["ratios"].items()
                )
            print(f"{row['robot']:9s} {row['k']:3d} {key:12s} {med:8.0f} {p90:8.0f} {p99:8.0f}{extra}")
        shares = ", ".join(f"{k} {v}" for k, v in sorted(row["status"].items()))
        print(
            f"{row['robot']:9s}     first solved by: {shares}; KKT-verified {row['kkt_ok']}/{row['states']}; "
            f"iterations median/mean/max {row['rounds'][0]:.0f}/{row['rounds'][1]:.1f}/{row['rounds'][2]}; "
            f"direct solvers converged {row['direct_ok']}/{row['states']}"
        )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--states", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--robots", nargs="+", default=list(ROBOTS), choices=list(ROBOTS))
    parser.add_argument("--env", nargs="+", default=["default", "one"], choices=["default", "one"])
    parser.add_argument(
        "--repeat", type=int, default=1, help="per state, the least of this many fresh solves"
    )
    parser.add_argument("--profile", choices=list(ROBOTS))
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.profile:
        profile(args.profile, args.states, args.seed)
        return
    if args.child:
        json.dump(run(args.robots, args.states, args.seed, args.repeat), sys.stdout)
        return
    import wbc

    for env_name in args.env:
        env = dict(os.environ)
        env.pop("OPENBLAS_NUM_THREADS", None)
        env.pop("OMP_NUM_THREADS", None)
        if env_name == "one":
            env["OPENBLAS_NUM_THREADS"] = "1"
        cmd = [sys.executable, __file__, "--child", "--states", str(args.states), "--seed", str(args.seed)]
        cmd += ["--repeat", str(args.repeat)]
        load_before = os.getloadavg()[0]
        out = subprocess.run(cmd + ["--robots", *args.robots], env=env, capture_output=True, text=True)
        if out.returncode != 0:
            sys.stderr.write(out.stderr)
            raise SystemExit(out.returncode)
        load_after = os.getloadavg()[0]
        label = "default environment" if env_name == "default" else "OPENBLAS_NUM_THREADS=1"
        header = (
            f"wbc {wbc.__version__}, Python {platform.python_version()}, {os.cpu_count()} CPUs, "
            f"{args.states} states, seed {args.seed}, repeat {args.repeat}, "
            f"load {load_before:.1f} (before) {load_after:.1f} (after)"
        )
        print_table(label, header, json.loads(out.stdout))


if __name__ == "__main__":
    main()
