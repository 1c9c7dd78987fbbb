"""Checkpoint files: atomic save, load with a clear error, and resolved-config comparison.

Checkpoints are read with ``torch.load(..., weights_only=True)``: the unpickler accepts only
tensors, plain containers and numbers, so a file that would call a function when unpickled
(a shared ``best.pt`` planted with ``os.system``, say) is refused before anything in it runs.
"""

from __future__ import annotations

import pickle
import shutil
import warnings
import zipfile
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


class UnsafeCheckpointError(CheckpointError):
    """A file holding objects other than tensors and plain data: refused unloaded."""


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
    """Save ``payload`` (with the format tag added) to ``path`` atomically.

    Raises:
        CheckpointError: the file could not be written (a full disk, say: torch reports it
            as "unexpected pos ..."); ``path`` keeps its previous content.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_path(path) as tmp:
            torch.save({"format": CHECKPOINT_FORMAT, **payload}, tmp)
    except (OSError, RuntimeError) as exc:
        free = shutil.disk_usage(path.parent).free
        first = str(exc).strip().splitlines()[0][:160] if str(exc).strip() else type(exc).__name__
        kept = "keeps the previous one" if path.exists() else "was not written"
        raise CheckpointError(f"{path}: could not write the checkpoint ({first}; "
                              f"{free / 2**20:.0f} MiB free on its disk); {path.name} {kept}"
                              ) from exc


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Load a checkpoint written by :func:`save_checkpoint`.

    Raises:
        CheckpointError: naming the file when it is missing, unreadable or foreign.
    """
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    payload = load_tensor_file(path, "checkpoint")
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a {CHECKPOINT_FORMAT} checkpoint")
    return payload


def load_tensor_file(path: Path, what: str = "checkpoint") -> Any:
    """Load a file written by ``torch.save`` holding only tensors and plain data.

    Nothing in the file is run: ``weights_only=True`` refuses any other object.

    Raises:
        UnsafeCheckpointError: the file holds other objects (it could run code if loaded).
        CheckpointError: naming the file when it is not a torch file, truncated or garbled.
    """
    if not zipfile.is_zipfile(path):
        raise CheckpointError(f"{path}: not a {what} written by rap (not a torch zip file; "
                              "empty, truncated or of another kind)")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the unpickler's notes on pickle protocols
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise UnsafeCheckpointError(
            f"{path}: refused: this {what} holds objects other than tensors and plain data, "
            "which could run code when loaded; nothing in it was run") from exc
    except Exception as exc:  # noqa: BLE001 - any other read failure is a bad file
        first = str(exc).strip().splitlines()[0][:160] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{path}: unreadable {what} ({first})") from exc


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
