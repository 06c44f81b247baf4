"""The recorder, the reader and inspect: records only, no mathematics.

Every file here is synthetic: a chain robot with box links and values that are a closed-form
function of (run, step), so what is read back can be compared with what was written.
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wbc.exceptions import InvalidInputError, InvalidRecordingError, OutputError, RecordingError
from wbc.logs.mcap_scan import scan_recording
from wbc.logs.reader import read_recording
from wbc.logs.recorder import Recorder
from wbc.logs.samples import ControllerSample, LinkPose, LinkPoses, PlantSample
from wbc.util.outputs import partial_path

REPO = Path(__file__).resolve().parents[1]
CONTROLLERS = ["ideal", "generalized_transpose", "qp"]
STATUSES = ["ok", "max_iter", "", "ünïcode"]


def chain_urdf(n_links: int = 4) -> str:
    links = "".join(
        f'<link name="link{i}"><visual><geometry><box size="0.1 0.1 0.3"/></geometry></visual></link>'
        for i in range(n_links)
    )
    joints = "".join(
        f'<joint name="j{i}" type="revolute"><parent link="link{i - 1}"/>'
        f'<child link="link{i}"/><origin xyz="0 0 0.3"/><axis xyz="0 0 1"/>'
        f'<limit lower="-3" upper="3" effort="10" velocity="1"/></joint>'
        for i in range(1, n_links)
    )
    return f'<?xml version="1.0"?><robot name="chain">{links}{joints}</robot>'


def step_values(run_index: int, k: int, n_links: int = 4, m: int = 3) -> dict:
    """Deterministic contents of step k of run ``run_index``."""
    nj = n_links - 1
    t = k * 1e-3
    phase = 0.3 * run_index
    q = np.sin(t + phase + np.arange(nj))
    v = np.cos(t + phase + np.arange(nj))
    links = []
    for i in range(n_links):
        a = 0.5 * (q[i - 1] if i else 0.0)
        links.append(
            LinkPose(
                "world" if i == 0 else f"link{i - 1}",
                f"link{i}",
                (0.01 * k, 0.0, 0.3 if i else 0.1),
                (0.0, 0.0, math.sin(a), math.cos(a)),
            )
        )
    plant = PlantSample(
        time_s=t,
        q=np.concatenate([[run_index], q]),
        v=v,
        ee_position=np.array([t, 0.1 * run_index, 0.2]),
        target_position=np.array([0.5, 0.1, 0.2]),
        tracking_error=abs(t - 0.5),
        momentum=np.arange(6.0) * t - run_index,
        kinetic_energy=t * t,
    )
    samples = []
    for i, c in enumerate(CONTROLLERS):
        fd = np.arange(1.0, m + 1) * (1 + run_index)
        f = fd * (1 + 0.01 * i) if k % 17 else np.zeros(m)
        samples.append(
            ControllerSample(
                c,
                driving=(i == run_index % len(CONTROLLERS)),
                force_desired=fd,
                force=f,
                tau=q * (i + 1),
                tau_lower=-np.ones(nj),
                tau_upper=np.ones(nj) * (1 + k % 2),
                limits_hit=[j for j in range(nj) if (k + j) % 4 == 0],
                status=STATUSES[(k + i) % len(STATUSES)],
                iterations=(k * (i + 1)) % 300 - (5 if k % 50 == 7 else 0),
                solve_time_s=1e-6 * k,
                fallback=(k % 11 == 0),
                damped=(k % 13 == i),
            )
        )
    return dict(
        plant=plant,
        links=links,
        joint_positions=q,
        joint_velocities=v,
        joint_efforts=0.5 * q,
        controllers=samples,
    )


def write_recording(path: Path, runs=("ideal", "qp"), steps: int = 300, n_links: int = 4, **kwargs) -> Path:
    with Recorder(
        path,
        urdf_text=chain_urdf(n_links),
        metadata={
            "scenario": {"name": "synthetic", "toml": "a = 1\nb = 'x'"},
            "git": {"commit": "0" * 40},
            **{f"run/{r}": {"driver": r} for r in runs},
        },
        **kwargs,
    ) as rec:
        for ri, run in enumerate(runs):
            rec.begin_run(run, joint_names=[f"j{i}" for i in range(1, n_links)], controllers=CONTROLLERS)
            for k in range(steps):
                rec.write_step(run, k * 1e-3, **step_values(ri, k, n_links))
            rec.end_run(run, {"rms_error_m": f"{0.001 * (ri + 1):.6f}"})
    return path


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory) -> Path:
    return write_recording(tmp_path_factory.mktemp("rec") / "two.mcap")


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> bytes:
    """A small complete recording (a few chunks) for the damage tests."""
    p = write_recording(tmp_path_factory.mktemp("rec") / "small.mcap", steps=40, n_links=3, chunk_size=4096)
    return p.read_bytes()


# ------------------------------------------------------------------------------- round trip


@pytest.mark.slow
def test_round_trip_two_runs(two_runs):
    rec = read_recording(two_runs)
    assert rec.complete and rec.problem is None
    assert rec.urdf_text == chain_urdf(4)
    assert list(rec.runs) == ["ideal", "qp"]
    assert rec.metadata["scenario"] == {"name": "synthetic", "toml": "a = 1\nb = 'x'"}
    assert rec.metadata["git"] == {"commit": "0" * 40}
    assert rec.metadata["wbc.recording"]["format_version"] == "1"
    assert rec.metadata["wbc.recording"]["runs"] == "ideal,qp"
    assert rec.metadata["wbc.recording.end"]["runs"] == "ideal,qp"
    for ri, run in enumerate(rec.runs.values()):
        n = 300
        assert run.n_steps == n
        np.testing.assert_array_equal(run.time, np.arange(n) * 1e-3)
        assert run.completed and run.summary["rms_error_m"] == f"{0.001 * (ri + 1):.6f}"
        assert run.summary["wbc.steps"] == "300"
        assert run.joint_names == ["j1", "j2", "j3"]
        assert run.link_names == ["link0", "link1", "link2", "link3"]
        assert run.link_parents == {"link0": "world", "link1": "link0", "link2": "link1", "link3": "link2"}
        assert set(run.controllers) == set(CONTROLLERS)
        for k in range(n):
            exp = step_values(ri, k)
            p = exp["plant"]
            for f in ("q", "v", "ee_position", "target_position", "momentum"):
                np.testing.assert_array_equal(run.plant[f][k], getattr(p, f))
            assert run.plant["tracking_error"][k] == p.tracking_error
            assert run.plant["kinetic_energy"][k] == p.kinetic_energy
            np.testing.assert_array_equal(run.joint_positions[k], exp["joint_positions"])
            np.testing.assert_array_equal(run.joint_velocities[k], exp["joint_velocities"])
            np.testing.assert_array_equal(run.joint_efforts[k], exp["joint_efforts"])
            for j, lp in enumerate(exp["links"]):
                np.testing.assert_array_equal(run.link_translations[k, j], lp.translation)
                np.testing.assert_array_equal(run.link_rotations_xyzw[k, j], lp.rotation_xyzw)
            for s in exp["controllers"]:
                c = run.controllers[s.controller]
                for f in ("force_desired", "force", "tau", "tau_lower", "tau_upper"):
                    np.testing.assert_array_equal(c[f][k], getattr(s, f))
                assert c["limits_hit"][k] == tuple(s.limits_hit)
                assert c["limits_hit_count"][k] == len(s.limits_hit)
                assert c["status"][k] == s.status
                assert c["iterations"][k] == s.iterations
                assert c["solve_time_s"][k] == s.solve_time_s
                assert bool(c["fallback"][k]) is s.fallback
                assert bool(c["damped"][k]) is s.damped
                assert bool(c["driving"][k]) is s.driving
                nf, nd = np.linalg.norm(s.force), np.linalg.norm(s.force_desired)
                assert c["force_ratio"][k] == pytest.approx(nf / nd, rel=1e-12)
                assert c["force_angle_rad"][k] == pytest.approx(0.0, abs=1e-7)
    # dtypes the reports rely on
    c = rec.runs["qp"].controllers["qp"]
    assert c["fallback"].dtype == bool and c["iterations"].dtype.kind == "i"
    assert rec.runs["qp"].link_translations.shape == (300, 4, 3)
    assert rec.runs["qp"].link_rotations_xyzw.shape == (300, 4, 4)


def test_force_ratio_and_angle():
    from wbc.logs.encoders import _ratio_angle

    x = np.array([1.0, 0.0, 0.0])
    assert _ratio_angle(x, x) == (1.0, 0.0)
    assert _ratio_angle(2 * x, x) == (2.0, 0.0)
    assert _ratio_angle(-x, x)[1] == pytest.approx(math.pi)
    assert _ratio_angle(np.array([0.0, 1.0, 0.0]), x)[1] == pytest.approx(math.pi / 2)
    assert _ratio_angle(np.array([1.0, 1e-9, 0.0]), x)[1] == pytest.approx(1e-9, rel=1e-6)
    r, a = _ratio_angle(np.zeros(3), x)
    assert (r, a) == (0.0, 0.0)
    r, a = _ratio_angle(x, np.zeros(3))
    assert math.isnan(r) and a == 0.0
    r, a = _ratio_angle(x, np.ones(2))
    assert math.isnan(r) and math.isnan(a)


def test_bulk_link_poses_and_tuples_give_the_same_file(tmp_path, monkeypatch):
    import wbc.logs.recorder as R

    monkeypatch.setattr(R, "_now_utc", lambda: "2000-01-01T00:00:00+00:00")

    def write(path, kind):
        with Recorder(path, urdf_text=chain_urdf(4), metadata={}) as rec:
            rec.begin_run("r", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS)
            for k in range(50):
                d = step_values(0, k)
                if kind == "bulk":
                    lk = d["links"]
                    d["links"] = LinkPoses(
                        tuple(x.parent for x in lk),
                        tuple(x.child for x in lk),
                        np.array([x.translation for x in lk]),
                        np.array([x.rotation_xyzw for x in lk]),
                    )
                elif kind == "tuple":
                    d["links"] = [(x.parent, x.child, x.translation, x.rotation_xyzw) for x in d["links"]]
                elif kind == "arrays":
                    d["links"] = [
                        LinkPose(x.parent, x.child, np.array(x.translation), np.array(x.rotation_xyzw))
                        for x in d["links"]
                    ]
                rec.write_step("r", k * 1e-3, **d)
            rec.end_run("r", {})
        return path.read_bytes()

    ref = write(tmp_path / "a.mcap", "dataclass")
    for kind in ("bulk", "tuple", "arrays"):
        assert write(tmp_path / f"{kind}.mcap", kind) == ref, kind


def test_fast_message_path_is_byte_identical_to_mcap_add_message(tmp_path, monkeypatch):
    import wbc.logs.recorder as R
    from wbc.logs.mcap_sink import MessageSink

    monkeypatch.setattr(R, "_now_utc", lambda: "2000-01-01T00:00:00+00:00")
    fast = write_recording(tmp_path / "fast.mcap", steps=200).read_bytes()
    orig = MessageSink.__init__

    def slow_init(self, writer):
        orig(self, writer)
        self.fast = False

    monkeypatch.setattr(MessageSink, "__init__", slow_init)
    slow = write_recording(tmp_path / "slow.mcap", steps=200).read_bytes()
    assert fast == slow


# ------------------------------------------------------------- a stranger opens the file


def test_plain_mcap_reader_schemas_and_encodings(two_runs):
    from mcap.reader import make_reader

    with open(two_runs, "rb") as f:
        summary = make_reader(f).get_summary()
    got = {}
    for ch in summary.channels.values():
        sc = summary.schemas[ch.schema_id]
        got[ch.topic] = (
            sc.name,
            sc.encoding,
            ch.message_encoding,
            summary.statistics.channel_message_counts[ch.id],
        )
    expected = {"/robot_description": ("std_msgs/msg/String", "ros2msg", "cdr", 1)}
    for run in ("ideal", "qp"):
        expected[f"/{run}/tf"] = ("foxglove.FrameTransforms", "protobuf", "protobuf", 300)
        expected[f"/{run}/joint_states"] = ("sensor_msgs/msg/JointState", "ros2msg", "cdr", 300)
        expected[f"/{run}/plant"] = ("wbc.PlantState", "protobuf", "protobuf", 300)
        for c in CONTROLLERS:
            expected[f"/{run}/controllers/{c}"] = ("wbc.ControllerStep", "protobuf", "protobuf", 300)
    assert got == expected
    # log_time = publish_time = simulation time; both runs start at 0
    assert summary.statistics.message_start_time == 0
    assert summary.statistics.message_end_time == 299 * 10**6


def test_ros2_decoders_read_urdf_and_joint_states(two_runs):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(two_runs, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        msgs = list(
            reader.iter_decoded_messages(
                topics=["/robot_description", "/qp/joint_states"], log_time_order=False
            )
        )
    urdf = [m for m in msgs if m.channel.topic == "/robot_description"]
    assert len(urdf) == 1 and urdf[0].message.log_time == 0
    assert urdf[0].decoded_message.data == chain_urdf(4)
    js = [m for m in msgs if m.channel.topic == "/qp/joint_states"]
    assert len(js) == 300
    exp = step_values(1, 123)
    d = js[123].decoded_message
    assert js[123].message.log_time == js[123].message.publish_time == 123 * 10**6
    assert (d.header.stamp.sec, d.header.stamp.nanosec) == (0, 123 * 10**6)
    assert d.name == ["j1", "j2", "j3"]
    np.testing.assert_array_equal(d.position, exp["joint_positions"])
    np.testing.assert_array_equal(d.velocity, exp["joint_velocities"])
    np.testing.assert_array_equal(d.effort, exp["joint_efforts"])


def test_frame_transforms_decode_with_foxglove_schema(two_runs):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(two_runs, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        msgs = list(reader.iter_decoded_messages(topics=["/ideal/tf"], log_time_order=False))
    assert len(msgs) == 300
    k = 1234 % 300
    m = msgs[k].decoded_message
    exp = step_values(0, k)["links"]
    assert [(tr.parent_frame_id, tr.child_frame_id) for tr in m.transforms] == [
        (lp.parent, lp.child) for lp in exp
    ]
    for tr, lp in zip(m.transforms, exp, strict=True):
        assert (tr.translation.x, tr.translation.y, tr.translation.z) == lp.translation
        assert (tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w) == lp.rotation_xyzw
        assert tr.timestamp.seconds * 10**9 + tr.timestamp.nanos == k * 10**6


def test_controller_step_decodes_from_the_embedded_schema_alone(two_runs):
    """Build the message class from the file's FileDescriptorSet, without wbc.logs.schema."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from mcap.reader import make_reader

    with open(two_runs, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = list(reader.iter_messages(topics=["/qp/controllers/qp", "/qp/plant"], log_time_order=False))
    classes = {}
    for sc in summary.schemas.values():
        if sc.name not in ("wbc.ControllerStep", "wbc.PlantState"):
            continue
        fds = descriptor_pb2.FileDescriptorSet.FromString(sc.data)
        pool = descriptor_pool.DescriptorPool()
        for fdp in fds.file:
            pool.Add(fdp)
        classes[sc.name] = message_factory.GetMessageClass(pool.FindMessageTypeByName(sc.name))
    steps = [m for _, ch, m in msgs if ch.topic == "/qp/controllers/qp"]
    plants = [m for _, ch, m in msgs if ch.topic == "/qp/plant"]
    k = 77
    s = step_values(1, k)["controllers"][2]
    d = classes["wbc.ControllerStep"].FromString(steps[k].data)
    assert d.controller == "qp" and d.driving == s.driving
    assert list(d.force_desired) == list(s.force_desired) and list(d.tau) == list(s.tau)
    assert list(d.limits_hit) == list(s.limits_hit) and d.status == s.status
    assert d.iterations == s.iterations and d.solve_time_s == s.solve_time_s
    assert d.fallback == s.fallback and d.damped == s.damped
    assert d.force_ratio == pytest.approx(np.linalg.norm(s.force) / np.linalg.norm(s.force_desired))
    p = classes["wbc.PlantState"].FromString(plants[k].data)
    assert p.time_s == k * 1e-3 and len(p.momentum) == 6 and len(p.ee_position) == 3


# ------------------------------------------------------------------ chunking and crash safety


@pytest.mark.slow
def test_a_chunk_spans_less_than_a_second_of_sim_time(tmp_path):
    # Large chunk_size: only the time bound closes chunks.
    p = write_recording(tmp_path / "t.mcap", runs=("a",), steps=5000, chunk_size=64 << 20)
    from mcap.reader import make_reader

    with open(p, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    data = [c for c in chunks if c.message_end_time > 0]
    assert len(data) >= 5
    for c in data:
        assert c.message_end_time - c.message_start_time < 10**9
    # and with the default size bound, every chunk stays under it
    p = write_recording(tmp_path / "s.mcap", runs=("a",), steps=3000)
    with open(p, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) > 3
    assert all(c.uncompressed_size <= 256 * 1024 for c in chunks)


def test_keyboard_interrupt_in_with_block_finalizes(tmp_path):
    p = tmp_path / "ki.mcap"
    with pytest.raises(KeyboardInterrupt):
        with Recorder(p, urdf_text=chain_urdf(4), metadata={}) as rec:
            rec.begin_run("r", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS)
            for k in range(2000):
                rec.write_step("r", k * 1e-3, **step_values(0, k))
                if k == 1500:
                    raise KeyboardInterrupt
    r = read_recording(p)
    assert r.complete
    assert r.runs["r"].n_steps == 1501
    assert r.runs["r"].summary["wbc.completed"] == "false"
    assert r.runs["r"].summary["wbc.end_reason"] == "KeyboardInterrupt"
    assert r.metadata["wbc.recording.end"]["finalized"] == "true"


def test_sigint_during_writes_finalizes(tmp_path):
    """A real SIGINT (as from Ctrl-C) while steps are being written."""
    p = tmp_path / "sigint.mcap"
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        with Recorder(p, urdf_text=chain_urdf(4), metadata={}) as rec:
            rec.begin_run("r", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS)
            for k in range(3000):
                rec.write_step("r", k * 1e-3, **step_values(0, k))
                if k == 1000:
                    signal.raise_signal(signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is before  # handler restored
    r = read_recording(p)
    assert r.complete and 1000 <= r.runs["r"].n_steps <= 1002


def test_end_run_interrupted_flag(tmp_path):
    p = tmp_path / "i.mcap"
    with Recorder(p, urdf_text=chain_urdf(4), metadata={}) as rec:
        rec.begin_run("r", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS)
        rec.write_step("r", 0.0, **step_values(0, 0))
        rec.end_run("r", {"x": "1"}, completed=False)
    run = read_recording(p).runs["r"]
    assert not run.completed and run.summary["x"] == "1"


_CHILD = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from test_recording import step_values, chain_urdf, CONTROLLERS
    from wbc.logs.recorder import Recorder
    rec = Recorder({path!r}, urdf_text=chain_urdf(4), metadata={{"scenario": {{"name": "k"}}}})
    rec.begin_run("first", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS)
    for k in range(1500):
        rec.write_step("first", k * 1e-3, **step_values(0, k))
    rec.end_run("first", {{"done": "yes"}})
    rec.begin_run("second", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS)
    k = 0
    while True:
        rec.write_step("second", k * 1e-3, **step_values(1, k))
        k += 1
        if k == 2500:
            print("READY", flush=True)
""")


@pytest.mark.slow
def test_sigkilled_writer_leaves_a_recoverable_file(tmp_path):
    final = tmp_path / "killed.mcap"
    p = partial_path(final)  # where a killed writer leaves its data (wbc.util.outputs)
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen(
        [sys.executable, "-c", _CHILD.format(tests=str(REPO / "tests"), path=str(final))],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        line = ""
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if "READY" in line or proc.poll() is not None:
                break
        assert "READY" in line, proc.stderr.read()
        # let it write on until one more chunk reaches the file, then kill it in the next one
        size = p.stat().st_size if p.exists() else 0
        while time.monotonic() < deadline and proc.poll() is None:
            if p.exists() and p.stat().st_size > size:
                break
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        proc.stdout.close()
        proc.stderr.close()
    assert not final.exists()  # never a half-written file under the final name
    r = read_recording(p)
    assert not r.complete and r.problem
    first, second = r.runs["first"], r.runs["second"]
    assert first.completed and first.n_steps == 1500 and first.summary["done"] == "yes"
    assert not second.completed and second.n_steps >= 1000  # the time bound flushed >= 1 s
    for ri, run in enumerate((first, second)):
        n = run.n_steps
        assert run.plant["q"].shape[0] == run.joint_positions.shape[0] == n
        assert run.link_translations.shape[0] == n
        for c in CONTROLLERS:
            assert run.controllers[c]["tau"].shape[0] == n
        np.testing.assert_array_equal(run.time, np.arange(n) * 1e-3)
        for k in (0, n // 2, n - 1):
            exp = step_values(ri, k)
            np.testing.assert_array_equal(run.plant["q"][k], exp["plant"].q)
            np.testing.assert_array_equal(run.controllers["qp"]["tau"][k], exp["controllers"][2].tau)
    assert "RECOVERED" in __import__("wbc.logs.inspect").logs.inspect.inspect_recording(p)


# ------------------------------------------------------------------------- damaged files


def _write(tmp_path: Path, name: str, data: bytes) -> Path:
    p = tmp_path / name
    p.write_bytes(data)
    return p


@pytest.mark.slow
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(frac=st.floats(0.0, 1.0, exclude_max=True))
def test_truncated_files_recover_or_raise(tmp_path, small, frac):
    n = int(frac * len(small))
    p = _write(tmp_path, "trunc.mcap", small[:n])
    try:
        r = read_recording(p)
    except InvalidRecordingError as e:
        assert str(e)
        return
    assert not r.complete and r.problem
    full = read_recording(_write(tmp_path, "full.mcap", small))
    for name, run in r.runs.items():
        ref = full.runs[name]
        n_ = run.n_steps
        assert n_ <= ref.n_steps
        for c in CONTROLLERS:
            np.testing.assert_array_equal(run.controllers[c]["tau"], ref.controllers[c]["tau"][:n_])
        np.testing.assert_array_equal(run.plant["q"], ref.plant["q"][:n_])
        np.testing.assert_array_equal(run.link_translations, ref.link_translations[:n_])


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(pos=st.floats(0.0, 1.0, exclude_max=True), bit=st.integers(0, 7))
def test_bit_flips_are_detected(tmp_path, small, pos, bit):
    b = bytearray(small)
    i = int(pos * len(b))
    b[i] ^= 1 << bit
    with pytest.raises(InvalidRecordingError):
        read_recording(_write(tmp_path, "flip.mcap", bytes(b)))


@pytest.mark.parametrize(
    "data,what",
    [
        (b"", "empty"),
        (b"\x89MCA", "magic"),
        (b"\x89MCAP0\r\n", "record"),
        (b"PK\x03\x04 this is a zip file, not an mcap" * 10, "magic"),
        (b"\x89MCAP0\r\n" + b"\xff" * 100, "header"),
    ],
)
def test_non_mcap_or_tiny_files_raise(tmp_path, data, what):
    with pytest.raises(InvalidRecordingError, match=what):
        read_recording(_write(tmp_path, "bad.mcap", data))


def test_missing_file_and_directory_raise(tmp_path):
    with pytest.raises(InvalidRecordingError, match="no such recording"):
        read_recording(tmp_path / "nope.mcap")
    with pytest.raises(InvalidRecordingError, match="directory"):
        read_recording(tmp_path)


def test_an_mcap_that_is_not_a_wbc_recording_raises(tmp_path):
    from mcap.writer import Writer

    p = tmp_path / "other.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/x", "json", sid)
        w.add_message(cid, 1, b"{}", 1)
        w.finish()
    with pytest.raises(InvalidRecordingError, match="not a wbc recording"):
        read_recording(p)
    assert "/x" in __import__("wbc.logs.inspect").logs.inspect.inspect_recording(p)


# ------------------------------------------------------------------ never clobbered


def test_an_existing_file_is_refused_and_left_untouched(tmp_path):
    p = tmp_path / "taken.mcap"
    p.write_bytes(b"precious")
    with pytest.raises(OutputError, match="exists"):
        Recorder(p, urdf_text=chain_urdf(4), metadata={})
    assert p.read_bytes() == b"precious"
    assert sorted(tmp_path.iterdir()) == [p]  # no .partial left by the refused recorder


def test_overwrite_replaces_the_file_only_when_the_recording_is_complete(tmp_path):
    p = tmp_path / "again.mcap"
    p.write_bytes(b"old")
    rec = Recorder(p, urdf_text=chain_urdf(4), metadata={}, overwrite=True)
    rec.begin_run("r", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS)
    for k in range(20):
        rec.write_step("r", k * 1e-3, **step_values(0, k))
    assert p.read_bytes() == b"old"  # untouched while the recording is written
    assert rec.partial_path == partial_path(p) and rec.partial_path.exists()
    rec.close()
    assert read_recording(p).runs["r"].n_steps == 20
    assert not partial_path(p).exists()
    assert write_recording(p, runs=("a",), steps=5, overwrite=True) == p
    assert list(read_recording(p).runs) == ["a"]


def test_a_recorder_never_closed_leaves_its_chunks_readable_under_the_partial_name(tmp_path):
    """A crash (the process dies before close): the steps of every complete chunk are in
    ``<path>.partial``, readable, and nothing is under the final name."""
    p = tmp_path / "crash.mcap"
    rec = Recorder(p, urdf_text=chain_urdf(4), metadata={}, chunk_size=4096)
    rec.begin_run("r", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS)
    for k in range(400):
        rec.write_step("r", k * 1e-3, **step_values(0, k))
    assert not p.exists()
    r = read_recording(rec.partial_path)
    assert not r.complete and r.problem
    n = r.runs["r"].n_steps
    assert 300 < n <= 400  # every complete chunk (a 4 KiB chunk holds a few tens of steps)
    np.testing.assert_array_equal(r.runs["r"].plant["q"][n - 1], step_values(0, n - 1)["plant"].q)
    rec.close()  # (the crash did not happen after all: the file gets its name)
    assert read_recording(p).runs["r"].n_steps == 400


def test_a_unique_name_takes_the_next_free_one_and_partials_of_killed_runs_are_kept(tmp_path):
    p = tmp_path / "run.mcap"
    p.write_bytes(b"first")
    partial_path(p).write_bytes(b"left by a killed run")
    with Recorder(p, urdf_text=chain_urdf(4), metadata={}, unique=True) as rec:
        rec.begin_run("r", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS)
    assert rec.path == tmp_path / "run-2.mcap" and read_recording(rec.path).complete
    assert p.read_bytes() == b"first" and partial_path(p).read_bytes() == b"left by a killed run"
    with Recorder(tmp_path / "x.mcap", urdf_text=chain_urdf(4), metadata={}) as rec:
        (tmp_path / "x.mcap").write_bytes(b"someone else")  # the name is taken meanwhile
        with pytest.raises(OutputError, match="created by someone else"):
            rec.close()
    assert (tmp_path / "x.mcap").read_bytes() == b"someone else"
    assert read_recording(rec.partial_path).complete  # the data stays in the .partial file


# --------------------------------------------------------------------------- fail early


def test_unwritable_path_fails_at_construction(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(RecordingError, match="directory"):
        Recorder(blocker / "sub" / "out.mcap", urdf_text="<robot/>", metadata={})
    with pytest.raises(RecordingError, match="is a directory"):
        Recorder(tmp_path, urdf_text="<robot/>", metadata={})
    # missing directories are created
    r = Recorder(tmp_path / "new" / "dir" / "out.mcap", urdf_text="<robot/>", metadata={})
    r.close()
    r.close()  # idempotent
    assert read_recording(tmp_path / "new" / "dir" / "out.mcap").complete


def test_misuse_raises_and_leaves_a_readable_file(tmp_path):
    p = tmp_path / "m.mcap"
    with pytest.raises(InvalidInputError):
        Recorder(p, urdf_text="<robot/>", metadata={"wbc.recording": {}})
    with pytest.raises(InvalidInputError):
        Recorder(p, urdf_text="<robot/>", metadata={"x": {"k": 1}})
    with Recorder(p, urdf_text=chain_urdf(4), metadata={}) as rec:
        with pytest.raises(RecordingError, match="not begun"):
            rec.write_step("r", 0.0, **step_values(0, 0))
        with pytest.raises(InvalidInputError):
            rec.begin_run("bad/name", joint_names=[], controllers=[])
        rec.begin_run("r", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS)
        with pytest.raises(InvalidInputError):
            rec.begin_run("r", joint_names=[], controllers=[])
        rec.write_step("r", 0.5, **step_values(0, 0))
        with pytest.raises(InvalidInputError, match="before the previous"):
            rec.write_step("r", 0.1, **step_values(0, 1))
        d = step_values(0, 2)
        d["joint_positions"] = d["joint_positions"][:2]
        with pytest.raises(InvalidInputError, match="3 entries"):
            rec.write_step("r", 0.6, **d)
        d = step_values(0, 2)
        d["controllers"][0].controller = "unknown"
        with pytest.raises(InvalidInputError, match="unknown controller"):
            rec.write_step("r", 0.6, **d)
        with pytest.raises(InvalidInputError):
            rec.write_step("r", float("nan"), **step_values(0, 2))
        rec.write_step("r", 0.7, **step_values(0, 3))
        rec.end_run("r", {})
        with pytest.raises(RecordingError, match="has ended"):
            rec.write_step("r", 0.8, **step_values(0, 4))
    with pytest.raises(RecordingError, match="closed"):
        rec.begin_run("s", joint_names=[], controllers=[])
    r = read_recording(p)
    assert r.complete and r.runs["r"].n_steps == 2


@pytest.mark.slow
def test_memory_does_not_grow_with_run_length(tmp_path):
    import tracemalloc

    with Recorder(tmp_path / "mem.mcap", urdf_text=chain_urdf(4), metadata={}) as rec:
        rec.begin_run("r", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS)
        d = step_values(0, 1)
        for k in range(2000):
            rec.write_step("r", k * 1e-3, **d)
        tracemalloc.start()
        base = tracemalloc.get_traced_memory()[0]
        for k in range(2000, 6000):
            rec.write_step("r", k * 1e-3, **d)
        grown = tracemalloc.get_traced_memory()[0] - base
        tracemalloc.stop()
        rec.end_run("r", {})
    # one chunk index per chunk (~100 steps) is all that is kept: far below the ~6 MB of data
    assert grown < 300_000


# ------------------------------------------------------------------------------ inspect


def test_inspect_lists_channels_runs_metadata(two_runs):
    from wbc.logs.inspect import inspect_recording

    text = inspect_recording(two_runs)
    assert "status:    complete" in text
    for topic in ("/robot_description", "/ideal/tf", "/qp/controllers/qp", "/qp/plant"):
        assert topic in text
    assert "sensor_msgs/msg/JointState" in text and "wbc.ControllerStep" in text
    assert "ideal: 300 steps" in text and "completed" in text
    assert "[scenario]" in text and "duration 0.299 s" in text
    idx = scan_recording(two_runs)
    assert idx.complete and idx.message_count == 1 + 2 * 300 * 6


def test_inspect_raises_on_garbage(tmp_path):
    from wbc.logs.inspect import inspect_recording

    with pytest.raises(InvalidRecordingError):
        inspect_recording(_write(tmp_path, "g.mcap", b"garbage" * 50))


# ------------------------------------------------------------------------------- Rerun


def _rerun_cli() -> str | None:
    cand = Path(sys.executable).parent / "rerun"
    if cand.exists():
        return str(cand)
    return shutil.which("rerun")


@pytest.mark.skipif(_rerun_cli() is None, reason="the rerun CLI (rerun-sdk) is not installed")
def test_rerun_converts_urdf_geometry_and_transforms(two_runs, tmp_path):
    from rerun.chunk import RrdReader

    out = tmp_path / "two.rrd"
    res = subprocess.run(
        [_rerun_cli(), "mcap", "convert", str(two_runs), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    schema = RrdReader(out).store().schema()
    paths = set(schema.entity_paths())
    # the URDF becomes geometry attached to frames named after the links ...
    assert {f"/chain/visual_geometries/link{i}/visual_0" for i in range(4)} <= paths
    archetypes = set(schema.archetypes())
    assert "rerun.archetypes.Boxes3D" in archetypes
    # ... and the FrameTransforms become Transform3D between those frames
    assert {"/ideal/tf", "/qp/tf"} <= paths and "rerun.archetypes.Transform3D" in archetypes
    cols = schema.column_names()
    assert "/qp/tf:Transform3D:child_frame" in cols and "/qp/tf:Transform3D:translation" in cols
    assert "/qp/joint_states/position:Scalars:scalars" in cols
    assert "/qp/controllers/qp:wbc.ControllerStep:message" in cols  # protobuf reflection
    # one run at a time (the runs share link frame names)
    res = subprocess.run(
        [_rerun_cli(), "mcap", "convert", str(two_runs), "-o", str(out), "-y", "^/(robot_description|qp/)"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    paths = set(RrdReader(out).store().schema().entity_paths())
    assert "/qp/tf" in paths and "/ideal/tf" not in paths


def test_link_set_changing_within_a_run_is_mapped_by_name(tmp_path):
    p = tmp_path / "links.mcap"
    with Recorder(p, urdf_text=chain_urdf(4), metadata={}) as rec:
        rec.begin_run("r", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS)
        for k in range(20):
            d = step_values(0, k)
            if k >= 10:
                d["links"] = d["links"][::-1][1:]  # reordered, link3 missing
            rec.write_step("r", k * 1e-3, **d)
        rec.end_run("r", {})
    run = read_recording(p).runs["r"]
    assert run.link_names == ["link0", "link1", "link2", "link3"]
    exp = step_values(0, 15)["links"]
    assert np.isnan(run.link_translations[15, 3]).all()
    for j in range(3):
        np.testing.assert_array_equal(run.link_translations[15, j], exp[j].translation)
        np.testing.assert_array_equal(run.link_rotations_xyzw[15, j], exp[j].rotation_xyzw)


# ------------------------------------------------------------------------------- contacts

CONTACTS = [("l_sole", 6, 0.7), ("r_hand", 3)]  # rows 0:6 and 6:9; r_hand: no friction given


def contact_lambda(k: int, scale: float = 1.0) -> np.ndarray:
    """Deterministic stacked contact forces of step k: l_sole wrench, r_hand force."""
    t = 1e-3 * k
    return scale * np.array(
        [1.0 + t, -2.0, 50.0 + 10 * math.sin(t), 0.1, -0.2, 0.03, 3.0 * math.cos(t), 0.5, 20.0 - k % 7]
    )


def write_contact_recording(path: Path, steps: int = 120) -> Path:
    """Run "qp" with contacts (every controller but generalized_transpose gives a λ), then run
    "ideal" without contacts, in one file."""
    with Recorder(path, urdf_text=chain_urdf(), metadata={"run/qp": {}, "run/ideal": {}}) as rec:
        rec.begin_run("qp", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS, contacts=CONTACTS)
        for k in range(steps):
            vals = step_values(0, k)
            vals["plant"].contact_forces = contact_lambda(k)
            for i, s in enumerate(vals["controllers"]):
                if s.controller != "generalized_transpose":
                    s.contact_forces = contact_lambda(k, 1.0 + 0.1 * i)
                    s.cone_violation = 0.25 * (k % 5) * i
            rec.write_step("qp", k * 1e-3, **vals)
        rec.end_run("qp", {})
        rec.begin_run("ideal", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS)
        for k in range(steps):
            rec.write_step("ideal", k * 1e-3, **step_values(1, k))
        rec.end_run("ideal", {})
    return path


def test_contact_forces_round_trip(tmp_path):
    rec = read_recording(write_contact_recording(tmp_path / "contacts.mcap"))
    run = rec.runs["qp"]
    assert [(c.frame, c.dim, c.start, c.stop) for c in run.contacts] == [
        ("l_sole", 6, 0, 6),
        ("r_hand", 3, 6, 9),
    ]
    assert run.contacts[0].friction == 0.7 and math.isnan(run.contacts[1].friction)
    want = np.array([contact_lambda(k) for k in range(120)])
    np.testing.assert_array_equal(run.plant["contact_forces"], want)
    np.testing.assert_array_equal(run.contact_force("r_hand"), want[:, 6:9])
    for i, c in enumerate(CONTROLLERS):
        d = run.controllers[c]
        if c == "generalized_transpose":  # recorded no λ: NaN, and no cone violation
            assert d["contact_forces"].shape == (120, 9)
            assert np.isnan(d["contact_forces"]).all()
            np.testing.assert_array_equal(d["cone_violation"], np.zeros(120))
        else:
            np.testing.assert_array_equal(run.contact_force("l_sole", c), want[:, :6] * (1.0 + 0.1 * i))
            np.testing.assert_array_equal(d["cone_violation"], [0.25 * (k % 5) * i for k in range(120)])
        # the rest of the message still decodes (the contact fields sit among the fixed ones)
        np.testing.assert_array_equal(d["tau"][5], step_values(0, 5)["controllers"][i].tau)
        assert d["status"][:4] == [step_values(0, k)["controllers"][i].status for k in range(4)]
    with pytest.raises(KeyError, match="no contact"):
        run.contact_force("l_foot")
    other = rec.runs["ideal"]
    assert other.contacts == []
    assert other.plant["contact_forces"].shape == (120, 0)
    assert other.controllers["qp"]["contact_forces"].shape == (120, 0)
    np.testing.assert_array_equal(other.controllers["qp"]["cone_violation"], np.zeros(120))
    md = rec.metadata["run/qp/contacts"]
    assert md["rows"] == "9" and "run/ideal/contacts" not in rec.metadata


def test_contact_fields_decode_with_the_embedded_schema(tmp_path):
    """A protobuf reader without wbc sees the new fields; a step without contacts has none."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    path = write_contact_recording(tmp_path / "contacts.mcap", steps=5)
    seen = {}
    with open(path, "rb") as fh:
        for _, ch, _, msg in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            topics=["/qp/plant", "/qp/controllers/qp", "/ideal/plant", "/ideal/controllers/qp"]
        ):
            seen.setdefault(ch.topic, msg)
    assert list(seen["/qp/plant"].contact_forces) == contact_lambda(0).tolist()
    assert list(seen["/qp/controllers/qp"].contact_forces) == contact_lambda(0, 1.2).tolist()
    assert seen["/qp/controllers/qp"].cone_violation == 0.0
    for topic in ("/ideal/plant", "/ideal/controllers/qp"):
        names = {f.name for f, _ in seen[topic].ListFields()}
        assert not names & {"contact_forces", "cone_violation"}, topic


def test_runs_without_contacts_are_unchanged(tmp_path, monkeypatch):
    """Without contacts every message is byte for byte what the schema without the contact
    fields gives, and such an old-style file reads with the new reader."""
    from google.protobuf import descriptor_pb2

    from wbc.logs import schema as records_schema

    a = write_recording(tmp_path / "new.mcap", runs=("qp",), steps=50)
    fds = descriptor_pb2.FileDescriptorSet.FromString(records_schema.FILE_DESCRIPTOR_SET)
    for m in fds.file[0].message_type:
        keep = [f for f in m.field if f.name not in ("contact_forces", "cone_violation")]
        del m.field[:]
        m.field.extend(keep)
    old_fds = fds.SerializeToString(deterministic=True)
    grow = len(records_schema.FILE_DESCRIPTOR_SET) - len(old_fds)
    monkeypatch.setattr(records_schema, "FILE_DESCRIPTOR_SET", old_fds)
    b = write_recording(tmp_path / "old.mcap", runs=("qp",), steps=50)
    ra, rb = read_recording(a), read_recording(b)
    assert grow > 0
    # every message is byte for byte the same: runs without contacts cost nothing more
    from mcap.reader import make_reader

    def messages(p):
        with open(p, "rb") as fh:
            return [
                (ch.topic, m.log_time, m.sequence, bytes(m.data))
                for _, ch, m in make_reader(fh).iter_messages()
            ]

    ma, mb = messages(a), messages(b)
    assert len(ma) == 1 + 50 * 6 and ma == mb
    assert a.stat().st_size - b.stat().st_size < 4 * grow  # the schema records only
    # an old-style file reads with the new reader: empty contacts, zero violations
    run = rb.runs["qp"]
    assert run.contacts == [] and run.plant["contact_forces"].shape == (50, 0)
    assert run.controllers["ideal"]["contact_forces"].shape == (50, 0)
    np.testing.assert_array_equal(run.controllers["ideal"]["cone_violation"], np.zeros(50))
    for key in ("q", "v", "momentum"):
        np.testing.assert_array_equal(ra.runs["qp"].plant[key], run.plant[key])
    np.testing.assert_array_equal(ra.runs["qp"].controllers["qp"]["tau"], run.controllers["qp"]["tau"])


@pytest.mark.parametrize(
    "contacts, match",
    [
        ([("a", 4)], "dim must be 3"),
        ([("a", 3), ("a", 6)], "duplicate contact"),
        ([("a", 3, -0.5)], "friction must be a positive"),
        ([("", 3)], "non-empty"),
        ("a", "sequence"),
        ([("a",)], "a contact is"),
    ],
)
def test_bad_contacts_are_refused(tmp_path, contacts, match):
    with Recorder(tmp_path / "bad.mcap", urdf_text=chain_urdf(), metadata={}) as rec:
        with pytest.raises(InvalidInputError, match=match):
            rec.begin_run("qp", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS, contacts=contacts)


def test_contact_forces_of_the_wrong_size_are_refused_and_the_file_stays_readable(tmp_path):
    path = tmp_path / "c.mcap"
    with Recorder(path, urdf_text=chain_urdf(), metadata={}) as rec:
        rec.begin_run("qp", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS, contacts=CONTACTS)
        rec.begin_run("free", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS)
        vals = step_values(0, 0)
        vals["plant"].contact_forces = np.zeros(6)
        with pytest.raises(InvalidInputError, match="9 rows"):
            rec.write_step("qp", 0.0, **vals)
        vals = step_values(0, 0)
        vals["controllers"][1].contact_forces = np.zeros(9)
        with pytest.raises(InvalidInputError, match="without contacts"):
            rec.write_step("free", 0.0, **vals)
        vals["controllers"][1].contact_forces = np.zeros(9)
        vals["controllers"][1].cone_violation = "0.5"
        with pytest.raises(InvalidInputError, match="must be a number"):
            rec.write_step("qp", 0.0, **vals)
        vals = step_values(0, 0)
        rec.write_step("qp", 0.0, **vals)  # contact forces are optional
        vals = step_values(0, 1)
        vals["controllers"][2].contact_forces = np.ones(9)
        vals["controllers"][2].cone_violation = float("nan")  # unknown (a plant before its step)
        rec.write_step("qp", 1e-3, **vals)
    run = read_recording(path).runs["qp"]
    assert run.n_steps == 2 and np.isnan(run.plant["contact_forces"]).all()
    lam = run.controllers[CONTROLLERS[2]]["contact_forces"]
    assert np.isnan(lam[0]).all() and (lam[1] == 1).all()
    assert run.controllers[CONTROLLERS[2]]["cone_violation"][0] == 0
    assert np.isnan(run.controllers[CONTROLLERS[2]]["cone_violation"][1])


def test_inspect_shows_the_contacts(tmp_path):
    from wbc.logs.inspect import inspect_recording

    text = inspect_recording(write_contact_recording(tmp_path / "c.mcap", steps=3))
    line = next(x for x in text.splitlines() if "contacts:" in x and "l_sole" in x)
    assert "l_sole (6 rows, μ = 0.7)" in line and "r_hand (3 rows)" in line
    assert "9 rows" in line


@pytest.mark.parametrize(
    "bad",
    [
        "[1, 2",
        '{"frame": "a"}',
        '[{"frame": "a", "dim": 4}]',
        '[{"frame": "a", "dim": 3, "friction": "x"}]',
        "[" * 5000,
    ],
)
def test_malformed_contacts_metadata_is_a_clear_error(tmp_path, bad):
    from wbc.logs.inspect import inspect_recording

    path = tmp_path / "bad.mcap"
    with Recorder(path, urdf_text=chain_urdf(), metadata={"run/qp/contacts": {"contacts": bad}}) as rec:
        rec.begin_run("qp", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS)
        rec.write_step("qp", 0.0, **step_values(0, 0))
    with pytest.raises(InvalidRecordingError, match="contacts metadata is malformed"):
        read_recording(path)
    text = inspect_recording(path)  # inspect still describes the file
    assert "qp: 1 steps" in text


def test_a_ctrl_c_during_close_is_delivered_after_the_file_is_final(tmp_path):
    """SIGINT between the summaries of two runs in close(): the file is still finalized (both
    summaries, the footer) before it gets its name, and the KeyboardInterrupt comes after."""
    import os
    import signal

    out = tmp_path / "r.mcap"
    rec = Recorder(out, urdf_text=chain_urdf(4), metadata={})
    for run in ("a", "b"):
        rec.begin_run(run, joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS)
        for k in range(50):
            rec.write_step(run, k * 1e-3, **step_values(0, k))
    end_run = rec._end_run

    def end_run_then_ctrl_c(*args, **kwargs):
        end_run(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGINT)

    rec._end_run = end_run_then_ctrl_c
    with pytest.raises(KeyboardInterrupt):
        rec.close()
    assert out.exists() and not rec.partial_path.exists()
    r = read_recording(out)
    assert r.complete and set(r.runs) == {"a", "b"}
    assert all(x.summary.get("wbc.completed") == "false" for x in r.runs.values())


def test_an_unexpected_error_in_close_leaves_the_data_under_the_partial_name(tmp_path):
    out = tmp_path / "r.mcap"
    rec = Recorder(out, urdf_text=chain_urdf(4), metadata={})
    rec.begin_run("a", joint_names=["j1", "j2", "j3"], controllers=CONTROLLERS)
    rec.write_step("a", 0.0, **step_values(0, 0))

    def finish():
        raise RuntimeError("not an OSError")

    rec._writer.finish = finish
    with pytest.raises(RuntimeError, match="not an OSError"):
        rec.close()
    assert not out.exists() and rec.partial_path.exists()  # never half-written under its name
