"""Validation (not a test): why trials failed, per method, summed over one or more studies (e.g. the
ROOT/seed<N> folders `benchmarks/paper_findings.py --root ROOT` keeps), with the mean of each
trial's largest head displacement; read from the studies' journals.

    .venv/bin/python benchmarks/failure_causes.py runs/findings/seed5 runs/findings/seed6 ...
"""

from __future__ import annotations

import argparse
from collections import Counter, defaultdict
from pathlib import Path

from study.session.runner import open_study, study_records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("studies", type=Path, nargs="+")
    args = parser.parse_args()
    causes: Counter = Counter()
    head: dict[str, list[float]] = defaultdict(list)
    for root in args.studies:
        for records in study_records(open_study(root)).values():
            for r in records:
                if r["kind"] != "trial":
                    continue
                if r["outcome"] != "success":
                    causes[(r["method"], r["outcome"], r["cause"])] += 1
                head[r["method"]].append(r["experience"].get("head_displacement_max_m") or 0.0)
    print(f"{len(args.studies)} studies: {', '.join(str(p) for p in args.studies)}")
    for (method, outcome, cause), n in sorted(causes.items()):
        print(f"  {n:4d}  {method:14s} {outcome:13s} {cause}")
    print("mean of each trial's largest head displacement (mm): "
          + ", ".join(f"{m} {1000 * sum(v) / len(v):.1f}" for m, v in sorted(head.items())))


if __name__ == "__main__":
    main()
