"""numba's options for bitelab's compiled kernels (sim.kernels, controller.compiled,
study.closed_loop), with an on-disk cache that cannot go stale.

numba's `cache=True` keys a function's cached machine code on its own source file only: a kernel
that calls a kernel of another module, or reads another module's layout constants, would keep
running the old code after that module changed. So the cache lives in a folder named after the
hash of every kernel module's source (`kernel_sources_sha256`), under NUMBA_CACHE_DIR if it is
set, else ~/.cache/bitelab/numba: any edit to any kernel module starts a fresh cache.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba

PACKAGES = ("sim", "controller", "study")  # where bitelab's kernels are, beside this data package
_ROOT = Path(__file__).resolve().parent.parent


def kernel_sources_sha256(root: Path = _ROOT) -> str:
    """sha256 over the paths and contents of the modules of PACKAGES that compile with numba."""
    digest = hashlib.sha256()
    for package in PACKAGES:
        for path in sorted((root / package).glob("*.py")):
            text = path.read_bytes()
            if b"njit" in text:
                digest.update(path.name.encode() + b"\0" + text + b"\0")
    return digest.hexdigest()


def _cache_dir() -> Path:
    base = Path(os.environ.get("NUMBA_CACHE_DIR") or Path.home() / ".cache" / "bitelab" / "numba")
    return base / kernel_sources_sha256()[:16]


numba.config.CACHE_DIR = str(_cache_dir())  # read when each cached kernel is defined, after this
JIT = dict(cache=True, nogil=True)  # no fastmath: the same seed gives the same bytes
