"""numba's options for bitelab's compiled kernels (sim.kernels, controller.compiled,
study.trial.closed_loop), with an on-disk cache that cannot go stale.

numba's `cache=True` keys a function's cached machine code on its own source file only: a kernel
that calls a kernel of another module, or has another module's constants frozen into it (the
log row's column offsets from study.log.schema, the controller's refresh period), would keep
running the old code after that module changed. So the cache lives in a folder named after the
hash of every source file the kernel modules import, directly or not (`kernel_sources_sha256`),
under NUMBA_CACHE_DIR if it is set, else ~/.cache/bitelab/numba: any edit there starts a fresh
cache (the kernels compile again, ~20 s), never a stale one; an edit of the CLI or the study
session, which no kernel module imports, keeps the cache.
"""

from __future__ import annotations

import ast
import hashlib
import os
from pathlib import Path

import numba

KERNEL_MODULES = ("sim.kernels", "controller.compiled", "study.trial.closed_loop", "study.log.state_planes")
_PACKAGE_DIRS = {"sim": "sim", "controller": "controller", "study": "study", "analysis": "analysis",
                 "bitelab_data": "data"}
_ROOT = Path(__file__).resolve().parent.parent


def _source(module: str, root: Path) -> Path | None:
    """The file of one of bitelab's modules (a package's __init__.py), None for any other module."""
    top, *rest = module.split(".")
    if top not in _PACKAGE_DIRS:
        return None
    base = root.joinpath(_PACKAGE_DIRS[top], *rest)
    return next((p for p in (base / "__init__.py", base.with_suffix(".py")) if p.is_file()), None)


def _imported(path: Path, module: str) -> set[str]:
    """Every module an import statement of `path` (anywhere in it) names, with each parent package."""
    package = (module if path.name == "__init__.py" else module.rpartition(".")[0]).split(".")
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_bytes())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[:len(package) - node.level + 1] + ([base] if base else []))
            names.add(base)
            names.update(f"{base}.{alias.name}" for alias in node.names)  # (`from pkg import module`)
    parts = [name.split(".") for name in names]
    return {".".join(p[:i]) for p in parts for i in range(1, len(p) + 1)}


def kernel_import_closure(root: Path = _ROOT) -> dict[Path, str]:
    """bitelab's source files that KERNEL_MODULES import, directly or through each other: path -> module."""
    closure: dict[Path, str] = {}
    todo = list(KERNEL_MODULES)
    while todo:
        module = todo.pop()
        path = _source(module, root)
        if path is None or path in closure:
            continue
        closure[path] = module
        todo.extend(_imported(path, module))
    return closure


def kernel_sources_sha256(root: Path = _ROOT) -> str:
    """sha256 over the paths and contents of the files of kernel_import_closure."""
    digest = hashlib.sha256()
    for path in sorted(kernel_import_closure(root)):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def cache_dir() -> Path:
    """The folder of this source's cached kernels."""
    base = Path(os.environ.get("NUMBA_CACHE_DIR") or Path.home() / ".cache" / "bitelab" / "numba")
    return base / kernel_sources_sha256()[:16]


numba.config.CACHE_DIR = str(cache_dir())  # read when each cached kernel is defined, after this
JIT = dict(cache=True, nogil=True)  # no fastmath: the same seed gives the same bytes
