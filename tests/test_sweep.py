"""Sweep files: parsing, expansion into runs, run identity (hash), one run on the calling process,
part files and the combined table. The runs on Dask are in test_sweep_dask.py."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from wbc.exceptions import ScenarioError, UnknownScenarioError
from wbc.sim.run import prepare, simulate
from wbc.sim.scenario import parse_scenario
from wbc.studies.sweep import (
    PARTS,
    combine,
    list_sweeps,
    load_sweep,
    parse_sweep,
    read_parts,
    run_one,
    write_part,
)

SWEEP = """
scenario = "space_arm_reach"
controllers = ["generalized_transpose", "ideal"]
[set]
duration = 0.05
[vary]
"gains.kp" = [200.0, 400.0]
"model_error.mass_scale" = [1.0, 1.5, 2.0]
"""


def test_the_grid_is_the_product_crossed_with_the_controllers():
    sweep = parse_sweep(SWEEP)
    runs = sweep.runs()
    assert len(runs) == 2 * 3 * 2
    assert sweep.parameters == ["gains.kp", "model_error.mass_scale"]
    combos = {(r.params["gains.kp"], r.params["model_error.mass_scale"], r.controller) for r in runs}
    assert len(combos) == 12
    assert len({r.hash for r in runs}) == 12
    # each run's scenario really has its values, its driver alone, and the fixed duration
    for r in runs:
        sc = parse_scenario(r.toml, "x.toml")
        assert sc.kp == r.params["gains.kp"]
        assert sc.model_error.mass_scale == r.params["model_error.mass_scale"]
        assert sc.controllers == (r.controller,) and sc.driver == r.controller
        assert sc.duration == 0.05
        assert sc.kd == 150.0  # the base scenario's other keys are kept


def test_the_hash_is_stable_and_depends_on_the_scenario_driver_and_seed():
    a = parse_sweep(SWEEP).runs()
    b = parse_sweep(
        SWEEP.replace('"gains.kp" = [200.0, 400.0]\n', "") + '"gains.kp" = [200.0, 400.0]\n'
    ).runs()
    # another order of the keys in the file: the same runs
    assert {r.hash for r in a} == {r.hash for r in b}
    c = parse_sweep(SWEEP.replace("duration = 0.05", "duration = 0.06")).runs()
    assert not {r.hash for r in a} & {r.hash for r in c}
    d = parse_sweep(SWEEP.replace("[set]", "seed = 3\n[set]")).runs()
    assert not {r.hash for r in a} & {r.hash for r in d}
    assert all(r.seed == 3 for r in d)


def test_random_draws_are_seeded_zipped_and_crossed_with_the_grid():
    text = (
        SWEEP
        + """
