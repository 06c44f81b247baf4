"""The fuzz benchmark (``wbc bench --fuzz``, :mod:`wbc.bench.fuzz`) at tiny sizes: it runs end to end,
its report has every field, the worst inputs replay, the input law reaches the extremes it
promises, and the checks of one call see NaN torques and limit violations. No timing asserts."""

from __future__ import annotations

import json
import types

import numpy as np
import pytest

from wbc.bench import fuzz
from wbc.bench.fuzz import FuzzCase, FuzzInput, build_case, draw_input, fuzz_document, run_fuzz

CASES = [FuzzCase("qp", "two_mass"), FuzzCase("contact_qp", "dual_arm_satellite_braced")]
FIELDS = {
    "case",
    "controller",
    "robot",
    "calls",
    "cpu_ms",
    "wall_ms",
    "over_bound_cpu",
    "over_bound_wall",
    "nan",
    "limit_violations",
    "statuses",
    "paths",
    "errors",
    "worst",
}


@pytest.fixture(scope="module")
def report():
    lines: list[str] = []
    results = run_fuzz(6, seed=3, cases=CASES, log=lines.append, bar=False)
    return lines, fuzz_document(results, {"n": 6}, {})


def test_the_fuzz_reports_every_field_per_case(report):
    lines, doc = report
    assert [line.split(":")[0] for line in lines] == ["[fuzz] qp", "[fuzz] contact_qp"]
    assert [s["case"] for s in doc["results"]] == ["qp:two_mass", "contact_qp:dual_arm_satellite_braced"]
    for s in doc["results"]:
        assert FIELDS <= set(s), FIELDS - set(s)
        assert s["calls"] == 6
        assert sum(s["statuses"].values()) == 6
        assert sum(p["calls"] for p in s["paths"].values()) == 6
        assert set(s["cpu_ms"]) == {"median", "p99", "p99.99", "max"}
        assert s["cpu_ms"]["median"] <= s["cpu_ms"]["max"]
        assert s["nan"] == 0 and s["limit_violations"] == 0
        assert 1 <= len(s["worst"]) <= fuzz.KEEP_WORST
        cpu = [w["cpu_ms"] for w in s["worst"]]
        assert cpu == sorted(cpu, reverse=True) and cpu[0] == pytest.approx(s["cpu_ms"]["max"])
    assert {s["controller"] for s in doc["results"]} == {"QPController", "ContactQPController"}
    text = fuzz.format_fuzz(doc["results"])
    for s in doc["results"]:
        assert s["case"] in text
    assert "worst CPU time over all" in text and "statuses:" in text


def test_the_worst_inputs_replay_exactly(report, tmp_path):
    _, doc = report
    path = tmp_path / "f.json"
    path.write_text(json.dumps(doc))
    worst = doc["results"][0]["worst"][0]
    x = FuzzInput.from_json(json.loads(path.read_text())["results"][0]["worst"][0]["input"])
    assert x.to_json() == worst["input"]  # floats survive JSON bit for bit
    rows = fuzz.replay(path, ["qp:two_mass"])
    assert len(rows) == len(doc["results"][0]["worst"])
    assert {r["case"] for r in rows} == {"qp:two_mass"}
    assert all(r["status"] and r["path"] for r in rows)
    assert "qp:two_mass" in fuzz.format_replay(rows)


def test_a_case_that_cannot_be_built_is_skipped_with_the_reason():
    (res,) = run_fuzz(2, cases=[FuzzCase("qp", "no_such_robot")], log=lambda s: None, bar=False)
    s = res.summary()
    assert "no_such_robot" in s["skipped"] and "calls" not in s
    assert "skipped" in fuzz.format_fuzz([s])
    with pytest.raises(fuzz.InvalidInputError, match="qp:<robot>"):
        fuzz.case_by_name("humanoid")


def test_the_input_law_reaches_the_extremes():
    s = build_case(FuzzCase("qp", "planar_space_robot"))
    rng = np.random.default_rng(0)
    xs = [draw_input(s, rng) for _ in range(3000)]
    mags = np.array([fuzz.norm(x.force) for x in xs])
    assert (mags == 0).sum() > 30
    assert ((mags > 0) & (mags < 1e-300)).sum() > 10  # subnormal
    assert mags.max() > 1e250 and mags[mags > 0].min() < 1e-300
    assert 0.2 < np.mean([x.tau0 is not None for x in xs]) < 0.4
    assert {x.limit_scale for x in xs} == set(fuzz.LIMIT_SCALES)
    assert sum(np.allclose(x.q, s.robot.neutral(), atol=1e-3) for x in xs) > 100  # near the singular pose
    assert all(np.isfinite(x.q).all() and np.isfinite(x.v).all() for x in xs)


