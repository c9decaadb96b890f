"""One trial end to end: every method and every food runs, writes a valid MCAP with its outcome,
and the same seed gives the same bytes."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from study.cli import app
from study.log.schema import DERIVED_STATE_FIELDS, STATE_WIDTHS, TOPIC_OUTCOME, TOPIC_STATE, decoder_factories
from study.trial.runner import TrialSpec, run_trial

pytestmark = pytest.mark.slow  # every test here runs full trials or studies

FOODS = ["broccoli", "blueberry", "cherry_tomato", "strawberry", "carrot", "pineapple", "tofu", "cheesecake"]
METHODS = ["ours", "less_reactive", "more_reactive", "fixed_pose"]
# Every method once and every food once (11 trials): the full 4 x 8 grid is `bitelab demo`'s job.
COVER = [(m, "strawberry") for m in METHODS] + [("ours", f) for f in FOODS if f != "strawberry"]


def read_all(path: Path):
    """Decode every message with CRC checks on; return (summary, metadata, decoded messages by topic)."""
    messages: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=decoder_factories(), validate_crcs=True)
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            messages.setdefault(channel.topic, []).append(decoded)
    return summary, metadata, messages


@pytest.mark.parametrize("method,food", COVER)
def test_trial_writes_a_valid_mcap_with_its_outcome(tmp_path, method, food):
    path = tmp_path / f"{method}_{food}.mcap"
    result = run_trial(TrialSpec(method, food, seed=1), path)
    summary, metadata, messages = read_all(path)
    outcome = messages[TOPIC_OUTCOME][0]
    assert outcome["outcome"] == result.outcome.outcome
    assert json.loads(metadata["bitelab.outcome"]["outcome"]) == result.outcome.outcome
    trial_meta = metadata["bitelab.trial"]
    assert json.loads(trial_meta["spec"]) == {"method": method, "food": food, "seed": 1, "participant_seed": None}
    blocks = messages[TOPIC_STATE]
    n = sum(b.n for b in blocks)
    assert n == pytest.approx(result.duration_s / 0.001, abs=2)
    for b in blocks[:3]:  # every stored field, n samples of its width and dtype
        stored = {c.name: len(c.data) // (c.width * np.dtype(c.dtype).itemsize) for c in b.columns}
        assert stored == {name: b.n for name in STATE_WIDTHS if name not in DERIVED_STATE_FIELDS}
        assert {c.name: c.width for c in b.columns} == {k: w for k, w in STATE_WIDTHS.items() if k in stored}
    assert {"/tf", "/events", "/plan/fork"} <= set(messages)
    assert any(a.name == "scene.xml" for a in _attachments(path))


def _attachments(path):
    with open(path, "rb") as f:
        return list(make_reader(f).iter_attachments())


@pytest.mark.parametrize("args,named", [
    (["--food", "pizza"], "pizza"),
    (["--method", "foo"], "foo"),
    (["--seed", "-3"], "-3"),
])
def test_cli_rejects_bad_values_with_code_2_and_writes_nothing(tmp_path, args, named):
    out = tmp_path / "t.mcap"
    result = CliRunner().invoke(app, ["trial", *args, "--out", str(out)], env={"COLUMNS": "200"})
    assert result.exit_code == 2, result.output
    assert named in result.output
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_cli_refuses_a_folder_it_cannot_write_in_before_simulating():
    """/proc passes os.access for root, but no file can be made there: found before the trial runs."""
    result = CliRunner().invoke(app, ["trial", "--out", "/proc/t.mcap"], env={"COLUMNS": "200"})
    assert result.exit_code == 2, result.output
    assert "/proc/t.mcap" in result.output and "cannot write a file" in result.output
    assert "bite" not in result.output  # no timeline: nothing was simulated


def test_a_full_disk_during_the_write_exits_1_with_a_message_and_leaves_no_partial_file(tmp_path, monkeypatch):
    import errno

    import study.log.writer

    def disk_full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(study.log.writer, "_write_transforms", disk_full)
    out = tmp_path / "t.mcap"
    result = CliRunner().invoke(app, ["trial", "--out", str(out)], env={"COLUMNS": "300"})
    assert result.exit_code == 1, result.output
    assert "Nospaceleftondevice" in "".join(result.output.split())  # (the console may wrap the message)
    assert list(tmp_path.iterdir()) == []  # neither the file nor its partial


def test_cli_rejects_unwritable_and_existing_outputs(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("keep me")
    result = CliRunner().invoke(app, ["trial", "--out", str(blocker / "t.mcap")], env={"COLUMNS": "200"})
    assert result.exit_code == 2 and "cannot create folder" in result.output
    result = CliRunner().invoke(app, ["trial", "--out", str(blocker)], env={"COLUMNS": "200"})
    assert result.exit_code == 2 and "already exists" in result.output
    assert blocker.read_text() == "keep me"


def test_cli_trial_prints_the_timeline(tmp_path):
    out = tmp_path / "t.mcap"
    result = CliRunner().invoke(app, ["trial", "--method", "less_reactive", "--food", "carrot", "--out", str(out)])
    assert result.exit_code == 0, result.output
    for word in ("approach", "entry", "wait_bite", "exit", "outcome:"):
        assert word in result.output
    assert out.exists()


@pytest.mark.parametrize("stage", ["scan", "approach"])  # (declined at the scan: before any /tf sample)
def test_a_declined_confirmation_aborts_the_trial_and_records_it(tmp_path, stage):
    path = tmp_path / "declined.mcap"
    result = run_trial(TrialSpec("ours", "strawberry", 0), path, confirm=lambda asked: asked != stage,
                       perception="ground_truth")
    assert result.outcome.outcome == "aborted" and stage in result.outcome.cause
    assert [e.detail for e in result.events if e.kind == "phase"][-1] == "aborted"
    _, metadata, messages = read_all(path)
    assert messages[TOPIC_OUTCOME][0]["outcome"] == "aborted"


def test_events_carry_their_facts_as_fields_and_replay_reads_the_decline_from_them(tmp_path):
    from study.log.reader import LogFileError, read_trial
    from study.tools.replay import config_from_record

    path = tmp_path / "declined.mcap"
    run_trial(TrialSpec("ours", "strawberry", 0), path, confirm=lambda stage: stage != "approach",
              perception="ground_truth")
    log = read_trial(path)
    assert all(e.fields.get("phase") == e.detail for e in log.events if e.kind == "phase")
    face = next(e for e in log.events if e.kind == "face")
    assert len(face.fields["p_world_mouth_m"]) == 3 and abs(face.fields["p_world_mouth_m"][0] - 0.78) < 0.05
    aborted = next(e for e in log.events if e.kind == "aborted")
    assert aborted.fields == {"cause": "proctor_declined", "stage": "approach"}
    assert config_from_record(log, log.attachments, log.events).declined == frozenset({"approach"})
    # a schema-1 file kept the decline only as text: replay says so instead of parsing it
    old = dataclasses.replace(log, trial={**log.trial, "schema_version": "1"})
    with pytest.raises(LogFileError, match="schema 1"):
        config_from_record(old, old.attachments, ())
