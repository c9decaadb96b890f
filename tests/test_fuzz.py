"""Property tests (hypothesis): damaged log files are detected and named, or provably harmless;
random protocol files never produce a traceback. Fixed example budgets, derandomized (same examples
every run), in the fast tier."""

import contextlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bitelab_data import DataFileError
from study.log.reader import LogFileError, read_trial, verify_log
from study.log.schema import STATE_FIELDS
from study.session.protocol import load_protocol
from study.log.writer import BodyPoses, StateBuffer, write_trial_mcap

FUZZ = settings(max_examples=150, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def small_trial(tmp_path_factory) -> bytes:
    """A synthetic trial file of ~30 kB: 150 ticks of state, transforms, an event, the outcome, attachments."""
    rng = np.random.default_rng(11)
    buf = StateBuffer(capacity=150)
    for i in range(150):
        cols, k = buf.next_row()
        for name, typ, width, _ in STATE_FIELDS:
            cols[name][k] = i * 1e-3 if name == "t_s" else (rng.integers(0, 2, width) if typ == "uint32"
                                                            else rng.normal(0, 1, width))
        buf.commit()
    times = np.array([0.0, 0.033, 0.066])
    poses = BodyPoses(("fork",), times, rng.normal(size=(3, 1, 3)), np.tile([1.0, 0, 0, 0], (3, 1, 1)))
    trial = {"schema_version": "1", "spec": {"method": "ours", "food": "tofu", "seed": 1, "participant_seed": None},
             "phases": ["confirm_scan"], "timestep_s": 0.001, "method": {}, "food": {}, "person": {},
             "controller": {}, "perception": "ground_truth"}
    outcome = {"outcome": "success", "cause": "", "duration_s": 0.149}
    path = tmp_path_factory.mktemp("fuzz") / "small.mcap"
    write_trial_mcap(path, metadata={"bitelab.trial": trial, "bitelab.outcome": outcome}, state=buf, body_poses=poses,
                     plans=[], events=[(0.1, "tare", "")], outcome=outcome, scene_xml="<mujoco>" + "x" * 2000 + "</mujoco>",
                     attachments={"face.png": bytes(range(256)) * 4})
    return path.read_bytes()


def _content(path: Path):
    log = read_trial(path)
    return ({k: v.tobytes() for k, v in log.state.items()}, log.trial, log.outcome,
            [(e.t_s, e.kind, e.detail) for e in log.events], log.attachments)


def _detected_or_harmless(path: Path, original) -> None:
    try:
        verify_log(path)
        content = _content(path)
    except LogFileError as e:
        assert str(path) in str(e)  # named
        return
    assert content == original  # not detected: then nothing a reader gets has changed


@FUZZ
@given(data=st.data())
def test_a_flipped_byte_is_detected_or_harmless(small_trial, tmp_path, data):
    offset = data.draw(st.integers(0, len(small_trial) - 1))
    mask = data.draw(st.integers(1, 255))
    original_path = tmp_path / "original.mcap"
    original_path.write_bytes(small_trial)
    damaged = bytearray(small_trial)
    damaged[offset] ^= mask
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(damaged))
    _detected_or_harmless(path, _content(original_path))


@FUZZ
@given(data=st.data())
def test_a_truncated_or_duplicated_stretch_is_detected_or_harmless(small_trial, tmp_path, data):
    start = data.draw(st.integers(0, len(small_trial) - 1))
    original_path = tmp_path / "original.mcap"
    original_path.write_bytes(small_trial)
    path = tmp_path / "damaged.mcap"
    if data.draw(st.booleans()):
        path.write_bytes(small_trial[:start])
        with pytest.raises(LogFileError):  # a cut file never passes
            verify_log(path)
        return
    length = data.draw(st.integers(1, 64))
    path.write_bytes(small_trial[:start] + small_trial[start:start + length] + small_trial[start:])
    _detected_or_harmless(path, _content(original_path))


@FUZZ
@given(text=st.one_of(st.text(max_size=300), st.binary(max_size=300).map(lambda b: b.decode("latin-1")),
                      st.sampled_from(["[study]\nparticipants = 3\n", "[study]\nparticipants = -1\nfoods_per_participant = 1\n",
                                       "[study\n", "x = 1\n[[questionnaire]]\n"])),
       raw=st.booleans())