def test_one_call_sees_nan_torques_limit_violations_and_errors():
    lo, hi = np.array([-1.0, -2.0]), np.array([1.0, 2.0])
    x = FuzzInput(np.zeros(2), np.zeros(2), np.ones(1), None)

    def ctrl(tau=None, exc=None):
        def solve(*a):
            if exc is not None:
                raise exc
            return types.SimpleNamespace(
                tau=np.array(tau),
                status="solved",
                solver_status="active_set",
                fallback=False,
                polished=True,
                solve_time=0.0,
                iterations=1,
                message="",
            )

        return types.SimpleNamespace(solve=solve, torque_lower=lo, torque_upper=hi)

    assert fuzz.timed_call(ctrl([0.5, -2.0]), x).violation == 0.0
    r = fuzz.timed_call(ctrl([0.5, -2.5]), x)
    assert r.violation == pytest.approx(0.25) and not r.nan
    assert fuzz.timed_call(ctrl([np.nan, 0.0]), x).nan
    r = fuzz.timed_call(ctrl(exc=fuzz.InvalidInputError("bad")), x)
    assert r.path == "raised InvalidInputError" and r.message == "bad"
    r = fuzz.timed_call(ctrl(exc=ZeroDivisionError("boom")), x)
    assert r.status == "crash" and r.path == "CRASH ZeroDivisionError"


def test_wbc_bench_fuzz_end_to_end(tmp_path, monkeypatch, capsys):
    """``wbc bench --fuzz N --fuzz-cases …`` prints the table and writes the JSON report, then
    ``--fuzz-replay`` replays it (in this process: the re-run with one BLAS thread is not needed)."""
    from wbc.bench import app
    from wbc.cli import app as cli
    from wbc.cli import bench as cli_bench

    monkeypatch.setattr(app, "ENV_SET_FIRST", True)
    out = tmp_path / "fuzz.json"
    argv = ["--fuzz", "3", "--fuzz-cases", "qp:two_mass", "--out-dir", str(tmp_path), "--json", str(out)]
    assert app.main(argv) == 0
    text = capsys.readouterr().out
    assert "qp:two_mass" in text and f"JSON: {out}" in text
    doc = json.loads(out.read_text())
    assert doc["config"]["n"] == 3 and doc["results"][0]["calls"] == 3
    assert app.main(["--fuzz-replay", str(out)]) == 0
    assert "Replayed worst inputs" in capsys.readouterr().out
    # the default name is unique: a second run does not replace the first report
    assert app.main(["--fuzz", "2", "--fuzz-cases", "qp:two_mass", "--out-dir", str(tmp_path)]) == 0
    assert app.main(["--fuzz", "2", "--fuzz-cases", "qp:two_mass", "--out-dir", str(tmp_path)]) == 0
    assert len(list(tmp_path.glob("bench-fuzz-*.json"))) == 2
    assert app.main(["--fuzz", "2", "--fuzz-cases", "nonsense"]) == 2
    capsys.readouterr()
    # a report path that cannot be written is refused before the run, not after it
    calls = []
    from wbc.bench import fuzz as fuzz_module

    monkeypatch.setattr(fuzz_module, "run_fuzz", lambda *a, **k: calls.append(a) or [])
    assert app.main(["--fuzz", "2", "--fuzz-cases", "qp:two_mass", "--json", str(tmp_path)]) == 2
    assert not calls and "error:" in capsys.readouterr().err
    # a replay of a file that is not a fuzz report: one line, exit 2
    assert app.main(["--fuzz-replay", str(tmp_path / "absent.json")]) == 2
    (tmp_path / "other.json").write_text('{"results": [{"case": "qp:two_mass"}]}')
    assert app.main(["--fuzz-replay", str(tmp_path / "other.json")]) == 2
    err = capsys.readouterr().err
    assert "cannot read the fuzz report" in err and "malformed fuzz report entry" in err
    assert "Traceback" not in err
    # the sub-command's options survive the namespace round trip of ``wbc bench``
    args = cli.build_parser().parse_args(["bench", "--fuzz", "--quick", "--fuzz-cases", "qp:two_mass"])
    assert cli_bench._argv_from(args)[:2] == ["--quick", "--fuzz"]
    assert "--fuzz-cases" in cli_bench._argv_from(args)
