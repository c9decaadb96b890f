"""`bitelab inspect` and `bitelab replay` on one recorded trial: the .rrd passes `rerun rrd verify`
and holds the views' entities (with and without the perception channels); a replay is identical;
a counterfactual keeps the person's recorded inputs while the controller differs; a divergence is
reported at its first tick and field; the live viewer hook streams a trial."""

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

import study.replay as replay_module
from sim.person import Person
from study.cli import app
from study.inspect_rerun import force_axis_range_N, inspect_trial, live_viewer
from study.log_reader import read_state, read_trial, read_trial_info
from study.log_schema import STATE_FIELDS, TOPIC_STATE, StateColumns
from study.state_coding import encode_column
from study.replay import first_divergence
from study.trial import TrialSpec, run_trial

RERUN = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
PERCEPTION_TOPICS = ("/camera/wrist/image", "/camera/scan/image", "/scan/points", "/scan/result", "/face/detection")
needs_rerun = pytest.mark.skipif(RERUN is None, reason="the rerun CLI is not installed")


@pytest.fixture(scope="module")
def trial_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("trial") / "ours_strawberry_seed2.mcap"
    run_trial(TrialSpec("ours", "strawberry", 2), path, perception="camera")
    return path


def rewrite(src: Path, dst: Path, *, drop: tuple[str, ...] = (), edit_state=None) -> None:
    """Copy an MCAP record by record, without the `drop` topics; `edit_state(columns)` may change the
    decoded state (a dict of (N, width) arrays) before it is written back in the same blocks."""
    from mcap.writer import CompressionType, Writer

    with open(src, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = list(reader.iter_metadata())
        attachments = list(reader.iter_attachments())
        messages = list(reader.iter_messages())
    columns = read_state(src) if edit_state else None
    if edit_state:
        edit_state(columns)
    with open(dst, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start()
        schema_ids = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        channel_ids = {cid: w.register_channel(c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), c.metadata)
                       for cid, c in summary.channels.items() if c.topic not in drop}
        for m in metadata:
            w.add_metadata(m.name, m.metadata)
        for a in attachments:
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        start = 0
        for _, channel, message in messages:
            if channel.topic in drop:
                continue
            data = message.data
            if columns is not None and channel.topic == TOPIC_STATE:
                block = StateColumns.FromString(data)
                for c in block.columns:  # each stored column coded again as it was, with the edited values
                    values = columns[c.name][start:start + block.n]
                    if len(c.counts_per_unit):  # a sensor's counts
                        values = np.rint(values.astype(np.float64) * np.asarray(c.counts_per_unit))
                    c.data = encode_column(values, c.dtype, c.delta_order)
                start += block.n
                data = block.SerializeToString()
            w.add_message(channel_ids[channel.id], message.log_time, data, message.publish_time, message.sequence)
        w.finish()


def _entities(rrd: Path) -> str:
    return subprocess.run([RERUN, "rrd", "print", str(rrd)], capture_output=True, text=True).stdout


# ------------------------------------------------------------------------------------------- inspect


@needs_rerun
@pytest.mark.slow
def test_inspect_save_writes_an_rrd_that_rerun_verifies(trial_file, tmp_path):
    out = tmp_path / "views" / "trial.rrd"
    result = CliRunner().invoke(app, ["inspect", str(trial_file), "--save", str(out)])
    assert result.exit_code == 0, result.output
    verify = subprocess.run([RERUN, "rrd", "verify", str(out)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stdout + verify.stderr
    printed = _entities(out)
    for entity in ("/world/bodies/fork", "/world/bodies/head/geometry", "/world/bodies/food", "/world/fork_tip",
                   "/world/mouth", "/world/target", "/world/paths/planned", "/world/paths/actual",
                   "/force/mouth", "/force/bite_threshold", "/force/safety_stop", "/phase", "/gains/kP", "/events",
                   "/world/cameras/wrist/image", "/world/cameras/wrist/image/face_box",
                   "/world/cameras/wrist/image/landmarks", "/world/fork_tip/scan/points", "/world/fork_tip/scan/bbox",
                   "/viewport"):
        assert f" - {entity} " in printed or f" - {entity}/" in printed, entity
    assert not list(out.parent.glob(".*partial"))


@needs_rerun
@pytest.mark.slow
def test_inspect_works_without_the_perception_channels(trial_file, tmp_path):
    bare = tmp_path / "bare.mcap"
    rewrite(trial_file, bare, drop=PERCEPTION_TOPICS)
    result = inspect_trial(bare, tmp_path / "bare.rrd")
    assert result.logged.wrist_view is None and result.logged.scan_cloud_view is None and result.logged.has_scene
    assert subprocess.run([RERUN, "rrd", "verify", str(tmp_path / "bare.rrd")], capture_output=True).returncode == 0
    assert " - /force/mouth " in _entities(tmp_path / "bare.rrd")


@pytest.mark.slow
def test_force_plot_is_in_the_mouth_frame(trial_file):
    from study.inspect_rerun import force_in_mouth_frame

    log = read_trial(trial_file, topics=["/events"])
    f = force_in_mouth_frame(log)
    bite = next(e for e in log.events if e.kind == "bite_detected")
    k = int(np.argmin(np.abs(log.t_s - bite.t_s)))  # the tick of the event (log times are rounded to ns)
    seen = float(bite.detail.split("=")[1].split()[0])  # "F_y = +0.31 N", in the controller's estimated mouth frame
    assert abs(seen) >= 0.295 and f[k, 1] == pytest.approx(seen, abs=0.03)  # the plot uses the true mouth frame
    np.testing.assert_allclose(np.linalg.norm(f, axis=1),
                               np.linalg.norm(log.state["wrench_ext_world"][:, :3].astype(float), axis=1), rtol=1e-5)


# ------------------------------------------------------------------------------------------- replay


@pytest.mark.slow
def test_replay_of_a_recorded_trial_is_identical(trial_file):
    result = CliRunner().invoke(app, ["replay", str(trial_file)])
    assert result.exit_code == 0, result.output
    assert "identical" in result.output and "DIVERGES" not in result.output


@pytest.mark.slow
def test_counterfactual_keeps_the_persons_recorded_inputs(trial_file, tmp_path):
    new = tmp_path / "less_reactive.mcap"
    result = CliRunner().invoke(app, ["replay", str(trial_file), "--method", "less_reactive", "--out", str(new)],
                                env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "unchanged" in result.output and "ours -> less_reactive" in result.output
    a, b = read_trial_info(trial_file), read_trial_info(new)
    # The person's exogenous inputs: the same PersonParams (its draws, sway frequencies and phases),
    # seeds, food and where it sits on the tines.
    for key in ("person", "food", "food_lateral_offset_m", "timestep_s"):
        assert a.trial[key] == b.trial[key], key
    assert {k: a.spec[k] for k in ("food", "seed", "participant_seed")} == \
           {k: b.spec[k] for k in ("food", "seed", "participant_seed")}
    assert a.trial["method"]["name"] == "ours" and b.trial["method"]["name"] == "less_reactive"
    sa, sb = read_state(trial_file), read_state(new)
    assert not np.array_equal(sa["kP"][:100], sb["kP"][:100])  # the controller differs from the first tick
    # The controller reaches the person only through what it perceives: until the fork first comes
    # near the mouth in either run, the head moves bit for bit the same (sway driven by PersonParams).
    near = [int(np.argmax(np.linalg.norm(s["p_fork_m"] - s["p_mouth_m"], axis=1) < Person.APPROACH_OPEN_DISTANCE_M))
            for s in (sa, sb)]
    k = min(near)
    assert k > 1000
    np.testing.assert_array_equal(sa["p_mouth_m"][:k], sb["p_mouth_m"][:k])
    np.testing.assert_array_equal(sa["quat_mouth_wxyz"][:k], sb["quat_mouth_wxyz"][:k])
    assert not np.array_equal(sa["p_fork_m"][:k], sb["p_fork_m"][:k])  # while the arm already moves differently


def test_first_divergence_names_the_tick_and_the_field():
    n = 50
    a = {name: np.zeros((n, w), dtype=np.float64 if t == "double" else np.float32 if t == "float" else np.uint32)
         for name, t, w, _ in STATE_FIELDS}
    a["t_s"][:, 0] = np.arange(n) * 1e-3
    a["p_food_m"][:] = np.nan  # NaN equals NaN
    b = {k: v.copy() for k, v in a.items()}
    assert first_divergence(a, b) is None
    b["tau_Nm"][30, 4] = 1.0
    b["p_fork_m"][30, 2] = 2.0  # same tick, but tau_Nm comes first in STATE_FIELDS
    b["q_rad"][40, 0] = 3.0
    d = first_divergence(a, b)
    assert (d.tick, d.field, d.column, d.replayed) == (30, "tau_Nm", 4, 1.0)
    assert d.t_s == pytest.approx(0.030)
    assert first_divergence(a, b, ignore=("tau_Nm",)).field == "p_fork_m"
    short = {k: v[:20] for k, v in a.items()}
    d = first_divergence(a, short)
    assert (d.tick, d.field) == (20, "length") and "different lengths" in d.describe()


@pytest.mark.slow
def test_replay_reports_where_a_run_diverges_with_exit_code_1(trial_file, tmp_path, monkeypatch):
    """A recorded file whose state was altered at one tick: replay (here the original file stands in
    for the re-simulation) names that tick and field and exits with 1."""
    tampered = tmp_path / "tampered.mcap"

    def edit(cols):
        cols["p_fork_m"][5000, 1] += np.float32(1e-3)

    rewrite(trial_file, tampered, edit_state=edit)
    monkeypatch.setattr(replay_module, "run_from_config", lambda config, out, method=None: shutil.copy(trial_file, out))
    result = CliRunner().invoke(app, ["replay", str(tampered)], env={"COLUMNS": "200"})
    assert result.exit_code == 1, result.output
    assert "DIVERGES" in result.output and "tick 5000" in result.output and "p_fork_m[1]" in result.output


@pytest.mark.slow
def test_replay_rejects_an_unknown_method_and_an_existing_output(trial_file, tmp_path):
    result = CliRunner().invoke(app, ["replay", str(trial_file), "--method", "spoon"], env={"COLUMNS": "200"})
    assert result.exit_code == 2 and "'spoon'" in result.output and "less_reactive" in result.output
    existing = tmp_path / "keep.mcap"
    existing.write_bytes(b"keep")
    result = CliRunner().invoke(app, ["replay", str(trial_file), "--method", "more_reactive", "--out", str(existing)],
                                env={"COLUMNS": "200"})
    assert result.exit_code == 2 and "already exists" in result.output and existing.read_bytes() == b"keep"


# ------------------------------------------------------------------------------------------- live viewer


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@needs_rerun
@pytest.mark.slow
def test_live_viewer_streams_each_trial_to_a_running_viewer(trial_file, tmp_path):
    port = _free_port()
    # Its own process group: the `rerun` entry point starts the viewer binary as a child, and both must end.
    server = subprocess.Popen([RERUN, "--serve-grpc", "--port", str(port)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        errors = []
        view = live_viewer(spawn=False, url=f"rerun+http://127.0.0.1:{port}/proxy", on_error=errors.append)
        view(trial_file)
        view(tmp_path / "missing.mcap")  # a study keeps going: the error is reported, not raised
        assert view.sent == [trial_file]
        assert len(errors) == 1 and "missing.mcap: no such file" in errors[0]
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=10)


def test_the_force_view_fits_the_signals_and_shows_the_stop_line_only_near_it():
    small = np.array([[0.1, 0.75, -0.2], [-0.05, 0.2, 0.1]])  # a gentle bite: peak 0.78 N
    lo, hi = force_axis_range_N(small, bite_N=0.3, stop_N=3.0)
    assert hi == pytest.approx(1.15 * np.linalg.norm(small[0])) and lo == pytest.approx(-1.15 * 0.3)
    assert hi < 0.35 * 3.0  # the 0.75 N signal fills most of the plot, not its bottom fifth
    near = np.array([[0.0, 2.0, 0.0]])
    assert force_axis_range_N(near, 0.3, 3.0)[1] == pytest.approx(1.15 * 3.0)  # 2 N of a 3 N stop: the line is in view
    quiet = np.zeros((3, 3))
    assert force_axis_range_N(quiet, 0.3, 3.0) == pytest.approx((-1.15 * 0.3, 1.15 * 0.3))  # the bite threshold at least
    assert np.isfinite(force_axis_range_N(np.array([[np.nan, 0.0, 0.0], [0.1, 0.1, 0.1]]), 0.3, 3.0)).all()


def test_every_phase_has_a_short_label_and_a_colour_of_its_own_kind():
    from controller.types import Phase
    from study.inspect_rerun import PHASE_STYLE

    assert set(PHASE_STYLE) == {p.value for p in Phase}
    assert all(len(label) <= 8 for label, _ in PHASE_STYLE.values())
    # moving and perceiving phases are told apart by colour even where their labels are cut off
    moving = {p: PHASE_STYLE[p][1] for p in ("scan_move", "scan", "face_move", "face_detect", "approach", "entry",
                                             "wait_bite", "exit")}
    assert len(set(moving.values())) == len(moving)
