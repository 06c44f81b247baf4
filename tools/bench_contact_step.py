"""Per-step time of the standing humanoid's contact controllers, compiled core against pure Python,
interleaved on the same states (A/B per state), with the Pinocchio floor timed in the same loop.

Prints median / p99 of the per-thread CPU time (``time.thread_time_ns``: no preemption, but the
slowdown of a shared core stays) and of the wall time, and the ratio to the floor (crba +
computeFrameJacobian + nonLinearEffects), for: ``contact_ideal_torques`` (terms + mapping, no Γ₀),
``ContactQPController.solve`` (nothing binds: the contact ideal), and the ``wbc bench`` step of the
``ideal`` and ``qp`` contact controllers (``compute_terms`` + ``command``, with the posture torques).
On a loaded machine compare the ratios, not the absolute times.

    OPENBLAS_NUM_THREADS=1 python tools/bench_contact_step.py [STATES]
"""

from __future__ import annotations

import sys
import time

import numpy as np
import pinocchio as pin

import wbc
from wbc.bench.states import capture_states
from wbc.bench.timing import make_contact_variant


def main(n: int = 500) -> None:
    setup, states = capture_states("humanoid_standing_push", n, 0, label="humanoid+contacts")
    robot, task, sc = setup.robot, setup.task, setup.scenario
    contacts = list(sc.contacts)
    qp = wbc.ContactQPController(robot, task, contacts)
    ideal_step, qp_step = make_contact_variant("ideal", setup), make_contact_variant("qp", setup)
    model, data = robot.model, robot.data
    fid = model.getFrameId(task.frame)

    def floor(q, v, f):
        pin.crba(model, data, q)
        pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        pin.nonLinearEffects(model, data, q, v)

    def command(ctrl):
        def step(q, v, f):
            return ctrl.command(wbc.compute_terms(robot, q, task, v), v, f)

        return step

    fns = {
        "contact_ideal_torques": lambda q, v, f: wbc.contact_ideal_torques(robot, q, task, contacts, f, v=v),
        "ContactQPController.solve": lambda q, v, f: qp.solve(q, v, f),
        "ideal step (bench)": command(ideal_step),
        "qp step (bench)": command(qp_step),
    }
    rows = {(name, mode): ([], []) for name in fns for mode in ("compiled", "pure")}
    rows[("pinocchio floor", "-")] = ([], [])
    fns["pinocchio floor"] = floor
    for rep in range(2):  # the first pass warms up
        for q, v, f in zip(states.q, states.v, states.force, strict=True):
            for (name, mode), (wall, cpu) in rows.items():
                robot.state_cache.clear()
                with robot.pure_python(mode == "pure"):
                    c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
                    fns[name](q, v, f)
                    t1, c1 = time.perf_counter_ns(), time.thread_time_ns()
                if rep:
                    wall.append(t1 - t0)
                    cpu.append(c1 - c0)
    fl = np.median(rows[("pinocchio floor", "-")][1]) / 1e3
    print(f"{len(states)} states; load average {open('/proc/loadavg').read().split()[:3]}")
    for (name, mode), (wall, cpu) in rows.items():
        w, c = np.array(wall) / 1e3, np.array(cpu) / 1e3
        print(
            f"{name:26s} {mode:8s} cpu median {np.median(c):6.1f} p99 {np.percentile(c, 99):6.1f} "
            f"x floor {np.median(c) / fl:5.2f} | wall median {np.median(w):6.1f} "
            f"p99 {np.percentile(w, 99):8.1f} µs"
        )


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 500)
