"""Typed errors shared by every package: a refused value of a named field.

Library code raises :class:`FieldError` with the config (or request) and the field whose value
it refuses, in its own terms (``SynthConfig.scenes``, ``Table2Config.sigmas``); the command
line (`rapcli/`) maps the field to the option a user typed, so no caller reads the message to
find out what it concerns.
"""

from __future__ import annotations

from typing import Any


class FieldError(ValueError):
    """A value of ``owner.field`` that its check refuses (the message says why).

    Attributes:
        owner: the config class or request the field belongs to, e.g. ``SynthConfig``.
        field: the field's name, e.g. ``scenes``.
    """

    def __init__(self, owner: str, field: str, message: str) -> None:
        self.owner = owner
        self.field = field
        super().__init__(message)

    def __reduce__(self) -> tuple[Any, ...]:  # picklable across worker processes
        return (type(self), (self.owner, self.field, str(self)))
