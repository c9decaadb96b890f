"""numba's options for bitelab's compiled kernels (sim.kernels, controller.compiled,
study.trial.closed_loop), with an on-disk cache that cannot go stale.

numba's `cache=True` keys a function's cached machine code on its own source file only: a kernel
that calls a kernel of another module, or has another module's constants frozen into it (the
log row's column offsets from study.log.schema, the controller's refresh period), would keep
running the old code after that module changed. So the cache lives in a folder named after the
hash of every source file of sim/, controller/, study/ and data/ (`kernel_sources_sha256`),
under NUMBA_CACHE_DIR if it is set, else ~/.cache/bitelab/numba: any edit there starts a fresh
cache (the kernels compile again, ~15-20 s), never a stale one.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba

PACKAGES = ("sim", "controller", "study", "data")  # the kernels and every module whose constants they freeze
_ROOT = Path(__file__).resolve().parent.parent


def kernel_sources_sha256(root: Path = _ROOT) -> str:
    """sha256 over the paths and contents of every .py file of PACKAGES."""
    digest = hashlib.sha256()
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def _cache_dir() -> Path:
    base = Path(os.environ.get("NUMBA_CACHE_DIR") or Path.home() / ".cache" / "bitelab" / "numba")
    return base / kernel_sources_sha256()[:16]


numba.config.CACHE_DIR = str(_cache_dir())  # read when each cached kernel is defined, after this
JIT = dict(cache=True, nogil=True)  # no fastmath: the same seed gives the same bytes
