"""Validation (not a test): what the virtual participants' rankings are made of. For finished
studies, each method's mean part of a trial's safety and comfort discomfort per questionnaire term
(weight x perceived / scale, in scale units, `VirtualParticipant.terms`), as each participant
perceived its own trials, from the trial records in the journals; then the medians / means of the
raw experience measures per method.

    .venv/bin/python benchmarks/questionnaire_terms.py STUDY_FOLDER [more folders]

Terms a study's records lack (measures added after it ran) count 0.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np

from analysis.tables import method_order
from study.session.runner import observation, open_study, study_records, virtual_participant

TERM_CATEGORIES = ("safety", "comfort")  # the categories made of terms (overall weighs these two and failure)
WIDTH = 18  # characters per method column


def term_parts(roots: list[Path]) -> tuple[dict, dict]:
    """({(method, category, term): [part per trial]}, {(method, measure): [value per trial]})."""
    parts, raw = defaultdict(list), defaultdict(list)
    for root in roots:
        study = open_study(root)
        for pid, records in study_records(study).items():
            vp = virtual_participant(study.seed, study.participant_plan(pid))
            for r in records:
                if r["kind"] != "trial":
                    continue
                obs = observation(r)
                for category in TERM_CATEGORIES:
                    for term, part in vp.terms(obs, category).items():
                        parts[(r["method"], category, term)].append(part)
                for measure, value in obs.experience.items():
                    raw[(r["method"], measure)].append(value)
    return parts, raw


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("studies", type=Path, nargs="+")
    args = parser.parse_args()
    parts, raw = term_parts(args.studies)
    methods = method_order(sorted({m for m, _, _ in parts}))
    header = f"{'':26s}" + "".join(f"{m:>{WIDTH}s}" for m in methods)
    print(f"{len(args.studies)} studies: mean part of a trial's discomfort per term (scale units)")
    for category in TERM_CATEGORIES:
        print(f"== {category}\n{header}")
        terms = sorted({t for _, c, t in parts if c == category})
        for term in terms:
            print(f"{term:26s}" + "".join(f"{np.mean(parts[(m, category, term)]):{WIDTH}.3f}" for m in methods))
        totals = [sum(np.mean(parts[(m, category, t)]) for t in terms) for m in methods]
        print(f"{'total':26s}" + "".join(f"{v:{WIDTH}.3f}" for v in totals))
    print(f"== measures, median / mean\n{header}")
    for measure in sorted({k for _, k in raw}):
        cells = []
        for m in methods:
            v = np.asarray(raw.get((m, measure), []), dtype=float)
            v = v[~np.isnan(v)]
            cells.append(f"{np.median(v):.3g}/{np.mean(v):.3g}" if len(v) else "-")
        print(f"{measure:26s}" + "".join(f"{c:>{WIDTH}s}" for c in cells))


if __name__ == "__main__":
    main()
