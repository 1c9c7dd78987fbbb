"""Load WOMD presets: shipped JSON files in ``models/womd/presets/`` or a user's JSON path."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from models.training.config_io import dataclass_from_dict
from models.womd.config import FAMILY, WomdPreset

PRESETS_DIR = Path(__file__).resolve().parent / "presets"


def preset_names() -> list[str]:
    """Names of the shipped WOMD presets (file stems)."""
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
    raise ValueError(f"unknown preset {name_or_path!r}: not a JSON file and not one of "
                     f"{preset_names()}")


def preset_from_dict(data: dict[str, Any], where: str) -> WomdPreset:
    """Build and validate a preset from a dict (a preset file, or a saved resolved config).

    Raises:
        ValueError: naming ``where`` and the offending field.
    """
    try:
        return dataclass_from_dict(WomdPreset, dict(data), where)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from exc


def load_preset(name_or_path: str) -> WomdPreset:
    """Load and validate a WOMD preset; errors name the file and the offending field."""
    path = preset_path(name_or_path)
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: invalid JSON at line {exc.lineno} column {exc.colno}") from exc
    if not isinstance(data, dict) or data.get("family", FAMILY) != FAMILY:
        found = data.get("family") if isinstance(data, dict) else None
        raise ValueError(f"{path}: a {found!r} preset, not a {FAMILY!r} one")
    return preset_from_dict(data, str(path))
