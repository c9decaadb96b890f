"""The session runner end to end, on tiny studies (the sim takes ~5-15 s per trial): a study killed
mid-run and resumed equals one run straight through (and --jobs 2 equals --jobs 1), byte for byte;
a person answering at the terminal through scripted input, with invalid answers and an interrupt;
bad input exits with code 2 and writes nothing."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import tiny_protocol_toml
from filelock import FileLock
from typer.testing import CliRunner

from study.cli import app
from study.log.reader import LogFileError, read_trial, read_trial_info, verify_log
from study.session.protocol import load_protocol
from study.session.runner import (JOURNAL_FILE, STUDY_FILE, TrialQueue, TrialRun, create_study, inspect_trial_file,
                                  open_study, read_session, run_study)

def TINY_for(participants: int) -> str:
    """N participants x 1 food x 2 methods, no extras. Kept small: every trial is a full simulation."""
    return tiny_protocol_toml(participants, methods=("ours", "less_reactive"))


SEED = 4
NAMES = re.compile(r"\b(ours|less_reactive|more_reactive|fixed_pose|human_oracle|Ours|Less Reactive|More Reactive|"
                   r"Fixed Pose|Human Oracle)\b")


def tiny_protocol(folder: Path, participants: int = 2) -> Path:
    path = folder / f"tiny{participants}.toml"
    path.write_text(TINY_for(participants))
    return path


def files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def run_cli(*args, input=None):
    return CliRunner().invoke(app, list(args), input=input, env={"COLUMNS": "200"})


def kill_when(cmd: list[str], ready, timeout_s: float = 300) -> None:
    """Run cmd in its own session and SIGKILL the whole session's process group once ready() is true."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + timeout_s
    try:
        while not ready():
            assert proc.poll() is None, "the study ended before it could be killed"
            assert time.monotonic() < deadline, "no trial finished in time"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


@pytest.fixture(scope="session")
def straight(tmp_path_factory):
    """The tiny study run straight through with --jobs 2: once per test session, the first test
    worker that needs it runs it and the others wait for it (tests only read it)."""
    base = tmp_path_factory.getbasetemp()
    shared = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base  # (the session's, above each worker's)
    tmp, out = shared / "straight", shared / "straight" / "study"
    with FileLock(str(shared / "straight.lock")):
        if not (tmp / "done").exists():
            shutil.rmtree(tmp, ignore_errors=True)
            tmp.mkdir()
            result = run_cli("study", "run", "--out", str(out), "--protocol", str(tiny_protocol(tmp)), "--seed",
                             str(SEED), "--jobs", "2", "--yes")
            assert result.exit_code == 0, result.output
            (tmp / "done").touch()
    return out


@pytest.mark.slow
def test_a_straight_run_records_every_trial_and_answer(straight):
    study = open_study(straight)
    assert (straight / STUDY_FILE).exists()
    for p in study.plan.participants:
        for t in p.trials:
            status, meta = inspect_trial_file(straight / p.participant / "trials" / t.file_name)
            assert status == "valid" and meta["spec"]["seed"] == t.seed
        session = read_session(straight / p.participant / "session.mcap")
        assert session["status"]["complete"]
        assert session["metadata"]["participant"] == p.participant
        assert session["metadata"]["study_seed"] == SEED and session["metadata"]["person_seed"] == p.person_seed
        assert session["plan"] == p.to_dict()
        assert [r["trial_index"] for r in session["trials"]] == [1, 2]
        keys = [a["question"] for a in session["answers"]]
        assert keys == [q.key for qq in p.questionnaires for q in qq.questions]
        for a in session["answers"]:
            if "ranks" in a:
                assert sorted(a["ranks"]) == ["less_reactive", "ours"] and sorted(a["ranks"].values()) == [1, 2]
            else:
                assert 1 <= a["rating"] <= 5 and a["method"] == p.method_of[a["label"]]
        times = [r["session_t_s"] for r in session["trials"] + session["answers"]]
        assert times == sorted(times) and times[0] == 0.0


