"""Validation (not a test): what holds the fork when a trial's software stop fires (issue 15: the
paper had no stop in 330 robot trials). Replays trial files (study/tools/replay.py, the same bytes)
and prints, at each of the person's turns (100 Hz) in the last `--window-s` before the stop, the
load on the weld that keeps the food on the tines, in the fork frame (axial: along the tines, > 0
pulled off over their tips; lateral: across them), against the piece's retention (it lets go
when axial > retention or lateral > LATERAL_RETENTION_FACTOR x retention), and the robot's contact
forces on the person's lips, teeth, palate and face.

    .venv/bin/python benchmarks/stop_anatomy.py STUDY/P01/trials/T014_ours_carrot.mcap [more files]
    .venv/bin/python benchmarks/stop_anatomy.py --studies STUDY [more studies]   # every stop, last turn each
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from sim.experience import CONTACT_GROUPS  # noqa: E402
from sim.world import LATERAL_RETENTION_FACTOR, SIM_LAYOUT, FeedingSim  # noqa: E402
from study.log.reader import read_trial  # noqa: E402
from study.log.schema import TOPIC_EVENTS, TOPIC_EVENT_FIELDS  # noqa: E402
from study.session.runner import open_study, study_records  # noqa: E402
from study.tools.replay import config_from_record, run_from_config  # noqa: E402


def replay_with_weld_loads(path: Path) -> tuple[object, float | None, list[tuple]]:
    """Replay `path`; (outcome, time of the stop or None, [(t_s, axial_N, lateral_N, retention_N,
    contact force per CONTACT_GROUPS group (N), teeth hold the food)] per person turn)."""
    turns: list[tuple] = []
    respond = FeedingSim.respond_to_percept

    def recording_respond(sim: FeedingSim) -> None:  # before the turn: the loads of the step just taken
        d = sim.data
        f_fork = d.xmat[sim.ids.fork_body].reshape(3, 3).T @ sim.weld_force_world_N(sim.ids.eq_fork_food)
        turns.append((float(d.time), float(f_fork[2]), float(np.hypot(f_fork[0], f_fork[1])),
                      float(sim.arrays[SIM_LAYOUT["retention_N"][0]]), sim.contacts.totals_N.copy(), sim.food_in_teeth))
        respond(sim)

    recorded = read_trial(path, topics=[TOPIC_EVENTS, TOPIC_EVENT_FIELDS])
    config = config_from_record(recorded, recorded.attachments, recorded.events)
    FeedingSim.respond_to_percept = recording_respond
    try:
        with tempfile.TemporaryDirectory() as tmp:
            result = run_from_config(config, Path(tmp) / "replay.mcap")
            log = read_trial(Path(tmp) / "replay.mcap")
    finally:
        FeedingSim.respond_to_percept = respond
    stopped = np.flatnonzero(log.phase_names() == "safety_stop")
    t_stop = float(log.state["t_s"][stopped[0], 0]) if len(stopped) else None
    return result.outcome, t_stop, turns


def stopped_trials(root: Path) -> list[tuple[str, str, str, Path]]:
    """(participant, method, food, file) of every trial of the study at `root` that ended in a stop."""
    return [(pid, r["method"], r["food"], root / pid / r["file"])
            for pid, records in study_records(open_study(root)).items() for r in records
            if r["kind"] == "trial" and r["outcome"] == "safety_stop" and r.get("file")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trials", type=Path, nargs="*")
    parser.add_argument("--studies", type=Path, nargs="*", default=[], help="every stopped trial of these studies")
    parser.add_argument("--window-s", type=float, default=0.05, help="how long before the stop to print")
    args = parser.parse_args()
    groups = " ".join(f"{g:>6s}" for g in CONTACT_GROUPS)
    for path in args.trials:
        outcome, t_stop, turns = replay_with_weld_loads(path)
        print(f"{path}: {outcome.outcome.value}" + ("" if t_stop is None else f", stop at {t_stop:.3f} s"))
        if t_stop is None:
            continue
        print(f"  {'t [s]':>7s} {'axial':>6s} {'lateral':>7s} {'retention':>9s} (lateral x{LATERAL_RETENTION_FACTOR:g})  {groups}  teeth")
        for t_s, axial, lateral, retention, contacts, teeth in turns:
            if t_stop - args.window_s <= t_s <= t_stop:
                print(f"  {t_s:7.3f} {axial:6.2f} {lateral:7.2f} {retention:9.2f}{'':13s}"
                      + " ".join(f"{c:6.2f}" for c in contacts) + f"  {'yes' if teeth else 'no'}")
    if args.studies:
        print(f"the person's last turn before each stop; weld load on the tines (N), the piece's retention (N), contacts (N)")
        print(f"{'study':10s} {'pid':4s} {'method':14s} {'food':13s} {'axial':>6s} {'lateral':>7s} {'retention':>9s}  {groups}  teeth")
    for root in args.studies:
        for pid, method, food, path in stopped_trials(root):
            _, t_stop, turns = replay_with_weld_loads(path)
            before = [turn for turn in turns if t_stop is not None and turn[0] <= t_stop]
            if not before:
                continue
            _, axial, lateral, retention, contacts, teeth = before[-1]
            print(f"{root.name:10s} {pid:4s} {method:14s} {food:13s} {axial:6.2f} {lateral:7.2f} {retention:9.2f}  "
                  + " ".join(f"{c:6.2f}" for c in contacts) + f"  {'yes' if teeth else 'no'}")


if __name__ == "__main__":
    main()
