"""Per-step time of the whole-body controller on the standing humanoid, with the paths it took.

The tasks and contacts of ``humanoid_standing_levels`` (right-palm force 30 N, CoM, posture, both
soles with friction and CoP rows that bind), gravity, compensation; two state sequences: a smooth
path near the stance (closed-loop-like: the binding rows carry over from step to step) and random
states near it (each step a new state). Prints the median and p99 of the per-thread CPU time
(``time.thread_time``: no preemption, but the slowdown of a shared core stays) and the count of
each ``solver_status``. A benchmark, not a test.

    python tools/bench_wholebody.py [STATES]
"""

from __future__ import annotations

import sys
import time

import numpy as np

import wbc
from wbc.sim.contact_plant import contact_initial_state
from wbc.sim.plant import build_robot
from wbc.sim.scenario import load_scenario


def main(n: int = 300) -> None:
    sc = load_scenario("humanoid_standing_levels")
    robot = build_robot(sc)
    q, v = contact_initial_state(robot, sc)
    levels = [
        wbc.ForceTask("right_palm", force=[30.0, 0.0, 0.0]),
        wbc.ComTask(kp=50.0),
        wbc.PostureTask(robot, q, kp=25.0),
    ]
    ctrl = wbc.WholeBodyController(robot, levels, contacts=list(sc.contacts), compensate=True)
    rng = np.random.default_rng(1)
    amp = rng.normal(scale=0.02, size=robot.nq - 7)
    smooth, rand = [], []
    for i in range(n):
        qq = q.copy()
        qq[7:] += amp * np.sin(2 * np.pi * i / n)
        smooth.append(qq)
        qq = q.copy()
        qq[7:] += rng.normal(scale=0.01, size=robot.nq - 7)
        rand.append(qq)
    print(f"whole-body controller, standing humanoid, {n} states each (CPU ms per step)")
    for name, seq in (("smooth", smooth), ("random", rand)):
        ctrl.reset()
        times, paths = [], {}
        for qq in seq:
            t0 = time.thread_time()
            sol = ctrl.solve(qq, v)
            times.append(time.thread_time() - t0)
            paths[sol.solver_status] = paths.get(sol.solver_status, 0) + 1
        ms = np.array(times) * 1e3
        print(f"  {name:7s} median {np.median(ms):6.2f}  p99 {np.percentile(ms, 99):6.2f}  paths {paths}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 300)
