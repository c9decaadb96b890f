"""Wall time of `bitelab power`'s computation (analysis.power.study_power, every test, category and
contrast) on a study's rankings, optionally tiled to a larger population (participants copied under
new ids: the cost depends on the population's size, not on who is in it).

    .venv/bin/python benchmarks/power_speed.py STUDY_DIR --population 100 --draws 2000
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pandas as pd

from analysis.power import PowerOptions, study_power
from analysis.study_logs import read_study


def tiled(rankings: pd.DataFrame, size: int) -> pd.DataFrame:
    """`size` participants: the study's, then copies of them in turn under new ids."""
    ids = sorted(rankings["participant"].unique())
    by_id = dict(tuple(rankings.groupby("participant")))
    return pd.concat([by_id[ids[i % len(ids)]].assign(participant=f"{ids[i % len(ids)]}#{i // len(ids)}")
                      for i in range(size)], ignore_index=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study", type=Path)
    parser.add_argument("--population", type=int, default=None, help="tile the participants to this many")
    parser.add_argument("--draws", type=int, default=2000)
    parser.add_argument("--n", type=int, nargs="+", default=[4, 6, 8, 11, 16, 24, 32])
    args = parser.parse_args()
    rankings = read_study(args.study).rankings
    if args.population:
        rankings = tiled(rankings, args.population)
    options = PowerOptions(ns=tuple(args.n), draws=args.draws)
    t0 = time.perf_counter()
    curve = study_power(rankings, options)
    wall = time.perf_counter() - t0
    print(f"population {rankings['participant'].nunique()} participants; n {list(options.ns)} x {options.draws} draws "
          f"x {len(options.tests)} tests x {curve.groupby(['category', 'contrast']).ngroups} contrasts: {wall:.2f} s")


if __name__ == "__main__":
    main()
