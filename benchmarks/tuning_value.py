"""Validation (not a test): what per-person gains are worth. Tunes the gains of N virtual
participants (`bitelab tune`'s study.tuning.tune, a fixed budget each), then feeds each participant
held-out trials (new seeds: the participant's own held-out stream, same foods, same person and
questionnaire model) with Ours and with its tuned method, and compares them paired over
participants (Wilcoxon signed-rank, two-sided, scipy).

    .venv/bin/python benchmarks/tuning_value.py [--participants 8] [--first-seed 0] [--budget 40]
        [--held-out-per-food 2] [--jobs 1] [--out DIR]

Participant seed s is P01 of `bitelab study run --seed s`; its foods are its 3 foods of
data/study.toml's plan. Tuning trials: each food once per evaluation (data/tuning.toml); every
trial, tuning or held out, starts from the participant's initial trust. Comfort is the
participant's own mean comfort discomfort (study/questionnaire.py; lower is better). Without --out
the trial files go to a temporary folder that is removed at the end (~1.3 MB a trial); with --out
they are kept and a second run with the same arguments resumes.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import multiprocessing
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.stats import wilcoxon

from controller.config import load_methods
from study.questionnaire import load_questionnaire_priors
from study.tuning import TuningParticipant, evaluate, gains_of, held_out_slots, load_tuning_config, tune


def comfort_measures() -> list[str]:
    """The measures the participants' comfort score weighs (data/participants.toml [questionnaire.comfort])."""
    return sorted(t for t in load_questionnaire_priors().weights["comfort"] if t != "failure")


def run_participant(seed: int, root: str, budget: int, per_food: int) -> dict:
    """Tune participant `seed`, then its held-out trials with Ours and with the tuned method."""
    t0 = time.perf_counter()
    participant = TuningParticipant.from_seed(seed)
    folder = Path(root) / f"participant_{seed:02d}"
    result = tune(participant, folder, budget=budget)
    ours = load_methods()[load_tuning_config().base_method]
    slots = held_out_slots(participant, per_food)
    held = {}
    for name, method in (("ours", ours), ("tuned", result.method)):
        score, runs = evaluate(participant, method, slots, folder / "held_out", name)
        held[name] = (score, [r.experience for r in runs])
    return {"seed": seed, "foods": participant.foods, "tuning": (result.baseline, result.score),
            "evaluation": result.evaluation, "gains": gains_of(result.method), "held": held,
            "seconds": time.perf_counter() - t0}


def paired_p(a: list[float], b: list[float]) -> str:
    """Wilcoxon p of b - a over participants, and how many differ each way."""
    d = np.asarray(b, float) - np.asarray(a, float)
    d = d[np.isfinite(d)]
    if len(d) == 0 or not np.any(d != 0):
        return "- (no differences)"
    return f"{wilcoxon(d).pvalue:.3f} (tuned lower for {int(np.sum(d < 0))}, higher for {int(np.sum(d > 0))})"


def mean_measure(experiences: list[dict], key: str) -> float:
    values = [float(e[key]) for e in experiences if e.get(key) is not None and np.isfinite(float(e[key]))]
    return float(np.mean(values)) if values else float("nan")


