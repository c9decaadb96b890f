"""Validation (not a test): where and how the software stop fired in one or more studies (e.g. the
ROOT/seed<N> folders `benchmarks/paper_findings.py --root ROOT` keeps). The paper had none in its
330 robot trials. Per stop: the phase it cut short and how long that phase had run, the force the
tool put on its surroundings at the stop in the mouth frame (x along the lips, y up, z out of the
mouth: z > 0 is the fork pulling against something that holds the food, z < 0 the fork pressing
into the person), the jaw's opening (a closed mouth, ~0 rad, is a participant who declined or
pulled back) and whether the teeth held the food; then counts by method, food and direction.

    .venv/bin/python benchmarks/safety_stops.py runs/findings/seed0 runs/findings/seed1 ...
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from study.log.reader import read_trial
from study.session.runner import open_study, study_records

# A jaw opened less than this is a closed mouth: a quarter of the smallest bite opening (a 12 mm
# blueberry with the smallest 4 mm margin of data/participants.toml [mouth] oversize_m: ~0.19 rad).
CLOSED_JAW_RAD = 0.05
# Ticks before the stop's row to search for the force that tripped it: the row before the stop's
# alone read as low as 0.07 N in seeds 0-4 (the largest of the stop's row and the 3 before it was
# 3.0 N or more in every one of the 46 stops of docs/validation/safety-stops-seeds0-4-37-39.txt).
TRIP_SEARCH_TICKS = 3


def stop_forces(path: Path) -> dict | None:
    """The stop's phase, time into it, and force (mouth frame, tool on surroundings); None: no stop."""
    log = read_trial(path)
    st, phases = log.state, log.phase_names()
    stopped = np.flatnonzero(phases == "safety_stop")
    if not len(stopped):
        return None
    first = int(stopped[0])
    start = first - 1  # the phase the stop cut short, from its first tick
    before = phases[start]
    while start > 0 and phases[start - 1] == before:
        start -= 1
    # the tick of the largest force among the stop's and the TRIP_SEARCH_TICKS before it
    window = np.arange(max(first - TRIP_SEARCH_TICKS, 0), first + 1)
    k = int(window[np.argmax(np.linalg.norm(st["wrench_ext_world"][window, :3].astype(float), axis=1))])
    R_world_mouth = Rotation.from_quat(st["quat_mouth_wxyz"][k].astype(float), scalar_first=True).as_matrix()
    f_mouth = -R_world_mouth.T @ st["wrench_ext_world"][k, :3].astype(float)
    return {"phase": str(before), "t_in_phase_s": float(st["t_s"][first, 0] - st["t_s"][start, 0]),
            "f_mouth_N": f_mouth, "food_in_teeth": bool(st["food_in_teeth"][k, 0]), "jaw_rad": float(st["jaw_rad"][k, 0])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("studies", type=Path, nargs="+")
    args = parser.parse_args()
    by_method, by_food, by_kind = Counter(), Counter(), Counter()
    n_trials = 0
    print(f"{'study':10s} {'pid':4s} {'method':14s} {'food':13s} {'phase':10s} {'t in':>5s} "
          f"{'f_x':>6s} {'f_y':>6s} {'f_z':>6s} {'|f|':>5s} {'jaw':>5s} teeth")
    for root in args.studies:
        for pid, records in study_records(open_study(root)).items():
            for r in records:
                if r["kind"] != "trial":
                    continue
                n_trials += 1
                if r["outcome"] != "safety_stop":
                    continue
                s = stop_forces(root / pid / r["file"])
                if s is None:
                    continue
                f = s["f_mouth_N"]
                kind = "pull (z > 0)" if f[2] > 0 else "press (z < 0)"
                by_method[r["method"]] += 1
                by_food[r["food"]] += 1
                mouth = "teeth hold" if s["food_in_teeth"] else "mouth closed" if s["jaw_rad"] < CLOSED_JAW_RAD else "mouth open"
                by_kind[(s["phase"], kind, mouth)] += 1
                print(f"{root.name:10s} {pid:4s} {r['method']:14s} {r['food']:13s} {s['phase']:10s} "
                      f"{s['t_in_phase_s']:5.2f} {f[0]:6.2f} {f[1]:6.2f} {f[2]:6.2f} {np.linalg.norm(f):5.2f} {s['jaw_rad']:5.2f} "
                      f"{'yes' if s['food_in_teeth'] else 'no'}")
    total = sum(by_method.values())
    print(f"\n{total} stops in {n_trials} trials of {len(args.studies)} studies (paper: 0 in 330 robot trials)")
    print("by method:", ", ".join(f"{m} {n}" for m, n in by_method.most_common()))
    print("by food:  ", ", ".join(f"{m} {n}" for m, n in by_food.most_common()))
    for (phase, kind, teeth), n in by_kind.most_common():
        print(f"  {n:3d}  {phase:10s} {kind:14s} {teeth}")


if __name__ == "__main__":
    main()
