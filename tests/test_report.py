"""``wbc report``: Markdown + CSV + PNG plots from a (synthetic) recording."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from test_replay import CONTROLLERS, JOINTS, write_synthetic_recording

from wbc.exceptions import InvalidRecordingError, RecordingError


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    from wbc.viz.report import write_report

    d = tmp_path_factory.mktemp("report")
    log = write_synthetic_recording(d / "synthetic.mcap", steps=400)
    return write_report(log, d / "out")


def _pixels(path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"), dtype=np.int16)


def _fraction_near(img: np.ndarray, rgb, tol: int = 25) -> float:
    return float(np.mean(np.abs(img - np.asarray(rgb)).max(axis=2) <= tol))


@pytest.mark.slow
def test_folder_layout(report):
    from wbc.viz.report import IMAGES

    d = report.directory
    assert report.markdown == d / "report.md" and report.csv == d / "metrics.csv"
    assert set(report.images) == set(IMAGES)
    names = sorted(p.name for p in d.iterdir())
    assert names == sorted(["report.md", "metrics.csv", *(f"{k}.png" for k in IMAGES)])


@pytest.mark.slow
def test_pngs_show_the_data(report):
    from wbc.viz.series import CONTROLLER_COLORS

    for name, path in report.images.items():
        img = _pixels(path)
        assert img.shape[0] > 200 and img.shape[1] > 400, name
        # not blank: a white page with nothing drawn has (almost) no variance
        assert img.std() > 15, (name, img.std())
        assert np.mean(img.sum(axis=2) < 600) > 0.005, name  # some non-white ink
    # every controller's line is drawn in its colour
    for name in ("force_ratio", "force_angle", "solve_time", "torques", "tracking_error", "momentum"):
        img = _pixels(report.images[name])
        for c, rgb in CONTROLLER_COLORS.items():
            if name == "force_angle" and c != "generalized_transpose":
                continue  # ideal / qp lie on the axis at 0 deg (still drawn, but thin there)
            assert _fraction_near(img, rgb) > 2e-4, (name, c)


def test_markdown_has_the_metrics_table(report):
    text = report.markdown.read_text(encoding="utf-8")
    assert text.startswith("# Report: synthetic")
    assert "| controller | run | steps | final err (m)" in text
    rows = [ln for ln in text.splitlines() if ln.startswith("| ") and ln.split(" | ")[0][2:] in CONTROLLERS]
    assert [r.split(" | ")[0][2:] for r in rows] == CONTROLLERS
    for key, path in report.images.items():
        assert f"![{key}]({path.name})" in text


def test_metrics_values(report):
    m = {r["controller"]: r for r in report.metrics}
    assert m["ideal"]["force_ratio_mean"] == pytest.approx(1.0)
    assert m["qp"]["force_ratio_min"] == pytest.approx(1.0)
    assert m["generalized_transpose"]["force_ratio_mean"] == pytest.approx(0.8)
    assert m["generalized_transpose"]["angle_max_deg"] > 5.0
    assert m["ideal"]["angle_max_deg"] < 1e-6
    assert m["qp"]["iterations_max"] == 7 and m["ideal"]["iterations_max"] == 0
    assert m["qp"]["solve_median_us"] == pytest.approx(200, rel=0.15)
    assert all(r["steps"] == 400 for r in report.metrics)
    assert all(r["final_error_m"] > 0 for r in report.metrics)
    with open(report.csv, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["controller"] for r in rows] == CONTROLLERS
    assert float(rows[1]["force_ratio_mean"]) == pytest.approx(1.0)
    assert rows[0]["settling_time_s"] == ""  # NaN -> empty cell


def test_joint_labels_are_the_actuated_joints(report):
    from wbc.logs.reader import read_recording
    from wbc.viz.series import extract_series

    rec = read_recording(report.directory.parent / "synthetic.mcap")
    assert extract_series(rec).joint_labels == JOINTS


@pytest.mark.slow
def test_default_folder_and_single_run(tmp_path):
    from wbc.viz.report import write_report

    log = write_synthetic_recording(tmp_path / "one.mcap", steps=30, runs=["ideal"])
    res = write_report(log)
    assert res.directory == tmp_path / "one-report" and res.markdown.is_file()
    m = {r["controller"]: r for r in res.metrics}
    assert m["ideal"]["run"] == "ideal"
    assert m["qp"]["run"] == "ideal (not driving)" and np.isnan(m["qp"]["final_error_m"])
    assert "| qp | ideal (not driving) | 30 | - |" in res.markdown.read_text(encoding="utf-8")


@pytest.mark.slow
def test_cli_report_and_errors(tmp_path, capsys):
    import wbc.cli
    from wbc.viz.report import write_report

    log = write_synthetic_recording(tmp_path / "c.mcap", steps=20)
    assert wbc.cli.main(["report", str(log), "--out", str(tmp_path / "r")]) == 0
    assert (tmp_path / "r" / "report.md").is_file()
    assert "report.md" in capsys.readouterr().out

    assert wbc.cli.main(["report", str(tmp_path / "nope.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("wbc: error:") and "nope.mcap" in err[0]
    with pytest.raises(InvalidRecordingError):
        write_report(tmp_path / "nope.mcap")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(RecordingError, match="it is a file"):
        write_report(log, tmp_path / "afile")


@pytest.mark.slow
def test_contact_force_plot_when_the_runs_have_contacts(tmp_path, report):
    """A contact run adds contact_forces.png (drawn in the run colours, μ in grey) and its
    caption; the report of a recording without contacts has no such image (see above)."""
    from wbc.viz.report import CONTACT_IMAGE, write_report
    from wbc.viz.series import CONTROLLER_COLORS

    assert CONTACT_IMAGE[0] not in report.images
    log = write_synthetic_recording(tmp_path / "c.mcap", steps=200, runs=["qp", "ideal"], contacts=True)
    res = write_report(log, tmp_path / "out")
    path = res.images[CONTACT_IMAGE[0]]
    assert path == tmp_path / "out" / "contact_forces.png" and path.is_file()
    img = _pixels(path)
    assert img.std() > 15
    for c in ("qp", "ideal"):
        assert _fraction_near(img, CONTROLLER_COLORS[c]) > 2e-4, c
    text = res.markdown.read_text(encoding="utf-8")
    assert "![contact_forces](contact_forces.png)" in text and CONTACT_IMAGE[1] in text