[random]
"model_error.inertia_noise" = { uniform = [0.0, 0.2], n = 4, seed = 1 }
"model_error.seed" = { integers = [0, 1000], n = 4, seed = 2 }
"""
    )
    sweep = parse_sweep(text)
    runs = sweep.runs()
    assert len(runs) == 2 * 3 * 4 * 2
    noise = np.random.default_rng(1).uniform(0.0, 0.2, 4)
    seeds = np.random.default_rng(2).integers(0, 1000, 4)
    for r in runs:
        assert r.params["model_error.inertia_noise"] == noise[r.draw]
        assert r.params["model_error.seed"] == seeds[r.draw]
    assert [r.hash for r in runs] == [r.hash for r in parse_sweep(text).runs()]


@pytest.mark.parametrize(
    "edit, key",
    [
        ('"gains.kp" = [200.0, 400.0]', '"gains.kpp" = [1.0]'),
        ('"gains.kp" = [200.0, 400.0]', '"gainz.kp" = [1.0]'),
        ('"gains.kp" = [200.0, 400.0]', '"gains.kp" = []'),
        ('"gains.kp" = [200.0, 400.0]', '"controllers" = [["qp"]]'),
        ('controllers = ["generalized_transpose", "ideal"]', 'controllers = ["transpose"]'),
        ("[set]", "colour = 1\n[set]"),
        ("[set]", '[random]\n"gains.kd" = { uniform = [1.0], n = 2 }\n[set]'),
        ("[set]", '[random]\n"gains.kd" = { uniform = [2.0, 1.0], n = 2 }\n[set]'),
        ("[set]", '[random]\n"gains.kd" = { beta = [2.0, 1.0], n = 2 }\n[set]'),
        ("[set]", '[random]\n"gains.kd" = { uniform = [0.0, 1.0], n = 0 }\n[set]'),
        ('"gains.kp" = [200.0, 400.0]', '"seed" = [-1, 2]'),
        ("[set]", "[random]\nseed = { choice = [1, 2.5], n = 2 }\n[set]"),
        ("[set]", "[random]\nseed = { integers = [-5, 2], n = 2 }\n[set]"),
        ("[set]", "[random]\nseed = { uniform = [0.0, 9.0], n = 2 }\n[set]"),
    ],
)
def test_bad_sweep_files_are_refused_with_the_key_and_line(edit, key):
    text = SWEEP.replace(edit, key)
    assert text != SWEEP
    with pytest.raises(ScenarioError) as info:
        parse_sweep(text, "s.toml")
    assert str(info.value).startswith("s.toml:")
    name = info.value.key.split(".")[-1]
    assert name in text.splitlines()[info.value.line - 1]


def test_an_unknown_base_scenario_lists_the_shipped_ones():
    with pytest.raises(UnknownScenarioError, match="space_arm_reach"):
        parse_sweep('scenario = "nope"\n')


def test_one_run_gives_the_metrics_of_the_same_run_done_directly():
    spec = parse_sweep(SWEEP).runs()[3]
    row = run_one(spec)
    assert row["status"] == "ok" and row["error"] == ""
    direct = simulate(prepare(parse_scenario(spec.toml, "x.toml")), spec.controller)
    assert row["steps"] == direct.steps == 50
    assert row["rms_error"] == direct.rms_error
    assert row["force_ratio_mean"] == direct.force_ratio_mean


def test_a_run_that_raises_is_a_row_with_its_error():
    sweep = parse_sweep(SWEEP.replace("[1.0, 1.5, 2.0]", "[1.0, -1.0]"))
    bad = [r for r in sweep.runs() if r.params["model_error.mass_scale"] < 0]
    row = run_one(bad[0])
    assert row["status"] == "error"
    assert row["error"].startswith("ScenarioError:") and "model_error.mass_scale" in row["error"]
    assert "steps" not in row


def test_parts_and_the_combined_table(tmp_path: Path):
    sweep = parse_sweep(SWEEP.replace("[1.0, 1.5, 2.0]", "[1.0, -1.0]"))
    runs = sweep.runs()[:4]
    for spec in runs:
        write_part(tmp_path, run_one(spec))
    (tmp_path / PARTS / ".junk.parquet.1.tmp").write_bytes(b"half")  # as a killed writer leaves
    (tmp_path / PARTS / "0123456789abcdef.parquet").write_bytes(b"PAR1 torn")
    path, rows = combine(tmp_path, runs, sweep.parameters)
    assert len(rows) == 4
    table = pq.read_table(path).to_pylist()
    assert [r["run"] for r in table] == [r.hash for r in runs]
    assert [r["gains.kp"] for r in table] == [r.params["gains.kp"] for r in runs]
    ok = [r for r in table if r["status"] == "ok"]
    bad = [r for r in table if r["status"] == "error"]
    assert len(ok) == 2 and len(bad) == 2
    assert all(r["rms_error"] is None and r["error"] for r in bad)
    assert all(math.isfinite(r["rms_error"]) for r in ok)
    # the damaged part and the temporary file are gone: their runs would run again
    assert sorted(p.name for p in (tmp_path / PARTS).iterdir()) == sorted(f"{r.hash}.parquet" for r in runs)
    assert set(read_parts(tmp_path)) == {r.hash for r in runs}


def test_the_shipped_sweeps_parse():
    names = list_sweeps()
    assert len(names) >= 2
    for name in names:
        sweep = load_sweep(name)
        assert sweep.runs()


def test_a_robot_file_by_path_is_resolved_and_its_content_is_part_of_the_identity(tmp_path: Path):
    from wbc.data import data_dir

    urdf = tmp_path / "arm.urdf"
    urdf.write_text((data_dir("robots") / "space_arm.urdf").read_text())
    (tmp_path / "base.toml").write_text(
        'robot = "arm.urdf"\nfree_flyer = true\nduration = 0.02\n[task]\nframe = "ee"\n'
    )
    text = 'scenario = "base.toml"\ncontrollers = ["ideal"]\n[vary]\n"gains.kp" = [100.0, 200.0]\n'
    (tmp_path / "s.toml").write_text(text)
    runs = load_sweep(tmp_path / "s.toml").runs()
    assert all(parse_scenario(r.toml, "elsewhere/x.toml").robot == str(urdf.resolve()) for r in runs)
    row = run_one(runs[0])  # runs from any folder: the robot path is absolute
    assert row["status"] == "ok", row["error"]
    urdf.write_text(urdf.read_text() + "\n<!-- edited -->\n")
    edited = load_sweep(tmp_path / "s.toml").runs()
    assert not {r.hash for r in runs} & {r.hash for r in edited}


def test_a_typo_in_a_varied_key_names_the_sweep_line_and_the_valid_keys():
    text = SWEEP.replace('"gains.kp" = [200.0, 400.0]', '"gains.kpp" = [200.0]')
    with pytest.raises(ScenarioError) as info:
        parse_sweep(text, "s.toml")
    message = str(info.value)
    line = text.splitlines().index('"gains.kpp" = [200.0]') + 1
    assert message.startswith(f"s.toml:{line}: gains.kpp")
    assert "valid keys of [gains]: kd, kp" in message
    assert "space_arm_reach.toml" not in message


def test_a_grown_grid_reuses_the_finished_runs_at_their_new_points(tmp_path: Path):
    small = parse_sweep(SWEEP.replace("[1.0, 1.5, 2.0]", "[1.5]"))
    for spec in small.runs():
        write_part(tmp_path, run_one(spec))
    grown = parse_sweep(SWEEP.replace("[1.0, 1.5, 2.0]", "[1.0, 1.5]"))
    runs = grown.runs()
    _, rows = combine(tmp_path, runs, grown.parameters)
    assert len(rows) == 4  # the runs at mass scale 1.5, found by their hash
    by_hash = {r.hash: r for r in runs}
    for row in rows:
        assert row["params"] == by_hash[row["run"]].params
        assert row["point"] == by_hash[row["run"]].point
        assert row["params"]["model_error.mass_scale"] == 1.5


def test_a_recorded_run_is_a_complete_mcap_with_its_sweep_values(tmp_path: Path):
    from mcap.reader import make_reader

    sweep = parse_sweep(SWEEP.replace("[1.0, 1.5, 2.0]", "[1.5]"))
    spec = sweep.runs()[0]
    row = run_one(spec, str(tmp_path))
    assert row["status"] == "ok", row["error"]
    path = Path(row["recording"])
    assert path == tmp_path / f"{spec.hash}.mcap" and not list(tmp_path.glob("*.tmp"))
    assert not list(tmp_path.glob("*.partial"))
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        summary = reader.get_summary()
    assert meta["sweep"]["run"] == spec.hash
    assert meta["model_error"]["mass_scale"] == "1.5"
    assert meta["parameters"]["drivers"] == spec.controller
    steps = sum(summary.statistics.channel_message_counts[c] for c, ch in summary.channels.items()
                if ch.topic.endswith("joint_states"))  # fmt: skip
    assert steps == row["steps"] == 50


WHOLEBODY_SWEEP = """
scenario = "fixed_arm_gravity_limits"
[set]
duration = 0.02
[vary]
"gains.kp" = [200.0, 400.0]
"""

FINITE = ("final_error", "rms_error", "force_ratio_mean", "force_ratio_min", "force_ratio_max",
          "angle_mean_deg", "angle_max_deg", "wall_time")  # fmt: skip


def test_a_sweep_runs_the_wholebody_controller_with_finite_metrics(tmp_path: Path):
    """The whole-body controller drives its own runs, as the others do: a scenario written for it
    (its default controllers, ``[[tasks]]``, ``[wholebody]``, ``joint_limits``) gives finite
    metrics rows for both drivers; the other drivers' runs leave out the keys only it reads."""
    sweep = parse_sweep(WHOLEBODY_SWEEP)
    assert sweep.controllers == ("ideal", "wholebody")  # the scenario's own
    runs = sweep.runs()
    assert [r.controller for r in runs] == ["ideal", "wholebody"] * 2
    for spec in runs:
        scenario = parse_scenario(spec.toml, "x.toml")
        assert scenario.controllers == (spec.controller,) and scenario.driver == spec.controller
        assert bool(scenario.wholebody.tasks) == (spec.controller == "wholebody")
        assert scenario.wholebody.joint_limits == (spec.controller == "wholebody")
        write_part(tmp_path, run_one(spec))
    _, rows = combine(tmp_path, runs, sweep.parameters)
    table = pq.read_table(tmp_path / "results.parquet").to_pylist()
    assert len(rows) == len(table) == 4
    for row in table:
        assert row["status"] == "ok", row["error"]
        assert row["steps"] == 20
        for name in FINITE:
            assert math.isfinite(row[name]), (row["controller"], name, row[name])
    wholebody = next(r for r in runs if r.controller == "wholebody")
    direct = simulate(prepare(parse_scenario(wholebody.toml, "x.toml")), "wholebody")
    row = next(r for r in table if r["run"] == wholebody.hash)
    assert row["rms_error"] == direct.rms_error and row["limit_hit_steps"] == direct.limit_hit_steps


