"""Load didactic presets: shipped JSON files in ``models/presets/`` or a user's JSON path."""

from __future__ import annotations

import json
from pathlib import Path

from models.didactic.config import DidacticPreset
from models.training.config_io import dataclass_from_dict

PRESETS_DIR = Path(__file__).resolve().parents[1] / "presets"


def preset_names() -> list[str]:
    """Names of the shipped presets (file stems in ``models/presets/``)."""
    return sorted(p.stem for p in PRESETS_DIR.glob("*.json"))


def preset_path(name_or_path: str) -> Path:
    """Resolve a shipped preset name or a path to a JSON file.

    Raises:
        ValueError: when neither a shipped preset nor an existing file matches.
    """
    candidate = Path(name_or_path)
    if candidate.suffix == ".json" and candidate.is_file():
        return candidate
    shipped = PRESETS_DIR / f"{name_or_path}.json"
    if shipped.is_file():
        return shipped
    raise ValueError(
        f"unknown preset {name_or_path!r}: not a JSON file and not one of {preset_names()}"
    )


def load_preset(name_or_path: str) -> DidacticPreset:
    """Load and validate a preset; errors name the file and the offending field."""
    path = preset_path(name_or_path)
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: invalid JSON at line {exc.lineno} column {exc.colno}") from exc
    try:
        return dataclass_from_dict(DidacticPreset, data, str(path))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: {exc}") from exc


def preset_from_dict(data: dict[str, object], where: str) -> DidacticPreset:
    """Rebuild a preset from a resolved-config dict (as saved beside a checkpoint)."""
    return dataclass_from_dict(DidacticPreset, dict(data), where)
