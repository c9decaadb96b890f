"""What a study's size costs outside the trials: the plan, opening the study, the resume check of
every journal, the summary table, reading the logs and the report's tables, and `bitelab power`, on
studies of N participants whose sessions hold the paper's plan and answers but no trial files (made
by tests/test_power.py's fake_study). Linear steps take 10x as long for 10x the participants.

    .venv/bin/python benchmarks/study_scale.py --participants 100 1000
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_power import fake_study  # noqa: E402

from analysis import tables  # noqa: E402
from analysis.power import PowerOptions, study_power  # noqa: E402
from analysis.study_logs import read_study  # noqa: E402
from study.session.protocol import load_protocol, make_plan  # noqa: E402
from study.session.runner import open_study, participant_progress, summarize  # noqa: E402


def timed(label: str, fn, rows: list) -> object:
    t0 = time.perf_counter()
    out = fn()
    rows.append((label, time.perf_counter() - t0))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, nargs="+", default=[100, 1000])
    args = parser.parse_args()
    results = {}
    for n in args.participants:
        rows: list = []
        with tempfile.TemporaryDirectory() as tmp:
            timed("plan (make_plan)", lambda: make_plan(load_protocol().with_participants(n), 0), rows)
            root = fake_study(Path(tmp) / "study", n)
            study = timed("open the study", lambda: open_study(root), rows)
            timed("resume check of every journal", lambda: [participant_progress(study, p) for p in study.participant_ids],
                  rows)
            timed("summary table (summarize)", lambda: summarize(study), rows)
            logs = timed("read the logs (sessions)", lambda: read_study(root), rows)
            data = tables.StudyData(trials=logs.trials[list(tables.TRIAL_COLUMNS)] if len(logs.trials) else
                                    logs.trials.reindex(columns=tables.TRIAL_COLUMNS), rankings=logs.rankings)
            timed("ANOVA and within-subject tables", lambda: (tables.anova_table(data.rankings),
                                                               tables.within_subject_table(data.rankings)), rows)
            timed("bitelab power (7 n x 2000 draws)", lambda: study_power(logs.rankings, PowerOptions()), rows)
        results[n] = rows
    names = [label for label, _ in results[args.participants[0]]]
    print(f"{'step':<36}" + "".join(f"{f'{n} part. [s]':>16}" for n in args.participants))
    for i, label in enumerate(names):
        print(f"{label:<36}" + "".join(f"{results[n][i][1]:16.2f}" for n in args.participants))


if __name__ == "__main__":
    main()
