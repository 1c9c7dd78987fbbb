"""TFRecord framing: stream records out of a file, verifying both CRCs, and write them back.

A record on disk is (docs/formats.md)::

    uint64 length (little-endian) | uint32 masked crc32c(length bytes)
    | data | uint32 masked crc32c(data)

with masked(crc) = ((crc >> 15) | (crc << 17)) + 0xA282EAD8 (mod 2**32), crc32c = Castagnoli.
WOMD shards are uncompressed, so compressed TFRecords are not supported.

Reading streams through a buffered file: one record's bytes are in memory at a time, whatever
the size of the shard.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Final

from preprocess.errors import CorruptRecordError
from rapio.atomic import atomic_path

HEADER_BYTES: Final[int] = 12
"""uint64 length + uint32 masked crc of the length."""
FOOTER_BYTES: Final[int] = 4
"""uint32 masked crc of the data."""
_MASK_DELTA: Final[int] = 0xA282EAD8
_LENGTH = struct.Struct("<Q")
_CRC = struct.Struct("<I")
_HEADER = struct.Struct("<QI")


def _crc32c_table() -> list[int]:
    """Byte-wise lookup table of the reflected Castagnoli polynomial 0x82F63B78."""
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x82F63B78 if crc & 1 else crc >> 1
        table.append(crc)
    return table


def crc32c_pure(data: bytes | memoryview) -> int:
    """CRC32C (Castagnoli) in pure Python: the fallback when `google_crc32c` is missing.

    About 100x slower than the C extension; correct on any input.
    """
    table = _PURE_TABLE
    crc = 0xFFFFFFFF
    for byte in bytes(data):
        crc = table[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


_PURE_TABLE: Final[list[int]] = _crc32c_table()

try:  # The C extension: a pure-Python CRC over a 1 MB scenario would dominate decode time.
    import google_crc32c as _google_crc32c

    def crc32c(data: bytes | memoryview) -> int:
        """CRC32C (Castagnoli) of `data`, computed by the `google_crc32c` C extension."""
        return int(_google_crc32c.value(bytes(data) if isinstance(data, memoryview) else data))

except ImportError:  # pragma: no cover - exercised only where the package is absent
    crc32c = crc32c_pure


def masked_crc32c(data: bytes | memoryview) -> int:
    """TFRecord's masked CRC32C of `data` (uint32)."""
    crc = crc32c(data)
    return ((((crc >> 15) | (crc << 17)) & 0xFFFFFFFF) + _MASK_DELTA) & 0xFFFFFFFF


@dataclass(frozen=True)
class RawRecord:
    """One TFRecord's payload and where it lies in its file.

    Attributes:
        index: 0-based record index in the file.
        offset: byte offset of the record's header in the file.
        data: the payload bytes (the serialized proto).
    """

    index: int
    offset: int
    data: bytes


def iter_records(path: str | Path, verify_crc: bool = True) -> Iterator[RawRecord]:
    """Stream the records of one uncompressed TFRecord file.

    Args:
        path: the TFRecord file.
        verify_crc: check both masked CRC32C of every record (on by default; off only for
            benchmarks of the rest of the pipeline).

    Yields:
        RawRecord per record, in file order.

    Raises:
        CorruptRecordError: empty file, truncated header or data, a length beyond the end of
            the file, or a CRC mismatch; the message names the file, record index and offset.
            Records before the broken one have been yielded already.
    """
    path = Path(path)
    size = os.path.getsize(path)
    if size == 0:
        raise CorruptRecordError(path, "empty file (no TFRecord records)", 0, 0)
    with open(path, "rb", buffering=1 << 20) as stream:
        yield from _iter_stream(stream, path, size, verify_crc)


def _iter_stream(stream: BinaryIO, path: Path, size: int, verify_crc: bool) -> Iterator[RawRecord]:
    offset = 0
    index = 0
    while offset < size:
        header = stream.read(HEADER_BYTES)
        if len(header) < HEADER_BYTES:
            raise CorruptRecordError(
                path,
                f"truncated record header: {len(header)} of {HEADER_BYTES} bytes before the end",
                index,
                offset,
            )
        length, length_crc = _HEADER.unpack(header)
        if verify_crc and masked_crc32c(header[:8]) != length_crc:
            raise CorruptRecordError(
                path, f"length CRC mismatch (length field reads {length})", index, offset
            )
        end = offset + HEADER_BYTES + length + FOOTER_BYTES
        if end > size:
            raise CorruptRecordError(
                path,
                f"record length {length} runs beyond the end of the file "
                f"({size - offset - HEADER_BYTES} bytes left after the header): truncated file",
                index,
                offset,
            )
        data = stream.read(length)
        footer = stream.read(FOOTER_BYTES)
        if len(data) < length or len(footer) < FOOTER_BYTES:  # file shrank while reading
            raise CorruptRecordError(path, "truncated record data", index, offset)
        if verify_crc and masked_crc32c(data) != _CRC.unpack(footer)[0]:
            raise CorruptRecordError(path, f"data CRC mismatch ({length} bytes)", index, offset)
        yield RawRecord(index=index, offset=offset, data=data)
        offset = end
        index += 1


def read_first_record(path: str | Path, verify_crc: bool = True) -> RawRecord:
    """Return the first record of a file (format detection reads only this one).

    Raises:
        CorruptRecordError: as `iter_records`.
    """
    for record in iter_records(path, verify_crc=verify_crc):
        return record
    raise CorruptRecordError(path, "no records", 0, 0)  # unreachable: empty files raise above


def encode_record(data: bytes) -> bytes:
    """One record's framing around `data`: header, data, footer."""
    length = _LENGTH.pack(len(data))
    return length + _CRC.pack(masked_crc32c(length)) + data + _CRC.pack(masked_crc32c(data))


def write_records(path: str | Path, records: Iterable[bytes]) -> int:
    """Write `records` as one uncompressed TFRecord file, atomically.

    The file is written under a temporary name in the same directory and renamed into place
    when complete, so a reader never sees half a file.

    Returns:
        The number of records written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    count = 0
    with atomic_path(path) as tmp, open(tmp, "wb") as out:
        for data in records:
            out.write(encode_record(data))
            count += 1
    return count
