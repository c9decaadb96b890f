"""Protobuf's wire format built from whole arrays, for the log's bulk messages (the 1 kHz state
blocks, the transforms for viewers): the bytes `SerializeToString` would give for the same values
(tests/test_log_format.py checks it), without a Python object per value.

`encoded(message_class, data)` wraps such bytes so that mcap_protobuf's Writer takes them like the
message itself (it registers the schema from the class's DESCRIPTOR).
"""

from __future__ import annotations

import functools

import numpy as np

from study.log_schema import STATE_FIELDS


_ONE_BYTE = [bytes((v,)) for v in range(128)]


def varint(value: int) -> bytes:
    """A non-negative integer as a protobuf varint."""
    if value < 128:
        return _ONE_BYTE[value]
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


def encode_state_blocks(cols: dict[str, np.ndarray], block_ticks: int) -> list[bytes]:
    """The STATE_FIELDS columns (n, width) as StateBlocks of `block_ticks` ticks (the last one
    shorter): each field's values encoded once for all blocks, then cut."""
    n = len(cols["t_s"])
    starts = list(range(0, n, block_ticks))
    per_field = []  # (field number, typ, width, that field's bytes for all ticks or None)
    for number, (name, typ, width, _) in enumerate(STATE_FIELDS, start=2):
        values = cols[name].reshape(n, width)
        if typ == "uint32" and values.size and values.max() >= 128:
            per_field.append((number, typ, width, values))  # multi-byte varints: per block
        else:
            dtype = {"double": "<f8", "float": "<f4", "uint32": np.uint8}[typ]
            per_field.append((number, typ, width, values.astype(dtype).tobytes()))
    blocks = []
    for start in starts:
        stop = min(start + block_ticks, n)
        parts = [b"\x08" + varint(stop - start)]
        for number, typ, width, data in per_field:
            if isinstance(data, np.ndarray):
                parts.append(packed_field(number, data[start:stop].ravel(), typ))
                continue
            size = {"double": 8, "float": 4, "uint32": 1}[typ] * width
            parts.append(_field(number, data[start * size:stop * size]))
        blocks.append(b"".join(parts))
    return blocks


def _timestamp(t_s: float) -> bytes:
    """google.protobuf.Timestamp of t_s (seconds, nanos), zeros left out."""
    ns = int(round(t_s * 1e9))
    seconds, nanos = ns // 1_000_000_000, ns % 1_000_000_000
    return (b"\x08" + varint(seconds) if seconds else b"") + (b"\x10" + varint(nanos) if nanos else b"")


def _tagged_doubles(values: np.ndarray) -> np.ndarray:
    """(..., n) doubles as (..., n, 9) bytes: each value behind its field tag (fields 1..n, wire type 1)."""
    out = np.empty(values.shape + (9,), dtype=np.uint8)
    out[..., 0] = (np.arange(values.shape[-1]) + 1) << 3 | 1
    out[..., 1:] = np.ascontiguousarray(values, dtype="<f8")[..., None].view(np.uint8)
    return out


def encode_frame_transforms(t_s: np.ndarray, parent: str, names: tuple[str, ...], p_m: np.ndarray,
                            quat_wxyz: np.ndarray) -> list[bytes]:
    """foxglove.FrameTransforms, one message per sample: p_m (M, K, 3) and quat_wxyz (M, K, 4) of the
    K frames `names` in `parent` at t_s (M,). Quaternions go out in foxglove's x, y, z, w order; a
    double whose bits are all zero is left out (proto3)."""
    xyzw = np.asarray(quat_wxyz, dtype=float)[..., [1, 2, 3, 0]]
    p_m = np.asarray(p_m, dtype=float)
    frames = [_field(2, parent.encode()) + _field(3, name.encode()) for name in names]
    vec, rot = _tagged_doubles(p_m), _tagged_doubles(xyzw)  # (M, K, 3, 9), (M, K, 4, 9)
    vec_kept, rot_kept = p_m.view(np.uint64) != 0, xyzw.view(np.uint64) != 0
    dense = vec_kept.all(axis=-1) & rot_kept.all(axis=-1)
    # a frame's body: translation (field 4, 27 bytes) then rotation (field 5, 36 bytes), 67 bytes in all
    M, K = p_m.shape[:2]
    bodies = np.empty((M, K, 67), dtype=np.uint8)
    bodies[..., 0:2] = (0x22, 27)
    bodies[..., 2:29] = vec.reshape(M, K, 27)
    bodies[..., 29:31] = (0x2A, 36)
    bodies[..., 31:67] = rot.reshape(M, K, 36)
    dense_bodies = bodies.tobytes()
    messages = []
    for m, t in enumerate(np.asarray(t_s, dtype=float).tolist()):
        stamp = _field(1, _timestamp(t))
        parts = []
        for k, frame in enumerate(frames):
            if dense[m, k]:
                j = 67 * (m * K + k)
                body = dense_bodies[j:j + 67]
            else:
                body = (_field(4, vec[m, k][vec_kept[m, k]].tobytes()) + _field(5, rot[m, k][rot_kept[m, k]].tobytes()))
            payload = stamp + frame + body
            parts.append(b"\x0a" + varint(len(payload)) + payload)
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
