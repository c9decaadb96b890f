"""The trial log's format (docs/log-format.md): what is written reads back the same, every channel
decodes with the mcap reader and its own schema, rerun decodes the viewer channels on its own,
bad files give a LogFileError naming the file, and head tracks load from CSV and MCAP."""

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from sim.head_track import HeadTrack, HeadTrackError, track_from_function
from sim.person import Person, PersonParams
from study.cli import app
from study.log.reader import (REQUIRED_TRIAL_KEYS, LogFileError, point_cloud_array, read_state, read_trial,
                              read_trial_info)
from controller.wrench_estimation import external_wrench_world
from study.log.schema import (DERIVED_STATE_FIELDS, LEGACY_STATE_FIELDS, STATE_DTYPES, STATE_FIELDS, TOPIC_STATE,
                              StateBlock, decoder_factories)
from study.log.protobuf_wire import encode_frame_transforms
from study.log.writer import STATE_COLUMNS, BodyPoses, StateBuffer, Writer, write_trial_mcap
from study.log.state_coding import decode_column, encode_column, encode_column_blocks
from study.trial.runner import TF_BODIES, TrialSpec, run_trial

DOC = Path(__file__).resolve().parents[1] / "docs" / "log-format.md"
RERUN = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
# Schema of each channel a bitelab trial writes (a channel that is absent is fine: perception channels
# exist only when a trial captured images).
SCHEMAS = {
    "/controller/state": ("bitelab.StateColumns", "protobuf"),
    "/tf": ("foxglove.FrameTransforms", "protobuf"),
    "/plan/fork": ("foxglove.PosesInFrame", "protobuf"),
    "/events": ("foxglove.Log", "protobuf"),
    "/events/fields": ("bitelab.EventFields", "jsonschema"),
    "/outcome": ("bitelab.Outcome", "jsonschema"),
    "/camera/wrist/image": ("foxglove.CompressedImage", "protobuf"),
    "/camera/scan/image": ("foxglove.CompressedImage", "protobuf"),
    "/scan/points": ("foxglove.PointCloud", "protobuf"),
    "/scan/result": ("bitelab.ScanResult", "jsonschema"),
    "/face/detection": ("bitelab.FaceDetection", "jsonschema"),
    "/scene": ("foxglove.SceneUpdate", "protobuf"),
    "/bodies/<body>": ("foxglove.PointCloud", "protobuf"),  # one topic per /tf body
}
ALWAYS = ("/controller/state", "/tf", "/plan/fork", "/events", "/events/fields", "/outcome", "/scene")


def _schema_key(topic: str) -> str:
    return "/bodies/<body>" if topic.startswith("/bodies/") else topic


@pytest.fixture(scope="module")
def trial_file(tmp_path_factory) -> Path:
    """One recorded trial with camera perception (images, point cloud, face detection)."""
    path = tmp_path_factory.mktemp("log") / "ours_strawberry_seed0.mcap"
    run_trial(TrialSpec("ours", "strawberry", 0), path, perception="camera")
    return path


# ------------------------------------------------------------------------------------------- round trip


def _trial_record() -> dict:
    record = {k: {} for k in REQUIRED_TRIAL_KEYS}
    record.update(schema_version="1", spec={"method": "ours", "food": "tofu", "seed": 3, "participant_seed": None},
                  phases=["confirm_scan", "scan_move"], timestep_s=0.001)
    return record


