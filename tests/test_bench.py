"""Smoke test of the benchmark machinery (wbc.bench) at minimal sizes: it runs, no timing asserts."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest

from wbc.bench import peer_placo
from wbc.bench.app import add_arguments, config_from_args, write_json
from wbc.bench.peer_placo import bench_placo
from wbc.bench.pipeline import run_pipeline, run_replay, summarize_pipeline
from wbc.bench.profiles import collapse_profile
from wbc.bench.report import Report, evaluate_targets, format_report
from wbc.bench.settings import ALL_TERMS, CONTROLLER_VARIANTS, FLOOR, FLOOR_AJ, PURE
from wbc.bench.states import capture_states
from wbc.bench.timing import bench_controllers, bench_sweep, fit_exponent, growth


@pytest.mark.slow
def test_capture_and_per_step_rows():
    setup, states = capture_states("two_mass_force", 12)
    assert len(states) == 12 and states.q.shape == (12, setup.robot.nq)
    assert np.isfinite(states.force).all()
    # states change along the run (not one state repeated)
    assert len({s.tobytes() for s in states.q}) == 12
    rows = bench_controllers(setup, states, warmup=2)
    labels = [r["controller"] for r in rows]
    from wbc.dynamics.terms import COMPILED

    # the pure-Python baseline rows exist when there is a compiled core to compare against
    variants = [v for v in CONTROLLER_VARIANTS if COMPILED or not v.endswith(PURE)]
    for name in (*variants, FLOOR, FLOOR_AJ, ALL_TERMS):
        assert name in labels
    assert COMPILED or not any(label.endswith(PURE) for label in labels)
    assert setup.robot._dof_tree is not None or not COMPILED  # restored after the pure rows
    for r in rows:
        assert r["n"] == 12 and r["median_us"] > 0 and r["p99_us"] >= r["median_us"] * 0.999
    assert next(r for r in rows if r["controller"] == FLOOR)["x_floor"] == 1.0


@pytest.mark.slow
def test_sweep_growth_and_fit():
    rows = bench_sweep((3, 5), n_states=6, warmup=1, seed=0)
    assert {r["nv"] for r in rows} == {9, 11}
    g = growth(rows)
    assert "ideal" in g and math.isfinite(g["ideal"])
    assert abs(fit_exponent([1, 2, 4], [3, 24, 192]) - 3.0) < 1e-9


@pytest.mark.slow
def test_pipeline_replay_summary_and_report(tmp_path):
    runs = [run_pipeline(d, tmp_path / f"p{d}.mcap") for d in (0.01, 0.02)]
    for r in runs:
        assert r["steps"] == round(r["duration_s"] / 1e-3) and r["mcap_bytes"] > 0
        assert r["samples"]
    summary = summarize_pipeline(runs)
    assert "us_per_step_ratio_long_vs_short" in summary
    rr = run_replay(tmp_path / "p0.02.mcap", tmp_path / "p.rrd")
    assert rr["wall_s"] > 0 and (tmp_path / "p.rrd").exists()

    setup, states = capture_states("humanoid_free_floating", 4)
    rep = Report(
        config={"steps": 4, "robots": ["humanoid"], "sweep_states": 0},
        machine={
            "date": "now",
            "cpu": "cpu",
            "cpus": 2,
            "load_start": [0.0],
            "load_end": [0.0],
            "openblas_num_threads": "1",
            "versions": {"wbc": "x"},
        },
    )
    rep.per_step = bench_controllers(setup, states, warmup=1)
    rep.pipeline, rep.pipeline_summary, rep.replay = runs, summary, rr
    rep.placo = {"skipped": "not in the smoke test"}
    rep.growth["robots"] = growth(rep.per_step)
    rep.targets = evaluate_targets(rep)
    names = [t["target"] for t in rep.targets]
    assert any("ideal median" in n for n in names) and any("placo" in n for n in names)
    text = format_report(rep)
    assert "humanoid" in text and "Targets" in text and "placo: skipped" in text
    path = write_json(rep, tmp_path / "b.json")
    assert json.loads(path.read_text())["per_step"]


def test_placo_skips_with_a_reason(tmp_path, monkeypatch):
    monkeypatch.setattr(peer_placo, "placo_python", lambda venv, log=None: (None, "no registry here"))
    res = bench_placo({}, tmp_path / "venv", tmp_path / "work", warmup=1)
    assert res == {"skipped": "no registry here"}


def test_cli_registration_and_options():
    from wbc.cli import app as cli
    from wbc.cli import bench as cli_bench  # noqa: F401  (registers the sub-command)

    parser = cli.build_parser()
    args = parser.parse_args(
        ["bench", "--quick", "--no-placo", "--robots", "two_mass", "--pipeline-durations", "0.5", "1"]
    )
    assert args.func is cli_bench._cmd_bench
    cfg = config_from_args(args)
    assert cfg.quick and not cfg.placo and cfg.robots == ("two_mass",)
    assert cfg.pipeline_durations == (0.5, 1.0)
    argv = cli_bench._argv_from(args)
    again = argparse.ArgumentParser()
    add_arguments(again)
    assert config_from_args(again.parse_args(argv)) == cfg


def test_collapse_profile_of_py_spy_raw_output():
    raw = "\n".join(
        [
            "_run_module_as_main (<frozen runpy>:198);<module> (wbc/bench.py:1);"
            "_step_loop (wbc/bench.py:9);Controller.command (wbc/controllers.py:80) 3",
            "_run_module_as_main (<frozen runpy>:198);<module> (wbc/bench.py:1);"
            "_step_loop (wbc/bench.py:9);compute_terms (wbc/terms.py:5) 1",
            "compute_terms (wbc/terms.py:5) 7",  # torn stack: dropped
        ]
    )
    prof = collapse_profile(raw, "_step_loop", us_per_step=100.0)
    assert prof["samples"] == 4
    incl = {name: us for name, _, us in prof["inclusive"]}
    assert incl["bench.py:_step_loop"] == 100.0
    assert incl["controllers.py:Controller.command"] == 75.0
    assert dict((n, u) for n, _, u in prof["self"])["terms.py:compute_terms"] == 25.0


def test_standing_peers_skip_with_a_reason_and_report_ratios(tmp_path, monkeypatch):
    """The standing peers (placo, TSID): a peer whose venv cannot be had is skipped with the reason;
    the report prints each measured peer with wbc's ratios from the same run."""
    from wbc.bench import peer_standing
    from wbc.bench.report import standing_peer_lines

    monkeypatch.setattr(peer_standing, "peer_python", lambda *a, **k: (None, "no registry here"))
    setup, states = capture_states("humanoid_standing_push", 3)
    res = peer_standing.bench_standing_peers(setup, states, tmp_path, warmup=1)
    assert res == {"placo": {"skipped": "no registry here"}, "tsid": {"skipped": "no registry here"}}
    meta = peer_standing.standing_meta(setup, 1)
    assert [c["frame"] for c in meta["contacts"]] == ["left_sole", "right_sole"]
    assert meta["frame"] == "right_palm" and len(meta["torque_limits"]) == setup.robot.num_actuated
    rep = Report(config={"robots": ["humanoid+contacts"]}, machine={})
    rep.per_step = [
        {"robot": "humanoid+contacts", "controller": "ideal", "median_us": 50.0, "p99_us": 100.0},
        {"robot": "humanoid+contacts", "controller": "qp", "median_us": 60.0, "p99_us": 120.0},
    ]
    step = {"median_us": 200.0, "p99_us": 400.0}
    rep.standing_peers = {
        "tsid": {"step": step, "solve_only": step, "success_share": 1.0, "versions": {"tsid": "1.7.1"}},
        "placo": {"skipped": "no registry here"},
    }
    text = "\n".join(standing_peer_lines(rep))
    assert "wbc ideal/tsid 0.25 (p99 0.25)" in text and "wbc qp/tsid 0.30 (p99 0.30)" in text
    assert "placo: skipped — no registry here" in text


