"""The reading API the pipeline uses: detect a file's format, stream its decoded scenarios.

    fmt = detect_format(path)                      # looks at the first record only
    for rec in iter_scenarios(path, fmt):          # streaming, one record in memory
        if rec.error is not None: ...              # bad content: skip it, count rec.error
        else: use(rec.scenario)

A record whose framing is fine but whose content is bad (not WOMD, NaN coordinates, wrong
step count) is yielded with `error` set, so the caller can skip it and continue; a framing
error that leaves the rest of the file unreadable (truncation, CRC mismatch) is raised as
`CorruptRecordError` after the good records before it.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from preprocess.errors import InputError, NotWomdError
from preprocess.womd import scenario_proto as womd_scenario
from preprocess.womd import tf_example as womd_tf_example
from preprocess.womd.checks import RecordPlace
from preprocess.womd.scenario import WOMD_NUM_STEPS, Scenario, SourceFormat
from preprocess.womd.tfrecord import iter_records, read_first_record


@dataclass
class DecodedRecord:
    """One record of a file, decoded or with the reason it could not be.

    Attributes:
        index: 0-based record index in the file.
        offset: byte offset of the record's header in the file.
        scenario: the decoded scenario, None when `error` is set.
        error: why the record's content is unusable, None when it decoded.
    """

    index: int
    offset: int
    scenario: Scenario | None
    error: InputError | None


def detect_format(path: str | Path) -> SourceFormat:
    """Which WOMD format a TFRecord file holds, from its first record.

    Raises:
        InputError: the file is empty (a CorruptRecordError) or its first record is broken.
        NotWomdError: the first record is neither a WOMD Scenario nor a WOMD tf.Example.
    """
    record = read_first_record(path)
    # A tf.Example is checked first: its test (the WOMD feature keys) is strict, whereas a
    # Scenario parse of foreign bytes can succeed by chance, keeping them as unknown fields.
    if womd_tf_example.is_tf_example_record(record.data):
        return SourceFormat.TF_EXAMPLE
    if womd_scenario.is_scenario_record(record.data):
        return SourceFormat.SCENARIO
    raise NotWomdError(
        path,
        "first record is neither a WOMD Scenario proto nor a WOMD tf.Example",
        record.index,
        record.offset,
    )


def decode_record(
    data: bytes,
    fmt: SourceFormat,
    path: str | Path,
    index: int | None,
    offset: int | None,
    num_steps: int | None = WOMD_NUM_STEPS,
) -> Scenario:
    """Decode one record's payload.

    Args:
        data: the record payload (serialized proto).
        fmt: the file's format.
        path: the file the record comes from (for error messages).
        index: the record's index in the file, None if unknown.
        offset: the record's byte offset in the file, None if unknown.
        num_steps: required steps per scenario (91), None to accept any.

    Raises:
        NotWomdError: the record is not a WOMD record of format `fmt`.
        InvalidScenarioError: its content is unusable (NaN coordinates, wrong step count...).
    """
    place = RecordPlace(path, index, offset)
    if fmt == SourceFormat.SCENARIO:
        return womd_scenario.decode_scenario(data, place, num_steps)
    elif fmt == SourceFormat.TF_EXAMPLE:
        return womd_tf_example.decode_tf_example(data, place, num_steps)
    else:
        raise ValueError(f"unknown source format {fmt!r}")


def iter_scenarios(
    path: str | Path,
    fmt: SourceFormat | None = None,
    verify_crc: bool = True,
    num_steps: int | None = WOMD_NUM_STEPS,
) -> Iterator[DecodedRecord]:
    """Stream the decoded records of one TFRecord file.

    Args:
        path: the file.
        fmt: its format; None detects it from the first record.
        verify_crc: check both CRCs of every record.
        num_steps: required steps per scenario (91), None to accept any.

    Yields:
        DecodedRecord per record; content errors are yielded, not raised.

    Raises:
        CorruptRecordError: broken framing (raised where it is met, after the good records).
        NotWomdError: when `fmt` is None and the first record is neither format.
    """
    if fmt is None:
        fmt = detect_format(path)
    for record in iter_records(path, verify_crc=verify_crc):
        try:
            scenario = decode_record(record.data, fmt, path, record.index, record.offset, num_steps)
        except InputError as exc:
            yield DecodedRecord(record.index, record.offset, None, exc)
        else:
            yield DecodedRecord(record.index, record.offset, scenario, None)


def parse_only(data: bytes, fmt: SourceFormat) -> None:
    """Plain protobuf ParseFromString of the whole message: the benchmark baseline."""
    if fmt == SourceFormat.SCENARIO:
        womd_scenario.parse_only(data)
    elif fmt == SourceFormat.TF_EXAMPLE:
        womd_tf_example.parse_only(data)
    else:
        raise ValueError(f"unknown source format {fmt!r}")