def _unit_quaternions(rng, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_write_then_read_gives_back_the_same_arrays(tmp_path):
    rng = np.random.default_rng(5)
    buf = StateBuffer(capacity=64)  # small: the buffer grows while it is filled
    n = 2345  # two full blocks of 1000 ticks and a partial one
    quat_fork = _unit_quaternions(rng, n)
    for i in range(n):
        cols, k = buf.next_row()
        for name, typ, width, _ in STATE_FIELDS:
            if name == "t_s":
                cols[name][k] = i * 1e-3
            elif typ == "uint32":
                cols[name][k] = rng.integers(0, 2, width)
            elif name in ("ft_bias", "payload_mass_kg"):  # estimates that change at a tare
                cols[name][k] = (i // 700 + 1) * 0.01 * np.arange(1, width + 1)
            else:
                cols[name][k] = rng.normal(0, 3, width)
        cols["quat_fork_wxyz"][k] = quat_fork[i]
        buf.commit()
    # the wrench as the controller computes it: from the float64 reading, with the estimates before the tick's turn
    rows = {name: buf.rows[:n, a:b] for name, (a, b) in STATE_COLUMNS.items()}
    before = np.maximum(np.arange(n) - 1, 0)
    rows["wrench_ext_world"][:] = external_wrench_world(
        rows["ft_raw"], rows["ft_bias"][before], Rotation.from_quat(rows["quat_fork_wxyz"], scalar_first=True).as_matrix(),
        rows["payload_mass_kg"][before, 0])
    q = np.array([0.5, 0.5, -0.5, -0.5])
    times = np.array([0.0, 0.033, 0.066])
    body_poses = BodyPoses(("fork", "head"), times, np.array([[[t, 0.1, 0.2], [0.8, 0.0, 0.42]] for t in times]),
                           np.tile(q, (3, 2, 1)))
    plan_p, plan_q = rng.normal(size=(5, 3)), np.tile([1.0, 0, 0, 0], (5, 1))
    events = [(0.0, "phase", "confirm_scan"), (0.1, "tare", ""), (0.2, "safety_stop", "|F| = 3.20 N > 3.0 N")]
    outcome = {"outcome": "safety_stop", "cause": "end-effector force above the software limit", "duration_s": 0.256}
    path = tmp_path / "synthetic.mcap"
    write_trial_mcap(path, metadata={"bitelab.trial": _trial_record(), "bitelab.outcome": outcome}, state=buf,
                     body_poses=body_poses, plans=[(0.1, plan_p, plan_q)], events=events, outcome=outcome,
                     scene_xml="<mujoco/>")

    log = read_trial(path)
    for name, typ, width, _ in STATE_FIELDS:
        assert log.state[name].shape == (n, width)
        assert log.state[name].dtype == np.dtype(STATE_DTYPES[typ])
        if name not in DERIVED_STATE_FIELDS:
            np.testing.assert_array_equal(log.state[name], buf.column(name), err_msg=name)
    assert_derived_fields_within_float32_rounding(log.state, buf)
    for name, arr in read_state(path).items():
        np.testing.assert_array_equal(arr, log.state[name])
    assert log.trial == _trial_record()
    assert log.outcome == outcome and log.outcome_message == outcome
    assert [(round(e.t_s, 9), e.kind, e.detail) for e in log.events] == events
    assert [e.level for e in log.events] == ["INFO", "INFO", "WARNING"]
    np.testing.assert_allclose(log.plans[0].p_m, plan_p)
    np.testing.assert_allclose(log.plans[0].quat_wxyz, plan_q)
    np.testing.assert_allclose(log.frames["fork"].t_s, [0.0, 0.033, 0.066])
    np.testing.assert_allclose(log.frames["fork"].p_m[:, 0], [0.0, 0.033, 0.066])
    np.testing.assert_allclose(log.frames["head"].quat_wxyz, np.tile(q, (3, 1)))
    assert log.attachments == {"scene.xml": b"<mujoco/>"}


# ------------------------------------------------------------------------------------------- a real trial


@pytest.mark.slow
def test_a_real_trial_round_trips_every_stored_field_exactly(tmp_path, monkeypatch):
    """What the control loop recorded comes back from the file: every stored field bit for bit,
    the recomputed wrench within float32 rounding (a ground-truth trial with a tare, contact and a bite)."""
    import study.trial.runner as trial_module

    captured = {}
    write = trial_module.write_trial_mcap

    def spy(path, **kwargs):
        captured["state"] = kwargs["state"]
        return write(path, **kwargs)

    monkeypatch.setattr(trial_module, "write_trial_mcap", spy)
    path = tmp_path / "t.mcap"
    run_trial(TrialSpec("more_reactive", "carrot", 3), path, perception="ground_truth")
    buf, state = captured["state"], read_state(path)
    assert set(state) == {name for name, _, _, _ in STATE_FIELDS} and len(state["t_s"]) == buf.n > 10_000
    for name, _, _, _ in STATE_FIELDS:
        if name not in DERIVED_STATE_FIELDS:
            assert state[name].dtype == buf.column(name).dtype and state[name].tobytes() == buf.column(name).tobytes(), name
    assert len(np.unique(state["ft_bias"], axis=0)) >= 3  # tares happened, so the bias lag is exercised
    with open(path, "rb") as f:  # the F/T reading is in the file as the sensor's whole counts
        block = next(m for _, _, _, m in make_reader(f, decoder_factories=decoder_factories())
                     .iter_decoded_messages(topics=[TOPIC_STATE]))
    ft = next(c for c in block.columns if c.name == "ft_raw")
    assert ft.dtype == "<i4" and list(ft.counts_per_unit) == [16.0] * 3 + [752.0] * 3
    assert_derived_fields_within_float32_rounding(state, buf)


def test_the_docs_ten_line_reader_decodes_the_state(tmp_path):
    """docs/log-format.md's stand-alone reader (mcap, protobuf, numpy only) gives the reader's q_rad."""
    code = re.search(r"```python\n(.*?)```", DOC.read_text(), re.S).group(1)
    assert "study" not in code and "bitelab" not in code.replace("T001_ours_carrot.mcap", "")
    assert len([line for line in code.splitlines() if line.strip()]) <= 14
    rng = np.random.default_rng(8)
    buf = StateBuffer(capacity=2500)
    for i in range(2500):
        cols, k = buf.next_row()
        cols["t_s"][k] = i * 1e-3
        cols["q_rad"][k] = np.sin(i * 1e-3 + np.arange(7)) + rng.normal(0, 1e-4, 7)
        cols["quat_fork_wxyz"][k] = [1.0, 0.0, 0.0, 0.0]
        buf.commit()
    path = tmp_path / "T001_ours_carrot.mcap"
    write_trial_mcap(path, metadata={"bitelab.trial": _trial_record()}, state=buf,
                     body_poses=BodyPoses(("fork",), np.array([0.0]), np.zeros((1, 1, 3)), np.tile([1.0, 0, 0, 0], (1, 1, 1))),
                     plans=[], events=[], outcome={}, scene_xml="<mujoco/>")
    namespace: dict = {}
    exec(compile(code.replace("T001_ours_carrot.mcap", str(path)), "log-format.md", "exec"), namespace)
    np.testing.assert_array_equal(namespace["q_rad"], buf.column("q_rad"))


@pytest.mark.slow
def test_every_channel_decodes_with_its_schema(trial_file):
    counts: dict[str, int] = {}
    with open(trial_file, "rb") as f:
        reader = make_reader(f, decoder_factories=decoder_factories(), validate_crcs=True)
        summary = reader.get_summary()
        for schema, channel, _, decoded in reader.iter_decoded_messages():
            assert decoded is not None
            assert (schema.name, schema.encoding) == SCHEMAS[_schema_key(channel.topic)], channel.topic
            assert channel.message_encoding == ("json" if schema.encoding == "jsonschema" else "protobuf")
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    topics = {c.topic for c in summary.channels.values()}
    assert set(ALWAYS) <= topics and {_schema_key(t) for t in topics} <= set(SCHEMAS)
    assert {t for t in topics if t.startswith("/bodies/")} == {f"/bodies/{b}" for b in TF_BODIES}
    assert counts == {c.topic: summary.statistics.channel_message_counts[cid] for cid, c in summary.channels.items()}
    assert {"/camera/wrist/image", "/scan/points", "/face/detection"} <= topics  # camera perception


@pytest.mark.slow
def test_the_doc_describes_every_channel_record_and_attachment(trial_file):
    doc = DOC.read_text()
    info = read_trial_info(trial_file)
    for topic, (schema, _) in SCHEMAS.items():
        assert f"`{topic}`" in doc, f"{topic} is not in {DOC.name}"
        assert schema in doc, f"{schema} is not in {DOC.name}"
    for name, _, _, _ in STATE_FIELDS:
        assert f"`{name}`" in doc, f"state field {name} is not in {DOC.name}"
    for key in info.trial:
        assert f"`{key}`" in doc, f"trial record key {key} is not in {DOC.name}"
    for name in info.attachment_names:
        assert name in doc, f"attachment {name} is not in {DOC.name}"


@pytest.mark.slow
def test_the_trial_record_holds_configuration_and_outcome(trial_file):
    info = read_trial_info(trial_file)
    assert info.spec == {"method": "ours", "food": "strawberry", "seed": 0, "participant_seed": None}
    assert info.trial["method"]["name"] == "ours" and info.trial["food"]["name"] == "strawberry"
    assert set(info.trial["person"]) == set(PersonParams.__dataclass_fields__)
    assert info.trial["controller"]["bite_force_threshold_N"] == 0.3
    assert info.trial["controller"]["safety_force_limit_N"] == 3.0
    assert info.outcome["outcome"] in ("success", "bite_failure", "drop", "imprecise", "safety_stop", "aborted")
    assert "scene.xml" in info.attachment_names


@pytest.mark.slow
def test_read_trial_gives_the_series_of_the_trial(trial_file):
    log = read_trial(trial_file)
    assert log.n_ticks == pytest.approx(log.duration_s / 1e-3, abs=2)
    np.testing.assert_allclose(np.diff(log.t_s), 1e-3, atol=1e-9)
    assert set(log.phase_names()) >= {"approach", "entry", "wait_bite", "exit"}
    assert log.outcome_message["outcome"] == log.outcome["outcome"]
    tf = log.frames["fork"]
    assert tf.parent == "world" and 25 < len(tf.t_s) / log.duration_s < 35  # ~30 Hz
    assert any(e.kind == "phase" for e in log.events) and log.plans
    cloud = log.messages["/scan/points"][0]
    result = log.messages["/scan/result"][0].message
    assert point_cloud_array(cloud.message).shape == (result["n_points"], 3)
    face = log.messages["/face/detection"][0].message
    assert len(face["face_box_px"]) == 4 and np.asarray(face["landmarks_px"]).shape == (68, 2)


@pytest.mark.skipif(RERUN is None, reason="the rerun CLI is not installed")
@pytest.mark.slow
def test_rerun_decodes_transforms_and_images_on_its_own(trial_file, tmp_path):
    """`rerun TRIAL.mcap` with no help from bitelab: its MCAP importer turns /tf into transforms and
    the camera channels into images (checked through `rerun mcap convert`, the same importer)."""
    rrd = tmp_path / "plain.rrd"
    convert = subprocess.run([RERUN, "mcap", "convert", str(trial_file), "-o", str(rrd)], capture_output=True, text=True)
    assert convert.returncode == 0, convert.stderr
    printed = subprocess.run([RERUN, "rrd", "print", str(rrd)], capture_output=True, text=True).stdout
    chunks = [line for line in printed.splitlines() if line.startswith("Chunk(")]
    assert any("/tf " in c and "Transform3D:translation" in c for c in chunks)
    assert any("/camera/wrist/image " in c and "EncodedImage" in c for c in chunks)
    assert any("/scan/points " in c and "Points3D:positions" in c for c in chunks)
    assert any("/events " in c and "TextLog" in c for c in chunks)
    # every body's surface, as coloured points in the body's own frame (which /tf moves)
    table = subprocess.run([RERUN, "rrd", "print", "-vvv", str(rrd)], capture_output=True, text=True).stdout
    blocks = ["Chunk(" + b for b in table.split("\nChunk(")[1:]]
    for body in TF_BODIES:
        mine = [b for b in blocks if f" - /bodies/{body} " in b.splitlines()[0] and "Points3D:positions" in b]
        assert len(mine) == 1, body
        assert f"[{body}]" in mine[0] and "Points3D:colors" in mine[0] and "[[" in mine[0], body
    verify = subprocess.run([RERUN, "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stdout + verify.stderr  # e.g. an unset sub-message decodes as null
    # log times are the trial's own clock: converted as durations they read as seconds from its start
    seconds = tmp_path / "seconds.rrd"
    convert = subprocess.run([RERUN, "mcap", "convert", str(trial_file), "--timeline-type", "duration", "-o", str(seconds)],
                             capture_output=True, text=True)
    assert convert.returncode == 0, convert.stderr
    assert "1970-01-01" in table  # (as Unix time, which the plain conversion assumes)
    printed = subprocess.run([RERUN, "rrd", "print", "-vvv", str(seconds)], capture_output=True, text=True)
    assert printed.returncode == 0 and "/bodies/food" in printed.stdout and "1970-01-01" not in printed.stdout


# ------------------------------------------------------------------------------------------- bad files


def _no_trial_record(path: Path) -> None:
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("something.else", {"a": "1"})
        w.finish()


def _bad_json_record(path: Path) -> None:
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("bitelab.trial", {k: json.dumps(v) for k, v in _trial_record().items()} | {"spec": "{oops"})
        w.finish()


def _zeroed(data: bytes, at: int, n: int = 2000) -> bytes:
    return data[:at] + bytes(n) + data[at + n:]


def _attachment_offset(data: bytes) -> int:
    import io

    return make_reader(io.BytesIO(data)).get_summary().attachment_indexes[0].offset


BAD_FILES = {
    "missing": (lambda data, p: None, "no such file"),
    "empty": (lambda data, p: p.write_bytes(b""), "empty"),
    "not_mcap": (lambda data, p: p.write_bytes(b"time,x,y\n0,1,2\n" * 20), "not an MCAP file"),
    "truncated_half": (lambda data, p: p.write_bytes(data[: len(data) // 2]), "truncated"),
    "truncated_tail": (lambda data, p: p.write_bytes(data[:-10]), "truncated"),
    "corrupt_chunk": (lambda data, p: p.write_bytes(_zeroed(data, len(data) // 2)), "corrupt"),
    "corrupt_attachment": (lambda data, p: p.write_bytes(_zeroed(data, _attachment_offset(data) + 200, 64)),
                           "corrupt"),
    "no_trial_record": (lambda data, p: _no_trial_record(p), "not a bitelab trial log"),
    "bad_json_record": (lambda data, p: _bad_json_record(p), "is not JSON"),
}


@pytest.fixture(scope="module")
def trial_bytes(trial_file) -> bytes:
    return trial_file.read_bytes()


@pytest.mark.parametrize("kind", sorted(BAD_FILES))
@pytest.mark.slow
def test_a_bad_file_gives_a_clear_error_naming_it(tmp_path, trial_bytes, kind):
    make, says = BAD_FILES[kind]
    path = tmp_path / f"{kind}.mcap"
    make(trial_bytes, path)
    with pytest.raises(LogFileError) as e:
        read_trial(path)
    assert str(e.value).startswith(str(path)) and says in str(e.value)
    with pytest.raises(LogFileError):  # the cheaper readers fail as clearly
        {"corrupt_chunk": read_state, "corrupt_attachment": read_trial}.get(kind, read_trial_info)(path)


@pytest.mark.parametrize("kind", ["truncated_half", "corrupt_chunk", "corrupt_attachment", "not_mcap", "missing"])
@pytest.mark.parametrize("command", ["inspect", "replay"])
@pytest.mark.slow
def test_cli_names_a_bad_file_with_code_2_and_no_traceback(tmp_path, trial_bytes, kind, command):
    make, says = BAD_FILES[kind]
    path = tmp_path / f"{kind}.mcap"
    make(trial_bytes, path)
    out = tmp_path / "out.rrd"
    args = [command, str(path)] + (["--save", str(out)] if command == "inspect" else [])
    result = CliRunner().invoke(app, args, env={"COLUMNS": "300"})
    text = re.sub(r"\s+", "", result.output)
    assert result.exit_code == 2, result.output
    assert re.sub(r"\s+", "", str(path)) in text and says.replace(" ", "") in text
    assert "Traceback" not in result.output and result.exception is None or isinstance(result.exception, SystemExit)
    assert not out.exists()


# ------------------------------------------------------------------------------------------- head tracks


def test_head_track_from_csv_interpolates_and_holds_its_ends(tmp_path):
    csv = tmp_path / "head.csv"
    csv.write_text("# a face tracker, mouth offsets from rest (m)\nt_s,x_m,y_m,z_m\n0.0,0,0,0\n1.0,0.01,0,0\n"
                   "2.0,0.01,-0.004,0.002\n")
    track = HeadTrack.from_csv(csv)
    np.testing.assert_allclose(track.sway_m(0.5), [0.005, 0, 0])
    np.testing.assert_allclose(track.sway_m(1.5), [0.01, -0.002, 0.001])
    np.testing.assert_allclose(track.sway_m(-1.0), [0, 0, 0])
    np.testing.assert_allclose(track.sway_m(30.0), [0.01, -0.004, 0.002])
    again = HeadTrack.from_csv_text(track.to_csv())
    np.testing.assert_array_equal(again.offset_m, track.offset_m)
    np.testing.assert_array_equal(again.t_s, track.t_s)


def test_head_track_is_a_drop_in_for_the_persons_sway():
    params = PersonParams.draw(np.random.default_rng(0))
    person = Person(params)
    track = track_from_function(person.sway_m, 20.0, rate_hz=200.0)
    for t in np.linspace(0.0, 20.0, 57):
        np.testing.assert_allclose(track.sway_m(t), person.sway_m(t), atol=2e-5)  # 200 Hz samples of a < 0.5 Hz sway


def test_head_track_from_mcap_poses(tmp_path):
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
    from mcap_protobuf.writer import Writer

    path = tmp_path / "tracker.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        for k in range(5):
            t_ns = 1_700_000_000_000_000_000 + k * 100_000_000  # a real tracker's wall-clock stamps, 10 Hz
            msg = PoseInFrame(frame_id="mouth_rest")
            msg.timestamp.FromNanoseconds(t_ns)
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = 0.001 * k, 0.0, 0.5 + 0.002 * k
            msg.pose.orientation.w = 1.0
            w.write_message("/face/mouth_pose", msg, log_time=t_ns, publish_time=t_ns)
            tfs = FrameTransforms(transforms=[FrameTransform(parent_frame_id="cam", child_frame_id="mouth"),
                                              FrameTransform(parent_frame_id="cam", child_frame_id="nose")])
            tfs.transforms[0].timestamp.FromNanoseconds(t_ns)
            tfs.transforms[0].translation.x = -0.001 * k
            tfs.transforms[0].rotation.w = 1.0
            w.write_message("/tf", tfs, log_time=t_ns, publish_time=t_ns)
        w.finish()
    track = HeadTrack.from_mcap(path, "/face/mouth_pose", subtract_first=True)
    np.testing.assert_allclose(track.t_s, [0.0, 0.1, 0.2, 0.3, 0.4], atol=1e-9)
    np.testing.assert_allclose(track.sway_m(0.25), [0.0025, 0.0, 0.005], atol=1e-12)
    np.testing.assert_allclose(track.quat_wxyz_at(0.25), [1, 0, 0, 0])
    tf_track = HeadTrack.load(f"{path}:/tf:mouth")
    np.testing.assert_allclose(tf_track.sway_m(0.4), [-0.004, 0, 0], atol=1e-12)
    with pytest.raises(HeadTrackError, match="several child frames"):
        HeadTrack.from_mcap(path, "/tf")
    with pytest.raises(HeadTrackError, match="no topic '/nope'"):
        HeadTrack.from_mcap(path, "/nope")


@pytest.mark.parametrize("text,says", [
    ("t_s,x_m,y_m\n0,0,0\n", "lacks column 'z_m'"),
    ("t_s,x_m,y_m,z_m\n0,0,0,0\n0,0.01,0,0\n", "increase strictly"),
    ("t_s,x_m,y_m,z_m\n0,0,0,0\n1,12,0,0\n", "more than 0.2 m"),
    ("t_s,x_m,y_m,z_m\n0,0,0,0\n1,a,0,0\n", ":3: cannot read"),
    ("t_s,x_m,y_m,z_m,qw\n0,0,0,0,1\n", "qw, qx, qy, qz"),
    ("# only a comment\n", "empty CSV"),
])
def test_a_bad_head_track_names_the_file_and_the_problem(tmp_path, text, says):
    path = tmp_path / "track.csv"
    path.write_text(text)
    with pytest.raises(HeadTrackError) as e:
        HeadTrack.from_csv(path)
    assert str(e.value).startswith(str(path)) and says in str(e.value)


def assert_derived_fields_within_float32_rounding(state: dict, buf: StateBuffer) -> None:
    """The recomputed wrench equals the simulated one within a few float32 roundings of the values
    it is made from (the reading and the bias, each stored or held as float32) and of itself."""
    eps = float(np.finfo(np.float32).eps)
    scale = np.abs(buf.column("ft_raw").astype(float)).max(axis=0) + np.abs(buf.column("ft_bias")).max(axis=0)
    scale[:3] += 9.81 * float(np.abs(buf.column("payload_mass_kg")).max())
    np.testing.assert_allclose(state["wrench_ext_world"], buf.column("wrench_ext_world"), rtol=4 * eps,
                               atol=4 * eps * float(scale.max()))


@pytest.mark.parametrize("dtype", ["<f4", "<f8", "<u4", "<i4"])
@pytest.mark.parametrize("order", [0, 1, 2])
def test_a_column_round_trips_every_bit(dtype, order):
    rng = np.random.default_rng(order)
    if dtype == "<u4":
        values = rng.integers(0, 2**32, (500, 3), dtype=np.uint64).astype(dtype)
    elif dtype == "<i4":  # a sensor's counts, with the extremes
        values = rng.integers(-2**31, 2**31, (500, 3), dtype=np.int64).astype(dtype)
        values[7] = [-2**31, 2**31 - 1, 0]
    else:
        values = np.cumsum(rng.normal(0, 1e-3, (500, 3)), axis=0).astype(dtype)
        values[7] = [np.nan, -0.0, np.inf]
        values[8] = [np.finfo(dtype).max, np.finfo(dtype).tiny, -np.inf]
    data = encode_column(values, dtype, order)
    assert len(data) == values.nbytes
    assert encode_column(np.asfortranarray(values), dtype, order) == data  # (the writer's columns are column-major)
    back = decode_column(data, dtype, 3, order)
    assert back.dtype == np.dtype(dtype) and back.tobytes() == values.tobytes()
    with pytest.raises(ValueError, match="not a whole number"):
        decode_column(data[:-1], dtype, 3, order)
    with pytest.raises(ValueError, match="is not one of"):
        decode_column(data, "<u2", 3, order)
    with pytest.raises(ValueError, match="is not one of"):
        decode_column(data, dtype, 3, 3)


@pytest.mark.parametrize("dtype", ["<f4", "<f8", "<u4", "<i4"])
@pytest.mark.parametrize("order", [0, 1, 2])
def test_blocks_coded_in_one_pass_are_each_blocks_own_column(dtype, order):
    """The writer codes a field's state blocks together; each must be the bytes of that block alone
    (its differences start from zero), and a block that decodes gives back its rows."""
    rng = np.random.default_rng(7 + order)
    values = (np.cumsum(rng.normal(0, 1e3, (1234, 5)), axis=0) % 2**31).astype(dtype)
    blocks = encode_column_blocks(values, dtype, order, 500)
    assert [len(b) for b in blocks] == [500 * 5 * np.dtype(dtype).itemsize] * 2 + [234 * 5 * np.dtype(dtype).itemsize]
    for i, coded in enumerate(blocks):
        rows = values[500 * i:500 * (i + 1)]
        assert coded == encode_column(rows, dtype, order)
        assert decode_column(coded, dtype, 5, order).tobytes() == rows.tobytes()
    assert encode_column_blocks(values[:0], dtype, order, 500) == [] and encode_column(values[:0], dtype, order) == b""


@pytest.mark.parametrize("damage", ["width", "dtype", "repeated", "counts"])
def test_a_column_that_does_not_fit_its_field_is_refused(tmp_path, damage):
    from study.log.schema import StateColumns

    block = StateColumns(n=2)
    for name, typ, width, _ in STATE_FIELDS:
        if name in DERIVED_STATE_FIELDS:
            continue
        dtype = STATE_DTYPES[typ]
        block.columns.add(name=name, dtype=dtype, width=width, delta_order=1,
                          data=encode_column(np.zeros((2, width), dtype=dtype), dtype, 1))
    q = next(c for c in block.columns if c.name == "q_rad")
    if damage == "width":
        q.width, q.data = 6, encode_column(np.zeros((2, 6), dtype="<f4"), "<f4", 1)
    elif damage == "dtype":
        q.dtype, q.data = "<f8", encode_column(np.zeros((2, 7)), "<f8", 1)
    elif damage == "repeated":
        block.columns.append(q)
    else:
        q.counts_per_unit.append(16.0)
    path = tmp_path / "bad.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.add_metadata("bitelab.trial", {k: json.dumps(v) for k, v in {**_trial_record(), "schema_version": "3"}.items()})
        w.write_message(TOPIC_STATE, block, log_time=0, publish_time=0)
        w.finish()
    with pytest.raises(LogFileError, match=r"bad\.mcap: /controller/state block 0 is corrupt: column 'q_rad'"):
        read_state(path)


def test_smooth_signals_shrink_under_the_coding():
    """The coding's point: a smooth float32 signal compresses to a fraction of its plain bytes."""
    import zstandard

    t = np.arange(5000) * 1e-3
    values = np.stack([0.3 * np.sin(2 * np.pi * 0.5 * t), 0.1 * t], axis=1).astype("<f4")
    plain = len(zstandard.ZstdCompressor().compress(values.tobytes()))
    coded = len(zstandard.ZstdCompressor().compress(encode_column(values, "<f4", 2)))
    assert coded < 0.5 * plain, (coded, plain)


def test_a_schema_2_file_with_state_blocks_still_reads(tmp_path):
    """Files before schema 3 carry bitelab.StateBlock (packed fields, row-major): read as they were."""
    rng = np.random.default_rng(3)
    n = 150
    cols = {name: (rng.integers(0, 2, (n, w)) if typ == "uint32" else rng.normal(0, 1, (n, w))).astype(STATE_DTYPES[typ])
            for name, typ, w, _ in LEGACY_STATE_FIELDS}
    cols["t_s"][:, 0] = np.arange(n) * 1e-3
    path = tmp_path / "v2.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.add_metadata("bitelab.trial", {k: json.dumps(v) for k, v in {**_trial_record(), "schema_version": "2"}.items()})
        for start in range(0, n, 100):
            block = StateBlock(n=min(100, n - start))
            for name, _, _, _ in LEGACY_STATE_FIELDS:
                getattr(block, name).extend(cols[name][start:start + 100].ravel().tolist())
            w.write_message(TOPIC_STATE, block, log_time=start * 10**6, publish_time=start * 10**6)
        w.finish()
    state = read_state(path)
    assert set(state) == {name for name, _, _, _ in LEGACY_STATE_FIELDS}
    for name, values in cols.items():
        np.testing.assert_array_equal(state[name], values, err_msg=name)


def test_transforms_are_encoded_as_protobuf_would():
    rng = np.random.default_rng(2)
    # stamps of every length (none, nanos, seconds and nanos, seconds alone), messages with and without zeros
    t = np.array([0.0, 0.033, 1.5, 12.345678, 0.0, 0.066, 3.0, 150.0, 0.099])
    p = rng.normal(size=(len(t), 3, 3))
    q = rng.normal(size=(len(t), 3, 4))
    p[1, 0, 2] = 0.0  # zeros (left out of proto3) and a negative zero (kept)
    q[2, 1, :] = [1.0, 0.0, 0.0, -0.0]
    p[8, 2, :] = 0.0
    long_name = "a_frame_whose_name_makes_its_payload_need_two_length_bytes" * 2  # (encoded frame by frame)
    for names in [("link1", "fork", "head"), ("link1", long_name, "head")]:
        _assert_transforms_encoded_as_protobuf(t, names, p, q)
    _assert_transforms_encoded_as_protobuf(t[:0], names, p[:0], q[:0])  # no sample (a trial declined at once)
    _assert_transforms_encoded_as_protobuf(t, (), p[:, :0], q[:, :0])  # no body


def _assert_transforms_encoded_as_protobuf(t, names, p, q):
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from google.protobuf.timestamp_pb2 import Timestamp

    messages = encode_frame_transforms(t, "world", names, p, q)
    assert len(messages) == len(t)
    for m, data in enumerate(messages):
        ns = int(round(t[m] * 1e9))
        msg = FrameTransforms()
        for k, name in enumerate(names):
            tf = msg.transforms.add(timestamp=Timestamp(seconds=ns // 10**9, nanos=ns % 10**9),
                                    parent_frame_id="world", child_frame_id=name)
            tf.translation.x, tf.translation.y, tf.translation.z = p[m, k]
            tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z = q[m, k]
        assert data == msg.SerializeToString(), m


@pytest.mark.parametrize("version, readable", [("1", True), ("2", True), ("3", True), ("0", False), ("4", False)])
def test_the_reader_names_a_files_log_version_and_refuses_ones_it_cannot_read(tmp_path, version, readable):
    from study.log.reader import read_trial_info

    buf = StateBuffer(capacity=4)
    for i in range(3):
        cols, k = buf.next_row()
        cols["t_s"][k] = i * 1e-3
        buf.commit()
    poses = BodyPoses(("fork",), np.array([0.0]), np.zeros((1, 1, 3)), np.tile([1.0, 0, 0, 0], (1, 1, 1)))
    outcome = {"outcome": "success", "cause": "", "duration_s": 0.002}
    path = tmp_path / f"v{version}.mcap"
    write_trial_mcap(path, metadata={"bitelab.trial": {**_trial_record(), "schema_version": version},
                                     "bitelab.outcome": outcome}, state=buf, body_poses=poses, plans=[], events=[],
                     outcome=outcome, scene_xml="<mujoco/>")
    if readable:
        assert read_trial_info(path, check_data_crc=True).trial["schema_version"] == version
    else:
        with pytest.raises(LogFileError, match=rf"{path.name}.*schema_version '{version}'.*reads \['1', '2', '3'\]"):
            read_trial_info(path, check_data_crc=True)
