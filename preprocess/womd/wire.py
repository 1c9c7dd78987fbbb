"""Protobuf wire-format helpers for the fast Scenario decoder.

Varints, field skipping, and fixed-layout record arrays read by numpy.

Why: pulling 23 000 ObjectStates out of a parsed Scenario attribute by attribute costs
35-70 ms in Python (docs/formats.md). On the wire, a run of repeated sub-messages of equal
encoded length and equal field layout (WOMD's ObjectStates: 59 bytes when valid, 11 when not;
MapPoints: 27 bytes) is a fixed-stride byte array, so numpy can view all of it at once with a
structured dtype. Every key byte, length byte and varint continuation bit of every record is
checked against the layout first; anything irregular raises `WireLayoutError` and the caller
falls back to the generic protobuf path.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.lib.recfunctions import structured_to_unstructured
from numpy.lib.stride_tricks import as_strided

WIRE_VARINT: Final[int] = 0
WIRE_I64: Final[int] = 1
WIRE_LEN: Final[int] = 2
WIRE_I32: Final[int] = 5


class WireLayoutError(Exception):
    """The bytes are not in the regular layout the fast path handles (use the generic path)."""


def read_varint(data: bytes, pos: int) -> tuple[int, int]:
    """Read an unsigned varint at `pos`; return (value, position after it)."""
    byte = data[pos]
    if byte < 0x80:
        return byte, pos + 1
    value = byte & 0x7F
    shift = 7
    pos += 1
    while True:
        byte = data[pos]
        value |= (byte & 0x7F) << shift
        pos += 1
        if byte < 0x80:
            return value, pos
        shift += 7
        if shift > 63:
            raise WireLayoutError("varint longer than 10 bytes")


def signed64(value: int) -> int:
    """Two's-complement reading of a varint as int64 (int32 negatives are sign-extended)."""
    return value - (1 << 64) if value >= 1 << 63 else value


def skip_field(data: bytes, pos: int, wire_type: int) -> int:
    """Position after the value of a field of `wire_type` starting at `pos`."""
    if wire_type == WIRE_VARINT:
        return read_varint(data, pos)[1]
    if wire_type == WIRE_I64:
        return pos + 8
    if wire_type == WIRE_LEN:
        length, pos = read_varint(data, pos)
        return pos + length
    if wire_type == WIRE_I32:
        return pos + 4
    raise WireLayoutError(f"unsupported wire type {wire_type}")


