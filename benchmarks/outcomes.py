"""Validation (not a test): a seeded batch the size of the paper's study, outcome table per method
beside the paper's Table (success rate and failure modes).

    .venv/bin/python benchmarks/outcomes.py [--participants 11] [--seed 0] [--jobs 2] [--perception camera]

The trials are those `bitelab study run` would run (data/study.toml's plan: each participant gets
3 foods at random and each method twice per food in a fresh random order, 66 counted trials per
method for 11 participants), in session order, with the person's trust carried from trial to trial;
nothing is logged. Extra trials are left out (they come last and are not counted). Participants run
in parallel with --jobs; the result does not depend on it.
"""

from __future__ import annotations

import argparse
import collections
import concurrent.futures
import time

import numpy as np

from study.session.protocol import ParticipantPlan, load_protocol, make_plan
from study.trial.runner import TrialSpec, run_trial

PAPER = {  # the paper's Table (66 trials per method): success, bite failure, drop, imprecise
    "fixed_pose": (65, 0, 1, 0), "more_reactive": (59, 6, 0, 1), "less_reactive": (63, 2, 0, 1),
    "ours": (62, 3, 1, 0), "human_oracle": (66, 0, 0, 0),
}


# Experience measures summarised per method (median over its trials): what differs in what people feel.
EXPERIENCE_COLUMNS = ("fork_jerk_rms_m_s3", "fork_jitter_rms_m", "lip_force_peak_N", "teeth_force_peak_N",
                      "head_displacement_max_m", "pull_off_force_N", "pull_off_impulse_Ns", "bite_load_N")


def run_participant(pplan: ParticipantPlan, perception: str | None) -> list[tuple[str, str, str, str, str, dict]]:
    """(participant, food, method, outcome, cause, experience) for each counted trial, in session order."""
    rows, trust = [], None
    for pt in pplan.trials:
        if pt.extra:
            continue
        r = run_trial(TrialSpec(pt.method, pt.food, pt.seed, pplan.person_seed), None, perception=perception,
                      trust=trust)
        trust = r.experience.get("trust_after", trust)
        rows.append((pplan.participant, pt.food, pt.method, r.outcome.outcome, r.outcome.cause, r.experience))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=None, help="default: data/study.toml's (11)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--perception", default=None, help="camera | ground_truth (default: per method)")
    args = parser.parse_args()
    protocol = load_protocol()
    if args.participants is not None:
        protocol = protocol.with_participants(args.participants)
    plan = make_plan(protocol, args.seed)
    t0 = time.perf_counter()
    counts = {m: collections.Counter() for m in protocol.methods}
    felt = {m: collections.defaultdict(list) for m in protocol.methods}
    with concurrent.futures.ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(run_participant, pp, args.perception) for pp in plan.participants]
        for future in futures:
            for pid, food, method, outcome, cause, experience in future.result():
                counts[method][outcome] += 1
                counts[method][f"cause:{cause}"] += 1
                for column in EXPERIENCE_COLUMNS:
                    felt[method][column].append(experience.get(column, float("nan")))
                print(f"{pid} {food:14s} {method:14s} {outcome:13s} {cause}", flush=True)
    n = protocol.participants * protocol.foods_per_participant * protocol.repetitions
    print(f"\n{len(plan.participants)} participants, seed {args.seed}, {time.perf_counter() - t0:.0f} s")
    print(f"{'method':14s} {'success':>9s} {'bite fail':>9s} {'drop':>5s} {'imprecise':>9s} {'safety':>6s}   paper (of 66)")
    for m in sorted(protocol.methods):
        c = counts[m]
        paper = PAPER.get(m)
        ref = f"{paper[0]}/66 bf {paper[1]} drop {paper[2]} imp {paper[3]}" if paper else ""
        print(f"{m:14s} {c['success']:>4d}/{n:<4d} {c['bite_failure']:>9d} {c['drop']:>5d} {c['imprecise']:>9d} "
              f"{c['safety_stop']:>6d}   {ref}")
        causes = {k[6:]: v for k, v in c.items() if k.startswith("cause:") and k != "cause:"}
        if causes:
            print(f"{'':14s} causes: {causes}")
    print(f"\nmedian per method: {', '.join(EXPERIENCE_COLUMNS)}")
    for m in sorted(protocol.methods):
        print(f"{m:14s} " + " ".join(f"{np.nanmedian(felt[m][c]):8.3f}" for c in EXPERIENCE_COLUMNS))


if __name__ == "__main__":
    main()
