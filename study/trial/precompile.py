"""Compile the numba kernels into their on-disk cache (bitelab_data.jit) by running one
ground-truth trial with its log: `python -m study.trial.precompile`. `make setup` runs it, so
that tests, the demo and a study's workers load machine code instead of each compiling it
(~20 s a process); once cached it takes a few seconds."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from bitelab_data.jit import cache_dir


def main() -> None:
    t0 = time.perf_counter()
    from study.trial.runner import TrialSpec, run_trial  # (defines the kernels: some compile on import)
    with tempfile.TemporaryDirectory() as tmp:
        run_trial(TrialSpec("ours", "carrot", 0), Path(tmp) / "trial.mcap", perception="ground_truth")
    print(f"numba kernels compiled or loaded in {time.perf_counter() - t0:.1f} s, cached in {cache_dir()}")


if __name__ == "__main__":
    main()
