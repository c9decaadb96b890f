"""Steps per second of the closed-loop trial (controller at 1 kHz, logging on) against raw mj_step
of the same scene, measured in the same run; prints both and their ratio. The trials after the
first reuse what a process builds once (compiled kernels, models, renderers, dlib); the median
hides the first trial's one-off costs. Each trial is set against the mean of raw runs right before
and right after it: the host's speed drifts by tens of percent within seconds.

    .venv/bin/python benchmarks/trial_speed.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

import sim  # noqa: F401  (chooses MUJOCO_GL=egl before mujoco loads)
import mujoco  # noqa: E402
from sim.food import load_foods
from sim.world import build_model
from study.trial.runner import TrialSpec, run_trial


def raw_mj_step_rate(n_steps: int) -> float:
    """mj_step on the trial's scene with the arm held by constant torques (no Python control)."""
    model = build_model(load_foods()["strawberry"])
    data = mujoco.MjData(model)
    data.qpos[:7] = [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]
    mujoco.mj_forward(model, data)
    t0 = time.perf_counter()
    for _ in range(n_steps):
        mujoco.mj_step(model, data)
    return n_steps / (time.perf_counter() - t0)


def closed_loop_rate(out_dir: Path, seed: int, perception: str) -> tuple[float, int]:
    t0 = time.perf_counter()
    result = run_trial(TrialSpec("ours", "strawberry", seed), out_dir / f"bench_{perception}_{seed}.mcap",
                       perception=perception)
    wall = time.perf_counter() - t0
    n_steps = int(round(result.duration_s / 0.001))
    return n_steps / wall, n_steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--perception", default="camera", choices=["camera", "ground_truth"],
                        help="camera: the trial renders and runs the detectors (a few frames); ground_truth: control only")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        loop, raw = [], []
        n = 20_000  # (about a trial's steps, for the first raw run)
        for r in range(args.repeats):
            before = raw_mj_step_rate(n)
            rate, n = closed_loop_rate(Path(tmp), r, args.perception)
            loop.append(rate)
            raw.append((before + raw_mj_step_rate(n)) / 2.0)
        size = np.mean([p.stat().st_size for p in Path(tmp).glob("*.mcap")])
    loop_rate, raw_rate = float(np.median(loop)), float(np.median(raw))
    # each trial against the raw rate measured right before and right after it (the host's speed drifts)
    ratios = np.array(loop) / np.array(raw)
    print(f"closed loop (control + person + logging): {loop_rate:9.0f} steps/s")
    print(f"raw mj_step, same scene:                  {raw_rate:9.0f} steps/s")
    print(f"ratio closed-loop / raw:                  {float(np.median(ratios)):9.3f}   "
          f"(median of {len(ratios)} back-to-back pairs, range {ratios.min():.3f}-{ratios.max():.3f})")
    print(f"trial file size:                          {size / 1e6:9.2f} MB")


if __name__ == "__main__":
    main()
