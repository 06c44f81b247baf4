"""Per-control-step timing: each controller variant alone over the same state sequence, median and
p99 in µs, a pass repeated when the process did not get the CPU (the machine is shared), and the
growth of the cost with nv (log–log fit).
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from wbc.bench.settings import ALL_TERMS, CONTACT_VARIANTS, CONTROLLER_VARIANTS, FLOOR, FLOOR_AJ, PURE
from wbc.bench.states import States, capture_states, random_walk_states

__all__ = ["bench_controllers", "bench_sweep", "fit_exponent"]


# ---------------------------------------------------------------------------------- helpers


def _pct(a: np.ndarray, p: float) -> float:
    return float(np.percentile(a, p)) if a.size else float("nan")


def _stats_us(times_ns: np.ndarray) -> dict[str, float]:
    us = np.asarray(times_ns, dtype=float) / 1e3
    return {
        "median_us": float(np.median(us)),
        "p90_us": _pct(us, 90),
        "p99_us": _pct(us, 99),
        "mean_us": float(us.mean()),
        "max_us": float(us.max()),
        "n": int(us.size),
    }


def fit_exponent(nv: Sequence[float], t: Sequence[float]) -> float:
    """Exponent p of t ≈ c · nv^p by least squares in log–log (NaN with fewer than 2 points)."""
    x, y = np.asarray(nv, dtype=float), np.asarray(t, dtype=float)
    ok = (x > 0) & (y > 0) & np.isfinite(y)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


# ---------------------------------------------------------------------------------- per step


def make_contact_variant(label: str, setup):
    """The contact-aware controller of a row of a scenario with contacts (``qp warm``: the contact
    QP with ``shortcut=False``, ProxSuite at every step)."""
    from wbc.control.contact_controllers import ContactQPControllerAdapter, make_contact_controllers
    from wbc.sim.contact_plant import contact_initial_state

    sc, robot, task = setup.scenario, setup.robot, setup.task
    q0, _ = contact_initial_state(robot, sc, setup.seed)
    kw = {"null_damping": sc.null_damping, "null_stiffness": sc.null_stiffness, "posture": q0}
    if label == "qp warm":
        return ContactQPControllerAdapter(robot, task, sc.contacts, qp_settings={"shortcut": False}, **kw)
    return make_contact_controllers([label], robot, task, sc.contacts, **kw)[label]


def make_variant(label: str, robot, task, null_damping: float):
    """The controller of a table row (see the module doc for ``qp warm`` / ``qp cold``)."""
    from wbc.control.controllers import QPControllerAdapter, make_controller

    if label == "qp warm":
        return QPControllerAdapter(robot, task, null_damping, shortcut=False)
    if label == "qp cold":
        return QPControllerAdapter(robot, task, null_damping, shortcut=False, warm_start=False)
    return make_controller(label, robot, task, null_damping)


def _time_pass(step: Callable, states: States, warmup: int) -> tuple[np.ndarray, list, float]:
    """Per-step ns of ``step(q, v, f)`` over all states, after ``warmup`` untimed steps on the last
    states of the sequence; returns (ns, outputs, CPU share of the pass)."""
    Q, V, F = states.q, states.v, states.force
    n = len(states)
    for i in range(max(0, n - warmup), n):
        step(Q[i], V[i], F[i])
    gc.collect()
    pc = time.perf_counter_ns
    times = np.empty(n, dtype=np.int64)
    outs = [None] * n
    c0, w0 = time.process_time(), time.perf_counter()
    for i in range(n):
        q, v, f = Q[i], V[i], F[i]
        t0 = pc()
        out = step(q, v, f)
        times[i] = pc() - t0
        outs[i] = out
    wall = time.perf_counter() - w0
    share = (time.process_time() - c0) / wall if wall > 0 else float("nan")
    return times, outs, share


MIN_CPU_SHARE = 0.9
"""A timing pass whose CPU time is below this share of its wall time was preempted by other
processes (a shared machine): it is repeated (up to ``PASS_ATTEMPTS`` passes in all) and the pass
with the highest share is kept; the share is reported."""
PASS_ATTEMPTS = 3


def _timed(step: Callable, states: States, warmup: int) -> tuple[np.ndarray, list, float, int]:
    best, passes = None, 0
    while passes < PASS_ATTEMPTS:
        res = _time_pass(step, states, warmup)
        passes += 1
        if best is None or res[2] > best[2]:
            best = res
        if res[2] >= MIN_CPU_SHARE:
            break
    return (*best, passes)


def bench_controllers(
    setup, states: States, warmup: int, variants: Sequence[str] = CONTROLLER_VARIANTS, floors: bool = True
) -> list[dict[str, Any]]:
    """Rows of the per-step table for one robot: every controller variant, then the floors."""
    import pinocchio as pin

    from wbc.dynamics.terms import compute_terms

    robot, task = setup.robot, setup.task
    nd = setup.scenario.null_damping if hasattr(setup, "scenario") else 0.0
    contacts = getattr(getattr(setup, "scenario", None), "contacts", ())
    if contacts and variants is CONTROLLER_VARIANTS:
        variants = CONTACT_VARIANTS
    base = {
        "robot": states.robot_name,
        "scenario": states.scenario,
        "nv": robot.nv,
        "k": robot.num_actuated,
        "m": task.dim,
        "states": len(states),
        "contacts": sum(c.dim for c in contacts),
    }
    rows = []
    from wbc.dynamics.terms import COMPILED

    for label in variants:
        pure = label.endswith(PURE)
        if pure and not COMPILED:
            continue  # the other rows are already the pure-Python path
        base_label = label[: -len(PURE)] if pure else label
        # the robot's terms on the pure-Python path for this pass (restored after it)
        with robot.pure_python(pure):
            try:
                ctrl = (
                    make_contact_variant(base_label, setup)
                    if contacts
                    else make_variant(base_label, robot, task, nd)
                )

                def step(q, v, f, ctrl=ctrl):
                    terms = compute_terms(robot, q, task, v)
                    return ctrl.command(terms, v, f)

                robot.state_cache.clear()
                times, outs, share, attempts = _timed(step, states, warmup)
            finally:
                robot.state_cache.clear()
        bind = np.array([o.limits_hit.size > 0 for o in outs])
        row = {
            **base,
            "controller": label,
            **_stats_us(times),
            "cpu_share": share,
            "passes": attempts,
            "binding_share": float(bind.mean()) if bind.size else 0.0,
            "fallbacks": int(sum(o.fallback for o in outs)),
            "damped": int(sum(o.damped for o in outs)),
        }
        if base_label.startswith("qp"):
            its = np.array([o.iterations for o in outs])
            # steps where the backend (ProxSuite) ran: not settled by the ideal torques
            # ("skipped") or the warm-started active set ("active_set")
            row["backend_share"] = float(
                np.mean([o.solver_status not in ("skipped", "active_set") for o in outs])
            )
            row["active_set_share"] = float(np.mean([o.solver_status == "active_set" for o in outs]))
            row["iterations_median"] = float(np.median(its[its > 0])) if (its > 0).any() else 0.0
            # iterations (active-set linear solves for the shipped qp, ProxSuite's otherwise)
            # against the step time: where the slow steps come from
            hist = np.bincount(np.minimum(its, 10))
            row["iterations_hist"] = hist.tolist()  # steps with 0, 1, ..., ≥ 10 iterations
            slow = times >= np.percentile(times, 99)
            row["iterations_of_slowest_1pct"] = float(np.mean(its[slow])) if slow.any() else 0.0
            row["limits_held_mean"] = float(np.mean([o.limits_hit.size for o in outs]))
        rows.append(row)
    if floors:
        model, data = robot.model, robot.data
        fid = robot.frame_id(task.frame)
        lwa = pin.LOCAL_WORLD_ALIGNED
        crba, jac, nle, allt = (pin.crba, pin.computeFrameJacobian, pin.nonLinearEffects, pin.computeAllTerms)

        def floor_aj(q, v, f):
            crba(model, data, q)
            return jac(model, data, q, fid, lwa)

        def floor(q, v, f):
            crba(model, data, q)
            jac(model, data, q, fid, lwa)
            return nle(model, data, q, v)

        def all_terms(q, v, f):
            return allt(model, data, q, v)

        for label, fn in ((FLOOR_AJ, floor_aj), (FLOOR, floor), (ALL_TERMS, all_terms)):
            times, _, share, attempts = _timed(fn, states, warmup)
            rows.append(
                {**base, "controller": label, **_stats_us(times), "cpu_share": share, "passes": attempts}
            )
    floor_med = next((r["median_us"] for r in rows if r["controller"] == FLOOR), float("nan"))
    for r in rows:
        r["x_floor"] = r["median_us"] / floor_med if floor_med > 0 else float("nan")
    return rows


def bench_sweep(
    joints: Sequence[int],
    n_states: int,
    warmup: int,
    seed: int,
    progress: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """Per-step rows on random free-floating trees of growing size (random-walk states)."""
    from wbc.model.random_robots import random_robot
    from wbc.model.task import Task

    rows = []
    for n in joints:
        robot, _ = random_robot(seed + n, root="free_flyer", n_joints=n, torque_limit=100.0)
        task = Task("ee", "linear")
        states = random_walk_states(robot, task, n_states, seed)
        states.robot_name = f"random_ff_{n}"

        class _Setup:  # what bench_controllers reads
            pass

        s = _Setup()
        s.robot, s.task = robot, task
        rows += bench_controllers(
            s, states, warmup, variants=("generalized_transpose", "ideal", "qp", "qp warm")
        )
        if progress:
            progress(f"sweep nv={robot.nv}")
    return rows


def growth(rows: list[dict[str, Any]], robots: Sequence[str] | None = None) -> dict[str, float]:
    """Fitted exponent of median per-step time against nv, per controller."""
    out = {}
    labels = dict.fromkeys(r["controller"] for r in rows)
    for label in labels:
        pts = [
            (r["nv"], r["median_us"])
            for r in rows
            if r["controller"] == label and (robots is None or r["robot"] in robots)
        ]
        if len(pts) >= 2:
            nv, t = zip(*sorted(pts), strict=True)
            out[label] = fit_exponent(nv, t)
    return out


def profile_loop(
    scenario: str, controller: str, steps: int, reps: int, label: str | None = None
) -> dict[str, Any]:
    """Per-step loop of one controller over closed-loop states, for a profiler to sample."""
    from wbc.dynamics.terms import compute_terms

    setup, st = capture_states(scenario, steps, label=label)
    robot, task = setup.robot, setup.task
    ctrl = make_variant(controller, robot, task, setup.scenario.null_damping)
    t0 = time.perf_counter()
    step_loop(compute_terms, robot, task, ctrl, st, reps)
    wall = time.perf_counter() - t0
    return {"us_per_step": wall / (reps * len(st)) * 1e6}


def step_loop(compute_terms, robot, task, ctrl, st: States, reps: int) -> None:
    """``reps`` passes of terms + command over the states (the frame a profile is rooted at)."""
    Q, V, F = st.q, st.v, st.force
    for _ in range(reps):
        for i in range(len(st)):
            v = V[i]
            ctrl.command(compute_terms(robot, Q[i], task, v), v, F[i])
