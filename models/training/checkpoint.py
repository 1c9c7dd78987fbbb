"""Checkpoint files: atomic save, load with a clear error, and resolved-config comparison."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from models.training.config_io import first_difference
from rapio.atomic import atomic_path

CHECKPOINT_FORMAT = "rap-checkpoint-v1"
LAST_NAME = "last.pt"
BEST_NAME = "best.pt"
CONFIG_NAME = "config.json"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: missing, unreadable, or of another format."""


class ConfigMismatchError(CheckpointError):
    """A checkpoint whose saved config differs from the requested one.

    Attributes:
        path: the checkpoint file.
        field: dotted name of the first differing field.
    """

    def __init__(self, path: Path, field: str, expected: Any, found: Any) -> None:
        self.path = path
        self.field = field
        super().__init__(
            f"{path}: config field {field!r} differs: checkpoint has {found!r}, "
            f"requested {expected!r}; use the same preset/options or a new --out directory"
        )


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """Save ``payload`` (with the format tag added) to ``path`` atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        torch.save({"format": CHECKPOINT_FORMAT, **payload}, tmp)


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Load a checkpoint written by :func:`save_checkpoint`.

    Raises:
        CheckpointError: naming the file when it is missing, unreadable or foreign.
    """
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is a bad file
        raise CheckpointError(f"{path}: unreadable checkpoint ({exc})") from exc
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a {CHECKPOINT_FORMAT} checkpoint")
    return payload


def _drop(config: dict[str, Any], dotted: str) -> None:
    parts = dotted.split(".")
    node: Any = config
    for part in parts[:-1]:
        if not isinstance(node, dict) or part not in node:
            return
        node = node[part]
    if isinstance(node, dict):
        node.pop(parts[-1], None)


def check_config(
    path: Path, saved: dict[str, Any], expected: dict[str, Any], ignore: tuple[str, ...] = ()
) -> None:
    """Raise :class:`ConfigMismatchError` naming the first field where the configs differ.

    Args:
        path: the checkpoint the saved config came from (for the message).
        saved: config stored in the checkpoint.
        expected: config the caller resolved now.
        ignore: dotted field names allowed to differ (e.g. ``cvae.epochs`` to extend a run).
    """
    import copy

    saved_c, expected_c = copy.deepcopy(saved), copy.deepcopy(expected)
    for name in ignore:
        _drop(saved_c, name)
        _drop(expected_c, name)
    diff = first_difference(expected_c, saved_c)
    if diff is None:
        return
    node_e: Any = expected_c
    node_s: Any = saved_c
    for part in diff.split("."):
        node_e = node_e.get(part, "<absent>") if isinstance(node_e, dict) else node_e
        node_s = node_s.get(part, "<absent>") if isinstance(node_s, dict) else node_s
    raise ConfigMismatchError(path, diff, node_e, node_s)