def scan_run(data: bytes, start: int, end: int) -> tuple[int, int]:
    """Count a run of repeated length-delimited fields of one key and one encoded length.

    Args:
        data: the message bytes.
        start: position of the first element's key byte (a one-byte key).
        end: end of the enclosing message.

    Returns:
        (count, stride): `count` consecutive elements of `stride` bytes each (key byte, one
        length byte, body) start at `start`; count >= 1.
    """
    length = data[start + 1]
    if length >= 0x80:
        raise WireLayoutError("sub-message of 128 bytes or more")
    stride = length + 2
    limit = start + ((end - start) // stride) * stride
    if limit <= start:
        raise WireLayoutError("sub-message runs past the end of its parent")
    keys = data[start:limit:stride]
    lengths = data[start + 1 : limit : stride]
    # Each element's length says where the next key is, so the chain is followed exactly:
    # the run ends at the first element whose key or length differs.
    n_keys = len(keys) - len(keys.lstrip(keys[:1]))
    n_lengths = len(lengths) - len(lengths.lstrip(lengths[:1]))
    return min(n_keys, n_lengths), stride


@dataclass(frozen=True)
class FieldSpec:
    """How to read one field of a fixed-layout sub-message.

    Attributes:
        name: output array name.
        kind: "f8" (double), "f4" (float), "varint" (unsigned, one or more bytes) or "msg"
            (a nested message whose fields are in `sub`).
        sub: the nested message's fields by number (kind "msg" only).
    """

    name: str
    kind: str
    sub: Mapping[int, FieldSpec] | None = None


_FIXED_WIDTH: Final[dict[str, tuple[int, str]]] = {"f8": (WIRE_I64, "<f8"), "f4": (WIRE_I32, "<f4")}


@dataclass(frozen=True)
class Layout:
    """A compiled fixed layout: where each field's value and each checked byte lies.

    Attributes:
        stride: bytes per record (key, length byte and body).
        values: (name, byte offset, numpy format) of each fixed-width value.
        varints: (name, byte offset, width) of each varint value.
        checks: (byte offset, expected byte) that every record must match.
    """

    stride: int
    values: tuple[tuple[str, int, str], ...]
    varints: tuple[tuple[str, int, int], ...]
    checks: tuple[tuple[int, int], ...]


def compile_layout(record: bytes, schema: Mapping[int, FieldSpec]) -> Layout:
    """Read the field layout off one record (key byte, length byte, body).

    Unknown fields are allowed (their key and length bytes are checked, values ignored).
    """
    values: list[tuple[str, int, str]] = []
    varints: list[tuple[str, int, int]] = []
    # The key and length bytes (offsets 0, 1) were checked by `scan_run` for each run; runs of
    # different keys (a lane's polyline, a crosswalk's polygon) share one array.
    checks: list[tuple[int, int]] = []
    _compile_body(record, 2, len(record), schema, values, varints, checks)
    return Layout(len(record), tuple(values), tuple(varints), tuple(checks))


def _compile_body(
    record: bytes,
    pos: int,
    end: int,
    schema: Mapping[int, FieldSpec],
    values: list[tuple[str, int, str]],
    varints: list[tuple[str, int, int]],
    checks: list[tuple[int, int]],
) -> None:
    while pos < end:
        key = record[pos]
        if key >= 0x80:
            raise WireLayoutError("field number above 15 in a fixed-layout message")
        checks.append((pos, key))
        pos += 1
        number, wire_type = key >> 3, key & 7
        spec = schema.get(number)
        if spec is None:  # unknown field: its bytes must only be skippable the same way
            if wire_type == WIRE_LEN:
                if record[pos] >= 0x80:
                    raise WireLayoutError("unknown field of 128 bytes or more")
                checks.append((pos, record[pos]))
            elif wire_type == WIRE_VARINT:
                width = read_varint(record, pos)[1] - pos
                varints.append(("", pos, width))
            pos = skip_field(record, pos, wire_type)
            if pos > end:
                raise WireLayoutError("field runs past the end of its message")
            continue
        if spec.kind in _FIXED_WIDTH:
            expected_wire, fmt = _FIXED_WIDTH[spec.kind]
            if wire_type != expected_wire:
                raise WireLayoutError(f"field {spec.name} has wire type {wire_type}")
            values.append((spec.name, pos, fmt))
            pos += 8 if wire_type == WIRE_I64 else 4
        elif spec.kind == "varint":
            if wire_type != WIRE_VARINT:
                raise WireLayoutError(f"field {spec.name} has wire type {wire_type}")
            width = read_varint(record, pos)[1] - pos
            varints.append((spec.name, pos, width))
            pos += width
        elif spec.kind == "msg" and spec.sub is not None:
            if wire_type != WIRE_LEN or record[pos] >= 0x80:
                raise WireLayoutError(f"field {spec.name} is not a short sub-message")
            checks.append((pos, record[pos]))
            sub_end = pos + 1 + record[pos]
            _compile_body(record, pos + 1, sub_end, spec.sub, values, varints, checks)
            pos = sub_end
        else:
            raise ValueError(f"unknown field kind {spec.kind!r}")
        if pos > end:
            raise WireLayoutError("field runs past the end of its message")


def gather_records(data: bytes, positions: np.ndarray, stride: int) -> np.ndarray:
    """Copy the `stride`-byte records starting at byte `positions` into one array.

    A void-dtype view of `data` with a one-byte stride makes every byte offset an element,
    so one fancy-indexing call copies all records (8 568 states of 61 bytes: ~50 us, where
    joining the bytes of ~400 runs took 3x longer).

    Returns:
        (N * stride,) uint8, contiguous, records in the order of `positions`.

    Raises:
        IndexError: a record would run past the end of `data`.
    """
    if len(data) < stride:
        raise IndexError("record longer than the data")
    base = np.frombuffer(data, dtype=f"V{stride}", count=len(data) // stride)
    every_offset = as_strided(base, shape=(len(data) - stride + 1,), strides=(1,))
    return every_offset[positions].view(np.uint8)


@dataclass
class Columns:
    """Decoded fields of N fixed-layout records.

    Attributes:
        values: name -> (N,) array, one per decoded field (views into the records for the
            fixed-width fields).
        view: (N,) structured view of the records with every fixed-width field, or None.
    """

    values: dict[str, np.ndarray]
    view: np.ndarray | None

    def block(self, names: tuple[str, ...]) -> np.ndarray | None:
        """(N, len(names)) copy of fixed-width fields of one type, or None if not possible.

        One call into numpy's structured_to_unstructured: about 2x faster than filling the
        columns one by one (a uint8 reshape-and-copy is 4x slower still).
        """
        view = self.view
        if view is None or view.dtype.names is None:
            return None
        fields: Mapping[str, Any] = view.dtype.fields or {}
        if any(name not in fields for name in names):
            return None
        if len({fields[name][0] for name in names}) != 1:
            return None
        return structured_to_unstructured(view[list(names)])


def decode_layout(records: bytes | np.ndarray, layout: Layout) -> Columns:
    """Read every record of a fixed-stride byte array with `layout`, after checking it.

    Args:
        records: N * layout.stride bytes (bytes or a contiguous uint8 array).
        layout: from `compile_layout` on one of the records.

    Returns:
        The columns: float64/float32 for fixed-width values, int64 for varints (wrapping as
        int64, i.e. two's complement for negative int32/int64 values).

    Raises:
        WireLayoutError: some record's key, length or varint bytes differ from the layout.
    """
    stride = layout.stride
    count = len(records) // stride
    raw = np.frombuffer(records, dtype=np.uint8, count=count * stride).reshape(count, stride)
    offsets = [o for o, _ in layout.checks]
    expected = np.fromiter((b for _, b in layout.checks), dtype=np.uint8, count=len(offsets))
    if not (raw[:, offsets] == expected).all():
        raise WireLayoutError("records differ in field layout")
    values: dict[str, np.ndarray] = {}
    for name, offset, width in layout.varints:
        cols = raw[:, offset : offset + width].astype(np.int64)
        continuation = cols >= 0x80
        if continuation[:, -1].any() or (width > 1 and not continuation[:, :-1].all()):
            raise WireLayoutError("varint widths differ between records")
        if name:
            shifts = np.arange(0, 7 * width, 7, dtype=np.int64)
            values[name] = ((cols & 0x7F) << shifts).sum(axis=1) if width > 1 else cols[:, 0]
    view = None
    if layout.values:
        dtype = np.dtype(
            {
                "names": [v[0] for v in layout.values],
                "formats": [v[2] for v in layout.values],
                "offsets": [v[1] for v in layout.values],
                "itemsize": stride,
            }
        )
        view = np.frombuffer(records, dtype=dtype, count=count)
        for name, _, _ in layout.values:
            values[name] = view[name]
    return Columns(values, view)
