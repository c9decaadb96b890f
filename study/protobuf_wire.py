"""Protobuf's wire format built from whole arrays, for the log's bulk messages (the 1 kHz state
blocks, the transforms for viewers): the bytes `SerializeToString` would give for the same values
(tests/test_log_format.py checks it), without a Python object per value.

`encoded(message_class, data)` wraps such bytes so that mcap_protobuf's Writer takes them like the
message itself (it registers the schema from the class's DESCRIPTOR).
"""

from __future__ import annotations

import functools
import struct

import numpy as np

from study.log_schema import STATE_FIELDS


def varint(value: int) -> bytes:
    """A non-negative integer as a protobuf varint."""
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def _field(number: int, payload: bytes) -> bytes:
    """A length-delimited field (sub-message, string, packed array)."""
    return varint(number << 3 | 2) + varint(len(payload)) + payload


def packed_field(number: int, values: np.ndarray, typ: str) -> bytes:
    """One packed repeated field ("double", "float" or "uint32"); nothing when empty."""
    if len(values) == 0:
        return b""
    if typ == "double":
        data = values.astype("<f8").tobytes()
    elif typ == "float":
        data = values.astype("<f4").tobytes()
    else:  # uint32: varints, one byte each below 128 (phase indices, flags)
        ints = values.astype(np.uint64)
        data = ints.astype(np.uint8).tobytes() if ints.max() < 128 else b"".join(varint(int(v)) for v in ints)
    return _field(number, data)


def encode_state_block(cols: dict[str, np.ndarray], start: int, stop: int) -> bytes:
    """bitelab.StateBlock of ticks [start, stop) of the STATE_FIELDS columns: field n = 1, then the
    fields from 2 on, in field order."""
    n = stop - start
    parts = [b"\x08" + varint(n)] if n else []
    for number, (name, typ, _, _) in enumerate(STATE_FIELDS, start=2):
        parts.append(packed_field(number, cols[name][start:stop].ravel(), typ))
    return b"".join(parts)


def _doubles(values: np.ndarray) -> bytes:
    """Fields 1.. of doubles, proto3 style: a value whose bits are all zero is left out."""
    return b"".join(struct.pack("<Bd", (i + 1) << 3 | 1, v) for i, v in enumerate(values.tolist())
                    if struct.pack("<d", v) != b"\x00" * 8)


def _timestamp(t_s: float) -> bytes:
    """google.protobuf.Timestamp of t_s (seconds, nanos), zeros left out."""
    ns = int(round(t_s * 1e9))
    seconds, nanos = ns // 1_000_000_000, ns % 1_000_000_000
    return (b"\x08" + varint(seconds) if seconds else b"") + (b"\x10" + varint(nanos) if nanos else b"")


def encode_frame_transforms(t_s: np.ndarray, parent: str, names: tuple[str, ...], p_m: np.ndarray,
                            quat_wxyz: np.ndarray) -> list[bytes]:
    """foxglove.FrameTransforms, one message per sample: p_m (M, K, 3) and quat_wxyz (M, K, 4) of the
    K frames `names` in `parent` at t_s (M,). Quaternions go out in foxglove's x, y, z, w order."""
    xyzw = np.asarray(quat_wxyz, dtype=float)[..., [1, 2, 3, 0]]
    p_m = np.asarray(p_m, dtype=float)
    frames = [_field(2, parent.encode()) + _field(3, name.encode()) for name in names]
    # translation (27 bytes) and rotation (36 bytes) of every frame at once where no value is zero
    vec = np.zeros(p_m.shape[:2], dtype=[("t1", "u1"), ("x", "<f8"), ("t2", "u1"), ("y", "<f8"), ("t3", "u1"), ("z", "<f8")])
    rot = np.zeros(p_m.shape[:2], dtype=[("t1", "u1"), ("x", "<f8"), ("t2", "u1"), ("y", "<f8"), ("t3", "u1"), ("z", "<f8"),
                                          ("t4", "u1"), ("w", "<f8")])
    for i, axis in enumerate("xyz"):
        vec[f"t{i + 1}"], vec[axis] = (i + 1) << 3 | 1, p_m[..., i]
    for i, axis in enumerate("xyzw"):
        rot[f"t{i + 1}"], rot[axis] = (i + 1) << 3 | 1, xyzw[..., i]
    dense = (np.concatenate([p_m, xyzw], axis=-1).view(np.uint64) != 0).all(axis=-1)
    vec_bytes, rot_bytes = vec.tobytes(), rot.tobytes()
    messages = []
    for m, t in enumerate(np.asarray(t_s, dtype=float).tolist()):
        stamp = _field(1, _timestamp(t))
        parts = []
        for k, frame in enumerate(frames):
            j = m * len(frames) + k
            if dense[m, k]:
                body = b"\x22\x1b" + vec_bytes[27 * j:27 * j + 27] + b"\x2a\x24" + rot_bytes[36 * j:36 * j + 36]
            else:
                body = _field(4, _doubles(p_m[m, k])) + _field(5, _doubles(xyzw[m, k]))
            parts.append(_field(1, stamp + frame + body))
        messages.append(b"".join(parts))
    return messages


class _Encoded:
    """Bytes of a message already encoded; SerializeToString gives them back."""

    DESCRIPTOR = None

    def __init__(self, data: bytes):
        self._data = data

    def SerializeToString(self) -> bytes:  # noqa: N802 (protobuf's name)
        return self._data


@functools.cache
def _encoded_type(message_class) -> type:
    return type(f"Encoded{message_class.__name__}", (_Encoded,), {"DESCRIPTOR": message_class.DESCRIPTOR})


def encoded(message_class, data: bytes) -> _Encoded:
    """`data`, the wire format of a `message_class`, as an object mcap_protobuf's Writer takes."""
    return _encoded_type(message_class)(data)
