"""`bitelab analyze STUDY_DIR --out REPORT_DIR`: the paper's results section from a study's logs."""

from __future__ import annotations

import time
from pathlib import Path
from typing import NamedTuple

import pandas as pd

from analysis import figures, tables
from analysis.paper_reference import load_paper_reference
from analysis.stats import ANOVA_ON_RANKS_NOTE
from analysis.study_logs import StudyLogs, fork_trajectory, read_study
from study.log.reader import LogFileError

TRAJECTORY_METHODS = ("less_reactive", "more_reactive", "ours")


class Report(NamedTuple):
    path: Path
    logs: StudyLogs
    seconds: float


def write_report(study_dir: Path, out_dir: Path, verify: bool = False) -> Report:
    """Read the study's MCAP files, write tidy CSVs, tables, figures and report.md into `out_dir`;
    `verify`: check every byte of every file first (damaged files are named and left out)."""
    t0 = time.perf_counter()
    logs = read_study(study_dir, verify=verify)
    out_dir = Path(out_dir)
    (out_dir / "data").mkdir(parents=True, exist_ok=True)
    logs.trials.to_csv(out_dir / "data" / "trials.csv", index=False)
    logs.rankings.to_csv(out_dir / "data" / "rankings.csv", index=False)
    logs.ratings.to_csv(out_dir / "data" / "ratings.csv", index=False)
    lines = [f"# bitelab study report: `{Path(study_dir).name}`", ""]
    n_part = logs.trials["participant"].nunique() if len(logs.trials) else 0
    counted = logs.trials[~logs.trials["extra"]] if len(logs.trials) else logs.trials
    lines += [f"{n_part} participants, {len(logs.trials)} trials read ({len(counted)} counted, "
              f"{len(logs.trials) - len(counted)} extra trials left out of the success rates), "
              f"{len(logs.rankings)} ranks and {len(logs.ratings)} head-movement ratings.", ""]
    if logs.skipped:
        lines += ["## Files left out", "", "| file | why |", "| --- | --- |"]
        lines += [f"| `{f}` | {why} |" for f, why in logs.skipped] + [""]
    if len(logs.trials) == 0 or len(logs.rankings) == 0:
        lines += ["No complete trials with answers were found: no tables."]
        (out_dir / "report.md").write_text("\n".join(lines) + "\n")
        return Report(out_dir / "report.md", logs, time.perf_counter() - t0)
    trials = logs.trials[["participant", "trial_index", "food", "method", "extra", "outcome", "cause"]]
    study = tables.StudyData(trials=trials, rankings=logs.rankings, ratings=logs.ratings if len(logs.ratings) else None,
                             foods=logs.foods)
    reference = load_paper_reference()
    computed = tables.study_tables(study, reference)  # once: the CSVs and the report show the same tables
    written = {t.name: tables.write_table(t, out_dir / "tables") for t in computed}
    trajectories, figure_notes = {}, []
    for method in TRAJECTORY_METHODS:  # the first successful trial of each that reads back whole
        for file in counted[(counted["method"] == method) & (counted["outcome"] == "success")]["file"]:
            try:
                trajectories[method] = fork_trajectory(Path(study_dir) / file)
                break
            except LogFileError as e:
                figure_notes.append((file, f"left out of the trajectory figure: damaged: {e.problem}"))
    logs.skipped.extend(figure_notes)
    figs = figures.write_figures(study, out_dir / "figures", trajectories=trajectories or None, reference=reference)
    for table in computed:
        lines += [f"## {table.name.replace('_', ' ').capitalize()}", "", tables.to_markdown(table), ""]
        paths = written.get(table.name, {})
        if paths:
            lines += ["Files: " + ", ".join(f"[{s}]({Path(p).relative_to(out_dir)})" for s, p in paths.items()), ""]
    lines += ["## Figures", ""] + [f"- `{f}`: {why}" for f, why in figure_notes] + ([""] if figure_notes else [])
    for name, (png, _pdf) in figs.items():
        lines += [f"### {name.replace('_', ' ')}", "", f"![{name}]({Path(png).relative_to(out_dir)})", ""]
    lines += ["## A note on the statistics", "", ANOVA_ON_RANKS_NOTE, ""]
    lines += ["## Experience measures (means per method, counted trials)", ""]
    measures = [c for c in counted.columns if c.endswith(("_N", "_Ns", "_m", "_s", "_m_s3"))]
    lines += [_markdown(counted.groupby("method")[measures].mean().round(4).reset_index()), ""]
    lines += ["## Files read", ""] + [f"- `{f}`" for f in logs.read] + [""]
    (out_dir / "report.md").write_text("\n".join(lines) + "\n")
    return Report(out_dir / "report.md", logs, time.perf_counter() - t0)


def _markdown(frame: pd.DataFrame) -> str:
    return frame.to_markdown(index=False, tablefmt="github", missingval="-")
