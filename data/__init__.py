"""bitelab's data files (TOML, MJCF), shipped with the package as `bitelab_data`."""

from __future__ import annotations

import copy
import functools
import tomllib
from importlib.resources import files
from pathlib import Path
from typing import Any


class DataFileError(ValueError):
    """A data file is missing, malformed, or holds a value outside what is allowed."""


def data_path(name: str) -> Path:
    """Path of the shipped data file `name` (e.g. "foods.toml")."""
    return Path(str(files(__name__).joinpath(name)))


def load_toml(path: Path | str) -> dict[str, Any]:
    """Parse a TOML file; a missing or malformed file raises DataFileError naming it.

    Parsed once per version of the file in a process (keyed on its path, size and modification
    time: a trial reads the same few files); each call gets its own copy."""
    path = Path(path)
    try:
        st = path.stat()
        return copy.deepcopy(_parse_toml(str(path), st.st_size, st.st_mtime_ns))
    except FileNotFoundError:
        raise DataFileError(f"{path}: file not found") from None
    except tomllib.TOMLDecodeError as e:
        raise DataFileError(f"{path}: malformed TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise DataFileError(f"{path}: not UTF-8 text (byte {e.start}): TOML files must be UTF-8") from None
    except (IsADirectoryError, PermissionError) as e:
        raise DataFileError(f"{path}: cannot be read as a file: {e.strerror}") from None


@functools.lru_cache(maxsize=64)
def _parse_toml(path: str, size: int, mtime_ns: int) -> dict[str, Any]:
    with open(path, "rb") as f:
        return tomllib.load(f)


def require_keys(table: dict[str, Any], keys: tuple[str, ...], where: str) -> None:
    """Raise DataFileError unless `table` has exactly the keys `keys`."""
    missing = [k for k in keys if k not in table]
    unknown = [k for k in table if k not in keys]
    if missing or unknown:
        raise DataFileError(
            f"{where}: missing keys {missing} / unknown keys {unknown}; expected exactly {list(keys)}"
        )


def load_table(path: Path | str, section: str, needed_by: str = "") -> tuple[dict[str, Any], str]:
    """The [section] table of a TOML file and where it is ("PATH: [section]", for messages);
    DataFileError if it is missing (`needed_by` says who needs it)."""
    table, where = load_toml(path).get(section), f"{path}: [{section}]"
    if not isinstance(table, dict):
        raise DataFileError(f"{where}: missing" + (f"; {needed_by} needs it" if needed_by else ""))
    return table, where


def load_named_tables(path: Path | str, section: str, keys: tuple[str, ...]) -> dict[str, dict[str, Any]]:
    """The [section.NAME] tables of a TOML file, each checked to hold exactly `keys`."""
    raw = load_toml(path).get(section)
    if not isinstance(raw, dict) or not raw:
        raise DataFileError(f"{path}: needs [{section}.NAME] tables")
    for name, table in raw.items():
        require_keys(table, keys, f"{path}: [{section}.{name}]")
    return raw