def report(rows: list[dict], args) -> None:
    rows = sorted(rows, key=lambda r: r["seed"])
    n_held = rows[0]["held"]["ours"][0].trials
    print(f"\nparticipants {len(rows)} (seeds {rows[0]['seed']}..{rows[-1]['seed']}), budget {args.budget} evaluations "
          f"each (Ours first), {rows[0]['tuning'][0].trials} tuning trials per evaluation, {n_held} held-out trials "
          f"per method ({args.held_out_per_food} per food)")
    print("comfort: the participant's mean comfort discomfort (lower is better); bites: successes / trials\n")
    head = f"{'seed':>4} {'foods':<38} {'best':>4} | {'tuning: Ours':>14} {'tuned':>14} | {'held out: Ours':>14} {'tuned':>14}"
    print(head)
    print("-" * len(head))
    cell = lambda s: f"{s.successes}/{s.trials} {s.comfort:6.3f}" + ("!" * s.stops)  # noqa: E731
    for r in rows:
        t_ours, t_tuned = r["tuning"]
        h_ours, h_tuned = r["held"]["ours"][0], r["held"]["tuned"][0]
        print(f"{r['seed']:>4} {', '.join(r['foods']):<38} {r['evaluation']:>4} | {cell(t_ours):>14} {cell(t_tuned):>14} | "
              f"{cell(h_ours):>14} {cell(h_tuned):>14}")
    print("(best: the evaluation the tuned gains come from, 0 = Ours kept; '!' marks a safety stop)\n")

    def column(which, method, attr):
        return [getattr(r[which][method][0] if which == "held" else r["tuning"][method], attr) for r in rows]

    tune_ours = [r["tuning"][0].comfort for r in rows]
    tune_tuned = [r["tuning"][1].comfort for r in rows]
    print("paired over participants (Wilcoxon signed-rank, two-sided; tuned - Ours):")
    print(f"  tuning trials, comfort:     Ours mean {np.mean(tune_ours):.3f}, tuned {np.mean(tune_tuned):.3f}, "
          f"p = {paired_p(tune_ours, tune_tuned)}")
    for attr, label in (("comfort", "comfort"), ("successes", "bites")):
        a, b = column("held", "ours", attr), column("held", "tuned", attr)
        print(f"  held-out trials, {label + ':':<11} Ours mean {np.mean(a):.3f}, tuned {np.mean(b):.3f}, "
              f"p = {paired_p(a, b)}")
    order = [np.sign(np.subtract(r["held"]["tuned"][0].key, r["held"]["ours"][0].key)) for r in rows]
    first = [next((int(x) for x in o if x != 0), 0) for o in order]
    print(f"  held-out trials in the tuner's order (safety stops, then failures, then comfort): tuned better for "
          f"{first.count(-1)}, worse for {first.count(1)}, equal for {first.count(0)} participants")
    stops = [sum(r["held"][m][0].stops for r in rows) for m in ("ours", "tuned")]
    print(f"  held-out safety stops in all: Ours {stops[0]}, tuned {stops[1]}")
    print("\nheld-out comfort measures, mean over each participant's trials, then over participants:")
    print(f"  {'measure':<26} {'Ours':>10} {'tuned':>10}   p (paired over participants)")
    for key in comfort_measures():
        a = [mean_measure(r["held"]["ours"][1], key) for r in rows]
        b = [mean_measure(r["held"]["tuned"][1], key) for r in rows]
        print(f"  {key:<26} {np.nanmean(a):>10.4g} {np.nanmean(b):>10.4g}   {paired_p(a, b)}")
    print("\ntuned gains (entry kP across/along, kI across/along | exit kP across/along, kI across/along; Ours 7/7 20/20 | 7/2 20/1):")
    for r in rows:
        g = r["gains"]
        part = lambda ph: (f"{g[ph + '_kP_across']:.3g}/{g[ph + '_kP_along']:.3g} "  # noqa: E731
                           f"{g[ph + '_kI_Hz_across']:.3g}/{g[ph + '_kI_Hz_along']:.3g}")
        print(f"  seed {r['seed']:>2}: {part('entry')} | {part('exit')}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=8)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--budget", type=int, default=40)
    parser.add_argument("--held-out-per-food", type=int, default=2)
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", type=Path, default=None, help="keep the tuning folders here (and resume)")
    args = parser.parse_args()
    seeds = range(args.first_seed, args.first_seed + args.participants)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bitelab-tuning-value-") as tmp:
        root = str(args.out or tmp)
        jobs = (root, args.budget, args.held_out_per_food)
        if args.jobs > 1:
            with concurrent.futures.ProcessPoolExecutor(args.jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
                rows = list(pool.map(run_participant, seeds, *([j] * len(seeds) for j in jobs)))
        else:
            rows = []
            for s in seeds:
                rows.append(run_participant(s, *jobs))
                print(f"participant seed {s}: {time.perf_counter() - t0:.0f} s so far", flush=True)
    report(rows, args)
    print(f"\n{time.perf_counter() - t0:.0f} s in all ({args.jobs} job(s))")


if __name__ == "__main__":
    main()
