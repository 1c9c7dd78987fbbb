"""TFRecord framing: CRC32C known answers, round trips, and every corruption's message."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from preprocess.errors import CorruptRecordError
from preprocess.womd.tfrecord import (
    crc32c,
    crc32c_pure,
    encode_record,
    iter_records,
    masked_crc32c,
    read_first_record,
    write_records,
)

RECORDS = [b"first record", b"", b"\x00\xff" * 300, b"last"]


def _offsets(records: list[bytes]) -> list[int]:
    out, pos = [], 0
    for data in records:
        out.append(pos)
        pos += 16 + len(data)
    return out


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (b"", 0x00000000),
        (b"123456789", 0xE3069283),  # the CRC-32C check value (RFC 3720 appendix)
        (b"\x00" * 32, 0x8A9136AA),  # RFC 3720 B.4: 32 bytes of zeros
        (b"\xff" * 32, 0x62A8AB43),  # RFC 3720 B.4: 32 bytes of 0xFF
    ],
    ids=["empty", "check-value", "zeros", "ones"],
)
def test_crc32c_known_answers(data: bytes, expected: int) -> None:
    assert crc32c(data) == expected
    assert crc32c_pure(data) == expected


def test_masked_crc_is_the_tfrecord_mask() -> None:
    crc = crc32c(b"123456789")
    expected = ((((crc >> 15) | (crc << 17)) & 0xFFFFFFFF) + 0xA282EAD8) & 0xFFFFFFFF
    assert masked_crc32c(b"123456789") == expected


def test_encode_record_layout() -> None:
    framed = encode_record(b"abc")
    assert len(framed) == 12 + 3 + 4
    assert struct.unpack("<Q", framed[:8])[0] == 3
    assert struct.unpack("<I", framed[8:12])[0] == masked_crc32c(framed[:8])
    assert framed[12:15] == b"abc"
    assert struct.unpack("<I", framed[15:])[0] == masked_crc32c(b"abc")


def test_round_trip_with_indices_and_offsets(tmp_path: Path) -> None:
    path = tmp_path / "a.tfrecord"
    assert write_records(path, RECORDS) == len(RECORDS)
    got = list(iter_records(path))
    assert [r.data for r in got] == RECORDS
    assert [r.index for r in got] == [0, 1, 2, 3]
    assert [r.offset for r in got] == _offsets(RECORDS) == [0, 28, 44, 660]
    assert read_first_record(path).data == RECORDS[0]


def test_writer_is_atomic_and_leaves_no_temp_files(tmp_path: Path) -> None:
    path = tmp_path / "out.tfrecord"
    write_records(path, [b"old"])

    def failing() -> object:
        yield b"new"
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        write_records(path, failing())  # type: ignore[arg-type]
    assert [r.data for r in iter_records(path)] == [b"old"]  # the old file is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.tfrecord"]


def _write_raw(tmp_path: Path, raw: bytes) -> Path:
    path = tmp_path / "bad.tfrecord"
    path.write_bytes(raw)
    return path


def _good_prefix() -> bytes:
    return encode_record(b"good zero") + encode_record(b"good one")


PREFIX_END = 2 * 16 + len(b"good zero") + len(b"good one")  # = 49


def _flip(raw: bytes, pos: int) -> bytes:
    return raw[:pos] + bytes([raw[pos] ^ 0x01]) + raw[pos + 1 :]


@pytest.mark.parametrize(
    ("make_tail", "reason"),
    [
        (lambda: encode_record(b"third")[:7], "truncated record header: 7 of 12 bytes"),
        (lambda: encode_record(b"third")[:-1], "runs beyond the end of the file"),
        (lambda: encode_record(b"third")[:14], "runs beyond the end of the file"),
        (lambda: _flip(encode_record(b"third"), 0), "length CRC mismatch"),
        (lambda: _flip(encode_record(b"third"), 9), "length CRC mismatch"),
        (lambda: _flip(encode_record(b"third"), 13), "data CRC mismatch"),
        (lambda: _flip(encode_record(b"third"), 18), "data CRC mismatch"),
    ],
    ids=[
        "truncated-header",
        "truncated-footer",
        "truncated-data",
        "length-bit-flip",
        "length-crc-bit-flip",
        "data-bit-flip",
        "data-crc-bit-flip",
    ],
)
def test_corruption_names_file_record_and_offset(tmp_path: Path, make_tail, reason: str) -> None:
    path = _write_raw(tmp_path, _good_prefix() + make_tail())
    seen = []
    with pytest.raises(CorruptRecordError) as info:
        for record in iter_records(path):
            seen.append(record.data)
    assert seen == [b"good zero", b"good one"]  # good records before the break are read
    err = info.value
    assert (err.record_index, err.byte_offset) == (2, PREFIX_END)
    assert str(err).startswith(f"{path}: record 2 at byte 49: ")
    assert reason in str(err)


def test_bit_flip_in_first_record_reports_record_zero(tmp_path: Path) -> None:
    path = _write_raw(tmp_path, _flip(encode_record(b"only"), 12))
    with pytest.raises(CorruptRecordError, match=r"record 0 at byte 0: data CRC mismatch"):
        list(iter_records(path))


def test_crc_check_can_be_switched_off(tmp_path: Path) -> None:
    path = _write_raw(tmp_path, _flip(encode_record(b"only"), 12))
    assert [r.data for r in iter_records(path, verify_crc=False)] == [b"nnly"]  # "o" ^ 0x01


def test_empty_file(tmp_path: Path) -> None:
    path = _write_raw(tmp_path, b"")
    with pytest.raises(CorruptRecordError, match=r"bad.tfrecord: record 0 at byte 0: empty file"):
        list(iter_records(path))
