"""Didactic presets: the shipped JSON files in ``models/didactic/presets/`` or a user's path.

Files are found and parsed through :mod:`models.registry` (one resolver for every family);
this module builds the :class:`DidacticPreset` of a parsed file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from models.didactic.config import DidacticPreset
from models.training.config_io import dataclass_from_dict

PRESETS_DIR = Path(__file__).resolve().parent / "presets"
FAMILY_NAME = "didactic"


def preset_names() -> list[str]:
    """Names of the shipped didactic presets (file stems in ``models/didactic/presets/``)."""
    return sorted(p.stem for p in PRESETS_DIR.glob("*.json"))


def preset_from_file(path: Path, data: dict[str, Any]) -> DidacticPreset:
    """Build and validate a preset from a parsed file; errors name the file and field."""
    try:
        return dataclass_from_dict(DidacticPreset, data, str(path))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: {exc}") from exc


def load_preset(name_or_path: str) -> DidacticPreset:
    """Load a didactic preset by shipped name or path (another family's preset is refused)."""
    from models import registry

    path = registry.preset_path(name_or_path)
    family, data = registry.read_preset_file(path)
    if family != FAMILY_NAME:
        raise ValueError(f"{path}: a {family!r} preset, not a {FAMILY_NAME!r} one")
    return preset_from_file(path, data)


def preset_from_dict(data: dict[str, object], where: str) -> DidacticPreset:
    """Rebuild a preset from a resolved-config dict (as saved beside a checkpoint)."""
    return dataclass_from_dict(DidacticPreset, dict(data), where)
