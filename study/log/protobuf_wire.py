"""Protobuf's wire format built from whole arrays, for the log's bulk messages (the transforms
for viewers): the bytes `SerializeToString` would give for the same values
(tests/test_log_format.py checks it), without a Python object per value.

`encoded(message_class, data)` wraps such bytes so that mcap_protobuf's Writer takes them like the
message itself (it registers the schema from the class's DESCRIPTOR).
"""

from __future__ import annotations

import functools

import numpy as np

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
    kept = np.concatenate([p_m.view(np.uint64) != 0, xyzw.view(np.uint64) != 0], axis=-1)  # (M, K, 7)
    stamps = [_field(1, _timestamp(t)) for t in np.asarray(t_s, dtype=float).tolist()]
    M, K = p_m.shape[:2]
    messages: list[bytes | None] = [None] * M
    # Messages with the same stamp length and the same values left out are laid out alike: one array
    # per such layout, a row per message (while each frame's payload is under 128 bytes: a 1-byte length).
    layouts: dict[tuple[int, bytes], list[int]] = {}
    for m, key in enumerate(np.packbits(kept.reshape(M, 7 * K), axis=1)):
        layouts.setdefault((len(stamps[m]), key.tobytes()), []).append(m)
    for (S, _), ms in layouts.items():
        keep_v, keep_r = kept[ms[0], :, :3], kept[ms[0], :, 3:]
        sizes = [S + len(f) + 4 + 9 * int(kv.sum() + kr.sum()) for f, kv, kr in zip(frames, keep_v, keep_r)]
        if max(sizes, default=0) >= 128:
            continue
        out = np.empty((len(ms), sum(2 + z for z in sizes)), dtype=np.uint8)
        stamp = np.frombuffer(b"".join(stamps[m] for m in ms), dtype=np.uint8).reshape(len(ms), S)
        at = 0
        for k, (frame, z) in enumerate(zip(frames, sizes)):
            v, r = vec[ms, k][:, keep_v[k]].reshape(len(ms), -1), rot[ms, k][:, keep_r[k]].reshape(len(ms), -1)
            for part in ((0x0A, z), stamp, np.frombuffer(frame, dtype=np.uint8), (0x22, v.shape[1]), v,
                         (0x2A, r.shape[1]), r):
                width = np.shape(part)[-1]
                out[:, at:at + width] = part
                at += width
        data, row = out.tobytes(), out.shape[1]
        for i, m in enumerate(ms):
            messages[m] = data[i * row:(i + 1) * row]
    for m in (m for m in range(M) if messages[m] is None):  # a long frame: frame by frame
        parts = []
        for k, frame in enumerate(frames):
            body = _field(4, vec[m, k][kept[m, k, :3]].tobytes()) + _field(5, rot[m, k][kept[m, k, 3:]].tobytes())
            payload = stamps[m] + frame + body
            parts.append(b"\x0a" + varint(len(payload)) + payload)
        messages[m] = b"".join(parts)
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
