"""Measurement (not a test): how big a study's trial files are, and what takes the bytes.

    .venv/bin/python benchmarks/log_size.py STUDY_DIR_OR_TRIAL_FILES...

Prints the median, smallest and largest trial file, the study's shared assets, and for the median
trial each topic's and each state field's share, each compressed alone with zstd (level 3, as the
MCAP chunks are), so the shares add up to about the file's size.
"""

from __future__ import annotations

import argparse
import collections
import statistics
from pathlib import Path

import zstandard
from mcap.reader import make_reader

from logging_cost import channel_bytes  # (benchmarks/, beside this script)
from study.log.schema import TOPIC_STATE, decoder_factories


def trial_files(paths: list[Path]) -> list[Path]:
    out = []
    for p in paths:
        out += sorted(p.glob("*/trials/*.mcap")) if p.is_dir() else [p]
    return out


def topic_sizes(path: Path) -> dict[str, int]:
    """Each topic's messages compressed alone (logging_cost.channel_bytes), and the attachments,
    which MCAP stores uncompressed."""
    with open(path, "rb") as f:
        attachments = {f"attachment {a.name}": len(a.data) for a in make_reader(f).iter_attachments()}
    return {**{topic: size for topic, _, _, size in channel_bytes(path)}, **attachments}


def state_field_sizes(path: Path) -> dict[str, int]:
    """Each stored state field's column bytes, as the file holds them, compressed alone."""
    parts = collections.defaultdict(list)
    with open(path, "rb") as f:
        for _, _, _, block in make_reader(f, decoder_factories=decoder_factories()).iter_decoded_messages(
                topics=[TOPIC_STATE]):
            for column in block.columns:
                parts[column.name].append(column.data)
    zstd = zstandard.ZstdCompressor(level=3)
    return {name: len(zstd.compress(b"".join(data))) for name, data in parts.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("paths", type=Path, nargs="+", help="study folders or trial files")
    args = ap.parse_args()
    files = trial_files(args.paths)
    if not files:
        raise SystemExit(f"no trial files in {[str(p) for p in args.paths]}")
    sizes = sorted((p.stat().st_size, p) for p in files)
    median_size, median_path = sizes[len(sizes) // 2]
    print(f"{len(files)} trial files: median {statistics.median(s for s, _ in sizes) / 1e6:.3f} MB, "
          f"smallest {sizes[0][0] / 1e6:.3f} MB, largest {sizes[-1][0] / 1e6:.3f} MB")
    for root in {p for p in args.paths if p.is_dir()}:
        assets = [a for a in (root / "assets").glob("*") if a.is_file()]
        print(f"{root}/assets: {len(assets)} files, {sum(a.stat().st_size for a in assets) / 1e6:.2f} MB")
    print(f"\nmedian trial {median_path} ({median_size / 1e6:.3f} MB), each part compressed alone:")
    for topic, size in sorted(topic_sizes(median_path).items(), key=lambda kv: -kv[1]):
        print(f"  {topic:32s} {size / 1e3:9.1f} kB")
    print("\n/controller/state by field:")
    for name, size in sorted(state_field_sizes(median_path).items(), key=lambda kv: -kv[1]):
        print(f"  {name:32s} {size / 1e3:9.1f} kB")


if __name__ == "__main__":
    main()
