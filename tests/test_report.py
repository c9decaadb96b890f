"""`bitelab analyze STUDY_DIR`: a tiny study run through the CLI, then its report; a corrupt trial
file and an orphan trial are named in the report and left out of the tables."""

import shutil
from pathlib import Path

import pandas as pd
import pytest
from conftest import tiny_protocol_toml
from mcap.reader import make_reader
from typer.testing import CliRunner

from study.cli import app




@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("study")
    protocol = root / "tiny.toml"
    protocol.write_text(tiny_protocol_toml(1))
    out = root / "s"
    result = CliRunner().invoke(app, ["study", "run", "--out", str(out), "--protocol", str(protocol), "--yes"])
    assert result.exit_code == 0, result.output
    return out


@pytest.mark.slow
def test_report_from_logs_alone(tiny_study, tmp_path):
    report = tmp_path / "report"
    result = CliRunner().invoke(app, ["analyze", str(tiny_study), "--out", str(report)], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    trials = pd.read_csv(report / "data" / "trials.csv")
    assert len(trials) == 5 and set(trials["method"]) == {"ours", "less_reactive", "more_reactive", "fixed_pose", "human_oracle"}
    rankings = pd.read_csv(report / "data" / "rankings.csv")
    for (_, _), group in rankings.groupby(["scope", "category"]):
        assert sorted(group["rank"]) == [1, 2, 3, 4, 5]
    text = (report / "report.md").read_text()
    assert "1 participants, 5 trials read" in text and "Files left out" not in text
    assert (report / "tables").is_dir() and any((report / "figures").glob("*.png"))


@pytest.mark.slow
def test_corrupt_and_orphan_files_are_named_and_left_out(tiny_study, tmp_path):
    study = tmp_path / "copy"
    shutil.copytree(tiny_study, study)
    trial_files = sorted(study.glob("*/trials/*.mcap"))
    trial_files[0].write_bytes(trial_files[0].read_bytes()[:1000])  # truncated
    orphan = study / "P99" / "trials" / "T001_ours_strawberry.mcap"
    orphan.parent.mkdir(parents=True)
    shutil.copy(trial_files[1], orphan)
    report = tmp_path / "report"
    result = CliRunner().invoke(app, ["analyze", str(study), "--out", str(report)], env={"COLUMNS": "300"})
    assert result.exit_code == 0, result.output
    text = (report / "report.md").read_text()
    assert "Files left out" in text
    assert trial_files[0].name in text and "not a valid trial MCAP" in text
    assert "P99/trials/T001_ours_strawberry.mcap" in text and "no session lists this trial" in text
    assert len(pd.read_csv(report / "data" / "trials.csv")) == 4


@pytest.mark.slow
def test_swapped_foreign_and_stray_files_are_named_with_their_reason(tiny_study, tmp_path):
    study = tmp_path / "copy"
    shutil.copytree(tiny_study, study)
    first, second = sorted(study.glob("P01/trials/*.mcap"))[:2]
    a, b = first.read_bytes(), second.read_bytes()
    first.write_bytes(b)  # two trials' files swapped: the names are the plan's, the contents are not
    second.write_bytes(a)
    (study / "P01" / "trials" / "x.mcap").write_bytes(b"not a log at all")
    (study / "stray.mcap").write_bytes(a)
    report = tmp_path / "report"
    result = CliRunner().invoke(app, ["analyze", str(study), "--out", str(report)], env={"COLUMNS": "300"})
    assert result.exit_code == 0, result.output
    text = (report / "report.md").read_text()
    for swapped in (first, second):
        assert f"P01/trials/{swapped.name}" in text
    assert text.count("is not the session's trial") == 2
    assert "P01/trials/x.mcap` | not an MCAP file" in text
    assert "stray.mcap` | not part of the study" in text
    assert len(pd.read_csv(report / "data" / "trials.csv")) == 3  # the five trials less the two swapped


@pytest.mark.slow
def test_analyze_names_damage_in_a_part_the_report_does_not_decode(tiny_study, tmp_path):
    """The report decodes only the metadata records, but checks the data section's CRC, so a flip in
    the 1 kHz state is named even without --verify (which also decodes every chunk and attachment)."""
    study = tmp_path / "copy"
    shutil.copytree(tiny_study, study)
    damaged = sorted(study.glob("P01/trials/*.mcap"))[0]
    with open(damaged, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[0]
    data = bytearray(damaged.read_bytes())
    # a bit in the middle of the first chunk: the 1 kHz state, not the outcome the tables need (a
    # fixed offset landed in whichever chunk the file's length put there)
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0x01
    damaged.write_bytes(bytes(data))
    for out, flags, says in (("quick", [], "data section fails its crc check"), ("full", ["--verify"], "crc")):
        result = CliRunner().invoke(app, ["analyze", str(study), "--out", str(tmp_path / out), *flags],
                                    env={"COLUMNS": "300"})
        assert result.exit_code == 0, result.output
        text = (tmp_path / out / "report.md").read_text()
        assert f"P01/trials/{damaged.name}` | damaged:" in text and says in text.lower()
        assert len(pd.read_csv(tmp_path / out / "data" / "trials.csv")) == 4


def test_analyze_missing_folder_exits_2(tmp_path):
    result = CliRunner().invoke(app, ["analyze", str(tmp_path / "nope"), "--out", str(tmp_path / "r")], env={"COLUMNS": "200"})
    assert result.exit_code == 2 and "does not exist" in result.output


def test_analyze_of_a_folder_that_is_not_a_study_exits_2_and_writes_nothing(tmp_path):
    (tmp_path / "empty").mkdir()
    result = CliRunner().invoke(app, ["analyze", str(tmp_path / "empty"), "--out", str(tmp_path / "r")],
                                env={"COLUMNS": "300"})
    assert result.exit_code == 2 and "is not a study folder" in result.output, result.output
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("target", ["study", "wrist"])
def test_analyze_refuses_an_output_that_is_a_file_or_cannot_be_written(tmp_path, target):
    study = tmp_path / "study"
    (study / "P01").mkdir(parents=True)
    (study / "P01" / "session.mcap").write_bytes(b"")  # (the output is checked before any log is read)
    existing = tmp_path / "existing.mcap"
    existing.write_bytes(b"keep")
    args = [str(study) if target == "study" else "wrist"]
    for out, named in ((existing, "is a file, not a folder"), (Path("/proc/rep"), "cannot write in this folder")):
        result = CliRunner().invoke(app, ["analyze", *args, "--out", str(out), "--poses", "10"], env={"COLUMNS": "300"})
        assert result.exit_code == 2, result.output
        flat = "".join(result.output.split())  # the console may wrap a long path
        assert str(out) in flat and named.replace(" ", "") in flat
    assert existing.read_bytes() == b"keep"


@pytest.mark.slow
def test_the_foods_classes_come_from_the_trial_files_not_the_installed_data(tiny_study, tmp_path, monkeypatch):
    """Trial files whose food records call every food rigid: the report's tables say rigid."""
    import analysis.study_logs as study_logs
    from analysis.report import write_report

    read = study_logs.read_whole_trial_info

    def recorded_as_rigid(path):
        info = read(path)
        info.trial["food"] = {**info.trial["food"], "deformability": "rigid"}
        return info

    monkeypatch.setattr(study_logs, "read_whole_trial_info", recorded_as_rigid)
    report = write_report(tiny_study, tmp_path / "report")
    assert set(report.logs.foods["food"]) == set(report.logs.trials["food"])
    assert (report.logs.foods["deformability"] == "rigid").all()
    by_property = pd.read_csv(tmp_path / "report" / "tables" / "rankings_by_property.csv")
    assert set(by_property.loc[by_property["property"] == "deformability", "class"]) == {"rigid"}
