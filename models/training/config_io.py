"""Build frozen config dataclasses from JSON dicts, rejecting unknown or mistyped fields."""

from __future__ import annotations

import dataclasses
import typing
from enum import Enum
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


def dataclass_from_dict(cls: type[T], data: dict[str, Any], where: str) -> T:
    """Build dataclass ``cls`` from ``data``; nested dataclass fields are built recursively.

    A class with its own JSON layout says so with a classmethod
    ``from_json_fields(data, where)`` returning its fields by name (and a method
    ``to_json_fields()`` that :func:`to_jsonable` writes). String values of enum-typed fields
    become the enum member (``"paper"`` ->
    ``RhoForm.PAPER``), so configs hold enums end to end; lists become tuples where the field
    is a tuple.

    Args:
        cls: a dataclass type.
        data: field values; missing fields take their defaults (today's defaults, also for
            a config saved by an older version).
        where: name of the place ``data`` came from (file and key), used in error messages.

    Raises:
        ValueError: on an unknown field or a value not among an enum's, naming it and
            ``where``.
    """
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected an object, got {type(data).__name__}")
    read = getattr(cls, "from_json_fields", None)  # a class with its own JSON layout
    if read is not None:
        data = read(data, where)
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {unknown}; known: {sorted(names)}")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        hint = hints[key]
        if dataclasses.is_dataclass(hint) and isinstance(value, dict):
            kwargs[key] = dataclass_from_dict(hint, value, f"{where}.{key}")  # type: ignore[arg-type]
        elif typing.get_origin(hint) is tuple and isinstance(value, list):
            kwargs[key] = tuple(value)
        elif isinstance(hint, type) and issubclass(hint, Enum) and not isinstance(value, hint):
            try:
                kwargs[key] = hint(value)
            except ValueError as exc:
                choices = [m.value for m in hint]
                raise ValueError(f"{where}.{key} must be one of {choices}, got {value!r}") from exc
        else:
            kwargs[key] = value
    return cls(**kwargs)


def to_jsonable(obj: Any) -> Any:
    """Dataclasses, enums, tuples and paths as plain JSON values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        write = getattr(obj, "to_json_fields", None)  # a class with its own JSON layout
        if write is not None:
            return to_jsonable(write())
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "value") and isinstance(obj.value, (str, int)):
        return obj.value
    return obj


def first_difference(expected: Any, found: Any, prefix: str = "") -> str | None:
    """Dotted name of the first field where two JSON-like values differ, or None if equal."""
    if isinstance(expected, dict) and isinstance(found, dict):
        for key in sorted(set(expected) | set(found)):
            if key not in expected or key not in found:
                return f"{prefix}{key}"
            diff = first_difference(expected[key], found[key], f"{prefix}{key}.")
            if diff is not None:
                return diff
        return None
    if expected != found:
        return prefix.rstrip(".") or "<root>"
    return None
