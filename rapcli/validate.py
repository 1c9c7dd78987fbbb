"""Shared Typer callbacks: a wrong command-line value ends in one line naming the option, exit 2.

Each callback runs when its option is parsed, before the command body, so a bad value never
reaches the library (where it would end in a traceback, or after minutes of work). Heavy
modules (torch) are imported inside the callbacks only, so `rap --help` stays fast.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import typer

T = TypeVar("T")


def positive(value: T) -> T:
    """Reject a number (or each number of a list) below 1; None passes (an unset override)."""
    values: list[Any] = list(value) if isinstance(value, (list, tuple)) else [value]
    for v in values:
        if v is not None and v < 1:
            raise typer.BadParameter(f"must be >= 1, got {v}")
    return value


def positive_float(value: T) -> T:
    """Reject a number that is not > 0; None passes."""
    if value is not None and not value > 0:  # type: ignore[operator]
        raise typer.BadParameter(f"must be > 0, got {value}")
    return value


def out_dir(value: Path | None) -> Path | None:
    """Check an output folder: it may not exist yet, but must not be a regular file."""
    if value is not None and value.exists() and not value.is_dir():
        raise typer.BadParameter(f"{value} is a regular file, not a folder")
    return value


def out_file(value: Path | None) -> Path | None:
    """Check an output file: not an existing folder, and its folder not a regular file."""
    if value is None:
        return value
    if value.is_dir():
        raise typer.BadParameter(f"{value} is a folder; give a file name")
    parent = value.parent
    if parent.exists() and not parent.is_dir():
        raise typer.BadParameter(f"{parent} is a regular file, not a folder")
    return value


def in_file(value: Path | None) -> Path | None:
    """Check an input file: it must exist."""
    if value is not None and not value.is_file():
        what = "a folder, not a file" if value.is_dir() else "no such file"
        raise typer.BadParameter(f"{value}: {what}")
    return value


def alias(value: T | None, old: T | None, name: str, old_name: str) -> T | None:
    """Return an option's value given by its name or by its older, hidden name (not both)."""
    if value is not None and old is not None:
        raise typer.BadParameter(f"give {name} only ({old_name} is its older name)",
                                 param_hint=old_name)
    return old if value is None else value


def run_dir(value: Path | None) -> Path | None:
    """Check a training run folder (holding best.pt) or a checkpoint file (*.pt)."""
    if value is None:
        return value
    if value.is_file():
        if value.suffix != ".pt":
            raise typer.BadParameter(f"{value}: not a checkpoint (*.pt) nor a run folder")
        return value
    if not value.is_dir():
        raise typer.BadParameter(f"{value}: no such run folder")
    if not (value / "best.pt").is_file():
        found = sorted(p.name for p in value.iterdir())[:5]
        raise typer.BadParameter(
            f"{value}: not a training run folder (no best.pt; holds "
            f"{', '.join(found) if found else 'nothing'})"
        )
    return value


def enum_values(target: str) -> Callable[[Any], Any]:
    """Check a value (or a list of them) against an enum named "module:Class", lazily.

    For enums that live in modules importing torch: the Typer option stays a `str` so that
    `rap --help` need not import the module, and the value is checked when the command runs.
    """
    module_name, class_name = target.split(":")

    def check(value: Any) -> Any:
        if value is None:
            return value
        enum_cls = getattr(importlib.import_module(module_name), class_name)
        allowed = [str(m.value) for m in enum_cls]
        for v in value if isinstance(value, (list, tuple)) else [value]:
            if v not in allowed:
                raise typer.BadParameter(f"{v!r} is not one of {', '.join(allowed)}")
        return value

    return check


def parse_with(parser: Callable[[str], Any]) -> Callable[[Any], Any]:
    """Check each value (str or list of str) by parsing it; a ValueError names the option."""

    def check(value: Any) -> Any:
        if value is None:
            return value
        for v in value if isinstance(value, (list, tuple)) else [value]:
            try:
                parser(v)
            except (ValueError, TypeError) as exc:
                raise typer.BadParameter(str(exc)) from None
        return value

    return check


def fail(option: str, exc: BaseException) -> typer.BadParameter:
    """Return a BadParameter for an error the library found in an option's value (to raise)."""
    return typer.BadParameter(str(exc), param_hint=option)


def at_most(limit: int, why: str = "") -> Callable[[Any], Any]:
    """Reject a number below 1 or above ``limit`` (a documented bound on a size option)."""

    def check(value: Any) -> Any:
        positive(value)
        if value is not None and value > limit:
            raise typer.BadParameter(f"at most {limit}{f' ({why})' if why else ''}, got {value}")
        return value

    return check


def torch_device(value: str | None) -> str | None:
    """Check a torch device string (cpu, cuda, cuda:1, ...); None passes (the default)."""
    if value is None:
        return value
    import torch

    try:
        device = torch.device(value)
    except (RuntimeError, ValueError):
        raise typer.BadParameter(f"{value!r} is not a torch device (cpu, cuda, cuda:1, ...)"
                                 ) from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise typer.BadParameter(f"{value}: CUDA is not available on this machine")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise typer.BadParameter(f"{value}: this machine has {torch.cuda.device_count()} "
                                     "CUDA device(s)")
    elif device.type != "cpu" and not (device.type == "mps" and torch.backends.mps.is_available()):
        raise typer.BadParameter(f"{value}: device type {device.type!r} is not available here")
    return value


def png_file(value: Path | None) -> Path | None:
    """Check a figure output: a .png file (its plotted numbers go beside it as .json)."""
    out_file(value)
    if value is not None and value.suffix.lower() != ".png":
        raise typer.BadParameter(f"{value}: the figure is written as PNG; give a name ending "
                                 "in .png (its numbers go beside it as .json)")
    return value