def test_a_random_protocol_file_is_accepted_or_refused_with_a_message(tmp_path, text, raw):
    path = tmp_path / "protocol.toml"
    path.write_bytes(text.encode("latin-1", errors="replace") if raw else text.encode("utf-8", errors="surrogatepass"))
    try:
        load_protocol(path)
    except DataFileError as e:
        assert str(path) in str(e) or "protocol" in str(e).lower() or "study" in str(e).lower()


@settings(max_examples=40, deadline=None, derandomize=True)
@given(participants=st.one_of(st.integers(-5, 30), st.sampled_from([0, 999, 10_000, 10 ** 9]), st.text(max_size=6)),
       seed=st.one_of(st.integers(-(2 ** 70), 2 ** 70), st.text(max_size=6)))
def test_random_plan_arguments_are_planned_or_refused_without_a_traceback(participants, seed):
    from typer.testing import CliRunner

    from study.cli import app

    result = CliRunner().invoke(app, ["study", "plan", "--participants", str(participants), "--seed", str(seed)])
    assert result.exit_code in (0, 2), result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)


# ------------------------------------------------------------------------------- CLI arguments
_METHODS, _FOODS = ("ours", "fixed_pose"), ("strawberry", "carrot")
_WORDS = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12)
_INTS = st.one_of(st.integers(-(2 ** 40), 2 ** 40), st.sampled_from(["", "1.5", "1e3", "-0", "nan", "0x10"]), _WORDS)


def _path_kind(tmp: Path):
    """A path argument: missing, an existing file, a folder, below a file, or odd text."""
    (tmp / "file.txt").write_text("not a log")
    (tmp / "folder").mkdir(exist_ok=True)
    return st.sampled_from([tmp / "missing.mcap", tmp / "file.txt", tmp / "folder", tmp / "file.txt" / "below",
                            Path("/proc/nope.mcap"), Path(""), tmp / "folder" / "new"]).map(str) | _WORDS


@settings(max_examples=120, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_random_cli_arguments_end_in_a_message_not_a_traceback(data, tmp_path_factory):
    """Every command with at least one bad argument: exit 1 or 2 with a message, never a traceback
    (nothing valid enough to run a trial or a study is generated)."""
    from typer.testing import CliRunner

    from study.cli import app

    tmp = tmp_path_factory.mktemp("cli")
    paths = _path_kind(tmp)
    command = data.draw(st.sampled_from(["trial", "study run", "study resume", "analyze", "inspect", "replay"]))
    if command == "trial":
        method = data.draw(st.sampled_from(_METHODS) | _WORDS)
        food = data.draw(st.sampled_from(_FOODS) | _WORDS)
        seed = data.draw(st.integers(0, 5) | _INTS)
        out = data.draw(st.just(str(tmp / "t.mcap")) | paths)
        valid = method in _METHODS and food in _FOODS and isinstance(seed, int) and seed >= 0  # (any new out would run)
        if valid:
            out = str(tmp / "file.txt")  # exists: refused before anything runs
        args = ["trial", "--method", method, "--food", food, "--seed", str(seed), "--out", out]
    elif command == "study run":
        args = ["study", "run", "--out", data.draw(paths), "--participants", str(data.draw(_INTS)),
                "--seed", str(data.draw(st.integers(0, 3) | _INTS)), "--jobs", str(data.draw(_INTS)),
                "--participant-mode", data.draw(st.sampled_from(["virtual", "terminal"]) | _WORDS),
                "--ids", data.draw(_WORDS), "--only", data.draw(_WORDS)]
        if data.draw(st.booleans()):
            args.append("--yes")
        args[4] = str(data.draw(st.integers(-5, 0) | st.integers(10_000, 10 ** 6)))  # participants out of range (1..9999)
    elif command == "study resume":
        args = ["study", "resume", data.draw(paths), "--jobs", str(data.draw(_INTS)), "--only", data.draw(_WORDS)]
    elif command == "analyze":
        args = ["analyze", data.draw(paths), "--out", data.draw(paths)]
        if data.draw(st.booleans()):
            args.append("--verify")
    else:
        args = [command, data.draw(paths)]
        if command == "replay":
            args += ["--method", data.draw(_WORDS)]
    with contextlib.chdir(tmp):  # random relative paths land in the example's folder, never in the repository
        result = CliRunner().invoke(app, args)
    assert result.exit_code in (1, 2), (args, result.exit_code, result.output)
    assert result.exception is None or isinstance(result.exception, SystemExit), (args, repr(result.exception))
    assert "Traceback" not in result.output, (args, result.output)