@pytest.mark.slow
def test_a_killed_study_resumes_to_the_same_files_as_a_straight_run(straight, tmp_path):
    out = tmp_path / "study"
    cmd = [sys.executable, "-m", "study.cli", "study", "run", "--out", str(out), "--protocol",
           str(tiny_protocol(tmp_path)), "--seed", str(SEED), "--yes"]
    trials = out / "P01" / "trials"
    kill_when(cmd, lambda: trials.is_dir() and list(trials.glob("T*.mcap")))
    plan = open_study(out).plan.participant("P01")
    first, second = (trials / t.file_name for t in plan.trials)
    journal = out / "P01" / JOURNAL_FILE
    # Make it worse than the kill left it: the first trial's file damaged after it was journalled, the
    # second trial's file truncated and a temporary of it left behind, a torn half line in the journal.
    whole = first.read_bytes()
    first.write_bytes(whole[: len(whole) - 100])
    second.write_bytes(whole[: len(whole) // 2])
    (trials / f".{second.name}.partial").write_bytes(b"half a file")
    with open(journal, "ab") as f:
        f.write(b'{"kind": "answer", "quest')

    result = run_cli("study", "resume", str(out), "--yes")
    assert result.exit_code == 0, result.output
    resumed, reference = files(out), files(straight)
    aside = sorted(k for k in resumed if ".corrupt" in k)
    assert aside == sorted([f"P01/{JOURNAL_FILE}.corrupt", f"P01/trials/{first.name}.corrupt",
                            f"P01/trials/{second.name}.corrupt"])
    assert {k: v for k, v in resumed.items() if k not in aside} == reference  # --jobs 1 + kill == --jobs 2
    # and the study refuses to be started again over itself
    again = run_cli("study", "run", "--out", str(out), "--yes")
    assert again.exit_code == 2 and "already holds a study" in again.output
    assert files(out) == resumed


def test_the_trial_queue_gives_the_participant_with_most_trials_left_then_the_studys_order():
    queue = TrialQueue(["P01", "P02", "P03"])
    for pid, left in (("P02", 3), ("P01", 3), ("P03", 5)):
        queue.push(pid, TrialRun(pt=None, spec=None, trust=None, remaining=left))
    assert [queue.pop()[0] for _ in range(len(queue))] == ["P03", "P01", "P02"]
    assert len(queue) == 0


def test_a_study_worker_keeps_blas_to_one_thread():
    """The pool's initializer (and the Ray task's first step): every BLAS library the trial stack loads
    (numpy's and scipy's OpenBLAS) runs one thread, so none busy-waits on another worker's core."""
    code = ("import json\n"
            "import study.trial.runner\n"
            "from threadpoolctl import threadpool_info\n"
            "from study.session.runner import one_blas_thread\n"
            "before = [i['num_threads'] for i in threadpool_info() if i['user_api'] == 'blas']\n"
            "one_blas_thread()\n"
            "print(json.dumps([before, [i['num_threads'] for i in threadpool_info() if i['user_api'] == 'blas']]))\n")
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2", "MUJOCO_GL": "egl"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout
    before, after = json.loads(out)
    if len(os.sched_getaffinity(0)) >= 2:  # (OpenBLAS never runs more threads than the cores it has)
        assert len(before) >= 1 and max(before) == 2  # what the environment asked for: the limit has something to change
    assert len(after) >= 1 and after == [1] * len(before)


@pytest.mark.slow
def test_the_pool_running_trials_of_three_participants_on_two_workers_writes_what_one_participant_alone_writes(
        straight, tmp_path):
    """The pool takes trials from every participant's session at once (the queue's order above); each
    session still sees its own trials in its own order. A participant's plan is made on its own, so P01
    and P02 of a three-participant study are those of the two-participant `straight` study: trial files
    and journals byte for byte, sessions alike but for the protocol they name."""
    pooled = tmp_path / "pooled"
    events: list[dict] = []
    summaries = run_study(create_study(pooled, load_protocol(tiny_protocol(tmp_path, participants=3)), SEED), jobs=2,
                          on_event=events.append)
    assert [(s.participant, s.trials_run, s.complete) for s in summaries] == [(p, 2, True) for p in ("P01", "P02", "P03")]
    assert sorted(e["participant"] for e in events if e["event"] == "trial") == ["P01", "P01", "P02", "P02", "P03", "P03"]
    for pid in ("P01", "P02"):
        here, there = files(pooled / pid), files(straight / pid)
        assert {k: v for k, v in here.items() if k != "session.mcap"} == {k: v for k, v in there.items()
                                                                          if k != "session.mcap"}
        a, b = (read_session(root / pid / "session.mcap") for root in (pooled, straight))
        assert (a["trials"], a["answers"], a["status"]) == (b["trials"], b["answers"], b["status"])
    assert read_session(pooled / "P03" / "session.mcap")["status"]["complete"]


@pytest.mark.slow
def test_the_trials_keep_scene_and_face_once_in_the_studys_assets(straight, tmp_path):
    trial_files = sorted(straight.glob("P*/trials/*.mcap"))
    assets = sorted(p.name for p in (straight / "assets").iterdir())
    assert sorted(a.split("-", 1)[1] for a in assets) == ["bitelab_face.png", "scene.xml"]  # one food in the tiny protocol
    for path in trial_files:
        info = read_trial_info(path)
        assert info.attachment_names == () and set(info.assets) == {"scene.xml", "bitelab_face.png"}
        assert sorted(f"{d}-{n}" for n, d in info.assets.items()) == assets
        log = read_trial(path)
        assert log.scene_xml().startswith("<mujoco") and set(log.attachments) == {"scene.xml", "bitelab_face.png"}
    # a trial copied out alone names what it misses; `bitelab export` makes it self-contained
    alone = tmp_path / "alone" / "T.mcap"
    alone.parent.mkdir()
    shutil.copy(trial_files[0], alone)
    with pytest.raises(LogFileError, match=r"T\.mcap: keeps its scene\.xml in a study's assets folder"):
        read_trial(alone)
    result = run_cli("export", str(alone), "--out", str(tmp_path / "x.mcap"))
    assert result.exit_code == 2 and "assets folder" in result.output
    exported = tmp_path / "exported.mcap"
    result = run_cli("export", str(trial_files[0]), "--out", str(exported))
    assert result.exit_code == 0, result.output
    verify_log(exported)
    a, b = read_trial(exported), read_trial(trial_files[0])
    assert a.assets == {} and set(a.attachment_names) == {"scene.xml", "bitelab_face.png"}
    assert a.attachments == b.attachments and a.outcome == b.outcome and a.trial == b.trial
    assert all(a.state[k].tobytes() == b.state[k].tobytes() for k in b.state)
    assert [e.message for e in a.events] == [e.message for e in b.events]
    again = run_cli("export", str(trial_files[0]), "--out", str(exported))
    assert again.exit_code == 2 and "already exists" in again.output


@pytest.mark.slow
def test_resume_finds_a_damaged_shared_asset_and_writes_it_again_without_rerunning(straight, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(straight, out)
    scene = next((out / "assets").glob("*-scene.xml"))
    data = bytearray(scene.read_bytes())
    data[500] ^= 0x01
    scene.write_bytes(bytes(data))
    (out / "assets" / f".{scene.name}.4242.partial").write_bytes(data[:100])  # a killed write's temporary
    with pytest.raises(LogFileError, match="fails its sha256 check"):
        verify_log(next(out.glob("P01/trials/*.mcap")))
    result = run_cli("study", "resume", str(out), "--yes")
    assert result.exit_code == 0, result.output
    assert "moved aside" in result.output and "(0 to run)" in result.output, result.output
    resumed = files(out)
    assert sorted(k for k in resumed if ".corrupt" in k) == [f"assets/{scene.name}.corrupt"]
    assert {k: v for k, v in resumed.items() if ".corrupt" not in k} == files(straight)


@pytest.mark.slow
def test_human_mode_through_scripted_input_with_invalid_answers_and_an_interrupt(straight, tmp_path):
    out = tmp_path / "human"
    create_study(out, load_protocol(tiny_protocol(tmp_path, participants=1)), SEED, mode="human")
    # The first trial is the same simulation as the virtual study's (same seed, participant, spec): take
    # its file, as if the session had been killed after it, and run the second one with the person.
    (out / "P01" / "trials").mkdir(parents=True)
    plan = open_study(out).plan.participant("P01")
    first = plan.trials[0].file_name
    (out / "P01" / "trials" / first).write_bytes((straight / "P01" / "trials" / first).read_bytes())
    script = ["maybe", "y",  # proctor: scan (an invalid answer first)
              "y",  # proctor: approach
              "1 1", "3 1", "x y", "2 1",  # safety ranking: three invalid answers, then a valid one
              "12",  # comfort: the compact form
              "1 2"]  # overall; then the input ends, as Ctrl-D / Ctrl-C would end it
    result = run_cli("study", "resume", str(out), input="\n".join(script) + "\n")
    assert result.exit_code == 130, result.output
    assert "interrupted" in result.output and "study resume" in result.output
    assert result.output.count("not accepted") == 4
    assert "condition" in result.output
    assert not NAMES.search(result.output)  # the person never sees a method's name
    session = read_session(out / "P01" / "session.mcap")
    assert not session["status"]["complete"] and len(session["trials"]) == 2
    labels = plan.sorted_labels
    assert [a["ranks_by_label"] for a in session["answers"]] == [
        dict(zip(labels, r)) for r in ((2, 1), (1, 2), (1, 2))]

    result = run_cli("study", "resume", str(out), input="2 1\n0\nfive\n4\n5\n")
    assert result.exit_code == 0, result.output
    assert result.output.count("not accepted") == 2
    assert not NAMES.search(result.output)
    session = read_session(out / "P01" / "session.mcap")
    assert session["status"]["complete"]
    answers = {a["question"]: a for a in session["answers"]}
    assert answers["final:overall"]["ranks_by_label"] == dict(zip(labels, (2, 1)))
    assert answers["final:overall"]["ranks"] == {plan.method_of[lab]: r for lab, r in zip(labels, (2, 1))}
    assert [answers[f"final:head_movement:{lab}"]["rating"] for lab in labels] == [4, 5]
    # resuming a finished session changes nothing and prints the summary
    before = files(out)
    result = run_cli("study", "resume", str(out))
    assert result.exit_code == 0 and "counted trials per method" in result.output
    assert files(out) == before


# ------------------------------------------------------------------ bad input: code 2, nothing written
@pytest.mark.parametrize("args,named", [
    (["--participants", "0"], "--participants 0"),
    (["--participants", "10000"], "--participants 10000"),
    (["--participants", "-2"], "--participants -2"),
    (["--ids", "../x", "--participants", "1"], "../x"),
    (["--ids", "P01,P01", "--participants", "2"], "P01"),
    (["--participants", "2", "--only", "../x"], "../x"),
    (["--participants", "2", "--only", "P07"], "P07"),
    (["--seed", "-1"], "--seed -1"),
    (["--jobs", "0"], "--jobs 0"),
    (["--jobs", "2"], "--yes"),
    (["--jobs", "2", "--yes", "--participant-mode", "human"], "human"),
    (["--participant-mode", "robot"], "robot"),
    (["--protocol", "missing.toml"], "missing.toml"),
])
@pytest.mark.slow
def test_run_rejects_bad_values_with_code_2_and_writes_nothing(tmp_path, monkeypatch, args, named):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "study"
    result = run_cli("study", "run", "--out", str(out), *args)
    assert result.exit_code == 2, result.output
    assert named in result.output
    assert list(tmp_path.iterdir()) == []


def test_run_names_a_file_in_the_out_path_as_a_file(tmp_path):
    existing = tmp_path / "existing.mcap"
    existing.write_bytes(b"keep")
    result = run_cli("study", "run", "--out", str(existing / "s"), "--yes")
    assert result.exit_code == 2, result.output
    assert "isafile,notafolder" in "".join(result.output.split())  # (the console may wrap the message)
    assert existing.read_bytes() == b"keep"


@pytest.mark.slow
def test_a_full_disk_during_a_study_exits_1_saying_how_to_resume(tmp_path, monkeypatch):
    import errno

    import study.log.writer

    def disk_full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(study.log.writer, "_write_transforms", disk_full)
    out = tmp_path / "study"
    result = run_cli("study", "run", "--out", str(out), "--protocol", str(tiny_protocol(tmp_path)), "--yes")
    assert result.exit_code == 1, result.output
    flat = "".join(result.output.split())
    assert "Nospaceleftondevice" in flat and "bitelabstudyresume" in flat
    assert not list(out.glob("*/trials/*"))  # no trial file, no partial file


@pytest.mark.parametrize("text,named", [
    ("[study]\nparticipants = 3\n", "missing keys"),
    (TINY_for(2).replace('"less_reactive"', '"teleport"'), "teleport"),
    (TINY_for(2).replace("repetitions = 1", "repetitions = 0"), "repetitions=0"),
    ("[study\n", "malformed TOML"),
    (b"[study]\nparticipants = 3 # \xff\xfe\n", "not UTF-8"),
])
def test_run_rejects_a_bad_protocol_file(tmp_path, text, named):
    protocol = tmp_path / "bad.toml"
    protocol.write_bytes(text) if isinstance(text, bytes) else protocol.write_text(text)
    out = tmp_path / "study"
    result = run_cli("study", "run", "--out", str(out), "--protocol", str(protocol), "--yes")
    assert result.exit_code == 2, result.output
    assert named in result.output and not out.exists()


@pytest.mark.slow
def test_run_refuses_a_folder_that_holds_a_study_or_anything_else(tmp_path):
    study = tmp_path / "study"
    create_study(study, load_protocol(tiny_protocol(tmp_path)), SEED)
    before = files(study)
    result = run_cli("study", "run", "--out", str(study), "--yes")
    assert result.exit_code == 2 and "already holds a study" in result.output
    assert files(study) == before
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    result = run_cli("study", "run", "--out", str(other), "--yes")
    assert result.exit_code == 2 and "not empty" in result.output
    assert files(other) == {"notes.txt": b"mine"}


def test_resume_rejects_what_is_not_a_study_or_not_its_participant(tmp_path):
    result = run_cli("study", "resume", str(tmp_path / "nothing"))
    assert result.exit_code == 2 and "not a folder" in result.output
    result = run_cli("study", "resume", str(tmp_path))
    assert result.exit_code == 2 and "holds no study" in result.output
    study = tmp_path / "study"
    create_study(study, load_protocol(tiny_protocol(tmp_path)), SEED)
    before = files(study)
    for only, named in (("../x", "../x"), ("P09", "P09")):
        result = run_cli("study", "resume", str(study), "--only", only, "--yes")
        assert result.exit_code == 2 and named in result.output, result.output
    result = run_cli("study", "resume", str(study), "--jobs", "2")
    assert result.exit_code == 2 and "--yes" in result.output
    assert files(study) == before
    (study / STUDY_FILE).write_text((study / STUDY_FILE).read_text().replace('"P02"', '"../P02"'))
    result = run_cli("study", "resume", str(study), "--yes")
    assert result.exit_code == 2 and "../P02" in result.output
    assert not (tmp_path / "P02").exists()


@pytest.mark.slow
def test_resume_refuses_records_or_trial_files_that_do_not_belong(straight, tmp_path):
    study = tmp_path / "study"
    create_study(study, load_protocol(tiny_protocol(tmp_path)), SEED)
    plan = open_study(study).plan.participant("P01")
    (study / "P01").mkdir()
    # a journal whose first record is the second trial: something was mixed in
    line = ('{"kind": "trial", "participant": "P01", "trial_index": 2, "method": "%s", "food": "strawberry", '
            '"seed": %d, "extra": false, "label": "%s", "person_seed": %d}\n'
            % (plan.trials[1].method, plan.trials[1].seed, plan.trials[1].label, plan.person_seed))
    (study / "P01" / JOURNAL_FILE).write_text(line)
    result = run_cli("study", "resume", str(study), "--yes")
    assert result.exit_code == 2 and "out of the plan's order" in result.output, result.output
    assert (study / "P01" / JOURNAL_FILE).read_text() == line
    # a valid trial file of another participant where P01's first trial belongs
    (study / "P01" / JOURNAL_FILE).unlink()
    other = straight / "P02" / "trials"
    foreign = sorted(other.glob("T001_*.mcap"))[0].read_bytes()
    target = study / "P01" / "trials" / plan.trials[0].file_name
    target.parent.mkdir(exist_ok=True)
    target.write_bytes(foreign)
    result = run_cli("study", "resume", str(study), "--yes")
    assert result.exit_code == 2 and "holds trial" in result.output, result.output
    assert target.read_bytes() == foreign and not (study / "P01" / JOURNAL_FILE).exists()
