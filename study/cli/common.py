"""What the CLI's commands share: the console and how a command fails (exit 2 for bad input, 1 for a
failing machine), and the checks of output paths made before anything runs."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape

console = Console()


def fail(message: str) -> None:
    """Bad input: say what and what is allowed, exit with code 2."""
    console.print(f"[bold red]error:[/] {escape(message)}")  # (messages quote TOML tables, [method.NAME], and '.[ray]')
    raise typer.Exit(code=2)


def fail_machine(message: str) -> None:
    """The machine failed (disk full, permissions changed underway): say what, exit with code 1."""
    console.print(f"[bold red]error:[/] {escape(message)}")
    raise typer.Exit(code=1)


def check_choice(value: str, allowed: list[str], option: str) -> str:
    if value not in allowed:
        fail(f"{option} {value!r} is not known; allowed: {', '.join(allowed)}")
    return value


def check_new_output_file(path: Path, option: str = "--out", suffix: str | None = None, kind: str = "") -> Path:
    """The output file must not exist yet, must end in `suffix` if one is given (`kind` says what
    such a file is), and its folder must be writable (created if missing)."""
    path = Path(path)
    if suffix is not None and path.suffix != suffix:
        fail(f"{option} {str(path)!r} must name an {suffix} file{f' ({kind})' if kind else ''}")
    if path.exists():
        fail(f"{option} {str(path)!r} already exists; bitelab never overwrites a recording (choose a new path)")
    parent = path.parent if str(path.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        fail(f"{option} {str(path)!r}: cannot create folder {str(parent)!r} ({e.strerror})")
    if not os.access(parent, os.W_OK):
        fail(f"{option} {str(path)!r}: folder {str(parent)!r} is not writable")
    from study.log.writer import partial_path

    probe = partial_path(path)  # proven writable before anything is simulated
    try:
        with open(probe, "wb"):
            pass
        probe.unlink()
    except OSError as e:
        fail(f"{option} {str(path)!r}: cannot write a file in {str(parent)!r} ({e.strerror})")
    return path


def check_output_folder(path: Path, option: str = "--out") -> Path:
    """An output folder: a folder or a path one can be made at, in which a file can be written."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        fail(f"{option} {str(path)!r} is a file, not a folder; give a folder for the outputs")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as e:
        fail(f"{option} {str(path)!r}: cannot write in this folder ({e.strerror})")
    return path


METHODS_OPTION_HELP = ("A methods TOML whose [method.NAME] tables are added to data/methods.toml's (e.g. the "
                       "methods.toml `bitelab tune` writes); repeat for more.")


def load_methods_checked(extra: Sequence[Path] | None = None, option: str = "--methods") -> dict:
    """data/methods.toml's methods and those of the `extra` files, or exit 2 naming what is wrong."""
    from bitelab_data import DataFileError
    from controller.config import load_methods

    extra = [Path(p) for p in extra or ()]
    for path in extra:
        if not path.is_file():
            fail(f"{option} {str(path)!r} is not a file; give a methods TOML with [method.NAME] tables like "
                 f"data/methods.toml (e.g. the methods.toml `bitelab tune` writes)")
    try:
        return load_methods(extra=extra)
    except DataFileError as e:
        fail(str(e))
