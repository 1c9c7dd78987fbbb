"""Errors for bad input: every message names the file, the record and the byte offset."""

from __future__ import annotations

from pathlib import Path


class InputError(Exception):
    """A problem with one input file that the user must be told about, with its location.

    Attributes:
        path: the input file.
        record_index: 0-based index of the record in the file, or None for the whole file.
        byte_offset: byte offset of that record's header in the file, or None.
        reason: what is wrong, in words.
    """

    def __init__(
        self,
        path: str | Path,
        reason: str,
        record_index: int | None = None,
        byte_offset: int | None = None,
    ) -> None:
        self.path = Path(path)
        self.reason = reason
        self.record_index = record_index
        self.byte_offset = byte_offset
        super().__init__(self.message)

    @property
    def message(self) -> str:
        """`file: record N at byte B: reason` (record and offset only when known)."""
        where = str(self.path)
        if self.record_index is not None:
            where += f": record {self.record_index}"
        if self.byte_offset is not None:
            where += f" at byte {self.byte_offset}"
        return f"{where}: {self.reason}"


class CorruptRecordError(InputError):
    """Framing is broken: truncated file, bad length, CRC mismatch."""


class NotWomdError(InputError):
    """The record parses, but is not a WOMD Scenario or tf.Example scenario."""


class InvalidScenarioError(InputError):
    """A WOMD scenario whose content cannot make a sample (NaNs, invalid current step...)."""