def test_wholebody_runs_on_a_scenario_that_does_not_list_it():
    sweep = parse_sweep(SWEEP.replace('["generalized_transpose", "ideal"]', '["wholebody", "qp"]'))
    spec = next(r for r in sweep.runs() if r.controller == "wholebody")
    row = run_one(spec)
    assert row["status"] == "ok", row["error"]
    assert all(math.isfinite(row[name]) for name in FINITE)


def test_a_controller_the_scenario_cannot_run_is_refused_with_the_line():
    text = 'scenario = "humanoid_standing_push"\ncontrollers = ["ideal", "generalized_transpose"]\n'
    with pytest.raises(ScenarioError) as info:
        parse_sweep(text, "s.toml")
    assert info.value.key == "controllers" and info.value.line == 2
    assert "'generalized_transpose' cannot run scenario 'humanoid_standing_push'" in str(info.value)
    assert "not defined" in str(info.value)
    assert parse_sweep(text.replace(', "generalized_transpose"', ', "wholebody"')).runs()


def test_a_run_retried_after_a_kill_records_beside_what_the_killed_one_left(tmp_path: Path):
    """A killed run leaves <hash>.mcap.partial (and an older version a <hash>.mcap.tmp): the retry
    records <hash>.mcap all the same, and keeps the killed run's data."""
    from wbc.util.outputs import partial_path

    sweep = parse_sweep(SWEEP.replace("[1.0, 1.5, 2.0]", "[1.5]"))
    spec = sweep.runs()[0]
    final = tmp_path / f"{spec.hash}.mcap"
    partial_path(final).write_bytes(b"left by a killed run")
    final.with_suffix(".mcap.tmp").write_bytes(b"left by an older version")
    row = run_one(spec, str(tmp_path))
    assert row["status"] == "ok", row["error"]
    assert Path(row["recording"]) == final and final.stat().st_size > 1000
    assert partial_path(final).read_bytes() == b"left by a killed run"