@pytest.mark.slow
def test_default_environment_rows_come_from_children_with_each_environment():
    """The default-environment child really has the BLAS thread count NumPy picks (one per core,
    not the benchmark's 1), the other child has 1; the rows pair up and the report prints them."""
    import os

    from wbc.bench.default_env import bench_default_env

    res = bench_default_env(["two_mass"], steps=20, warmup=2, seed=0, log=lambda s: None)
    assert set(res["blas_threads_one"]) == {1}
    if (os.cpu_count() or 1) > 1:
        assert min(res["blas_threads_default"]) > 1, res["blas_threads_default"]
    assert {r["controller"] for r in res["rows"]} == {"generalized_transpose", "ideal", "qp"}
    for r in res["rows"]:
        assert r["default_median_us"] > 0 and r["one_median_us"] > 0
        assert math.isclose(r["median_ratio"], r["default_median_us"] / r["one_median_us"])
        assert r["default_worker_ticks"] >= 0
    rep = Report(config={"steps": 20, "robots": ["two_mass"]}, machine={}, default_env=res)
    from wbc.bench.default_env import format_default_env
    from wbc.bench.report import _table

    text = "\n".join(format_default_env(rep.default_env, _table))
    assert "default environment vs OPENBLAS_NUM_THREADS=1" in text and "worst ratios" in text
    assert "A/A control" in text
    for r in res["rows"]:
        assert r["control_median_ratio"] >= 1 and r["control_p99_ratio"] >= 1
        inproc = r["in_process"]  # the default child's own comparison, BLAS set to 1 at run time
        assert inproc["as_is_median_us"] > 0 and inproc["one_median_us"] > 0
        assert math.isclose(inproc["median_ratio"], inproc["as_is_median_us"] / inproc["one_median_us"])
    assert "in-process" in text


def test_each_statistic_is_the_best_of_its_runs_and_the_control_is_a_spread():
    from wbc.bench.default_env import _best, _spread

    key = ("r", "c")
    runs = [
        {key: {"median_us": 10.0, "p99_us": 50.0, "worker_ticks": 0, "nv": 2}},
        {key: {"median_us": 12.0, "p99_us": 20.0, "worker_ticks": 3, "nv": 2}},
        {key: {"median_us": 11.0, "p99_us": 90.0, "worker_ticks": 0, "nv": 2}},
    ]
    best = _best(runs)[key]
    assert best["median_us"] == 10.0 and best["p99_us"] == 20.0  # from different runs
    assert best["worker_ticks"] == 3  # any run's BLAS worker time is reported
    assert runs[0][key]["p99_us"] == 50.0  # the runs are not modified
    assert _spread({"p99_us": 20.0}, {"p99_us": 30.0}, "p99_us") == 1.5
    assert _spread({"p99_us": 30.0}, {"p99_us": 20.0}, "p99_us") == 1.5
    assert math.isnan(_spread(None, {"p99_us": 1.0}, "p99_us"))
