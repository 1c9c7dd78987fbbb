"""Model families by name: config class, builders and presets folder, resolved lazily.

A preset file names its family (``"family": "didactic"``); ``rap train cvae|biaser`` and
``rap eval`` read that field and hand the preset to the family's entry points, so the same
verbs train and evaluate any family. Importing this module imports no torch: a family's
module is imported the first time the family is used.

How a family registers
----------------------
1. Write a module (e.g. ``models/womd/family.py``) with a module-level ``FAMILY`` object
   satisfying :class:`ModelFamily`: ``name``, ``config_class`` (the preset dataclass, with a
   ``family`` field), ``load_preset(path, data)``, ``train_cvae(preset, request)``,
   ``train_biaser(preset, request)``, ``evaluate(preset, request)``. A request option the
   family does not support is refused with :class:`UnsupportedOption`, a bad value with
   :class:`OptionError`, both naming the option (the CLI prints one line and exits with 2).
2. Put its presets in its own folder (``models/womd/presets/*.json``), each with
   ``"family": "<name>"``; the file stem is the preset name, unique across families.
3. Register the name with the module's dotted path and the presets folder:
   ``register_family("womd", "models.womd.family", Path(".../models/womd/presets"))``.
   The families shipped with the toolkit are listed in ``_BUILTIN`` below (``didactic`` and
   ``womd``), so they need no call; a plug-in calls :func:`register_family` before use.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TypeVar

_MODELS_DIR = Path(__file__).resolve().parent


class OptionError(ValueError):
    """A bad command-line value, raised by a family's entry point (the CLI exits with 2).

    Attributes:
        option: the option as typed, e.g. ``--sigma``.
    """

    def __init__(self, option: str, message: str) -> None:
        self.option = option
        super().__init__(message)


class UnsupportedOption(OptionError):
    """A command-line option that the preset's family does not take."""

    def __init__(self, option: str, family: str, why: str = "") -> None:
        super().__init__(option, f"{option} is not used by the {family!r} family" +
                         (f" ({why})" if why else ""))


_Preset = TypeVar("_Preset")


def with_options(preset: _Preset, section: str, values: dict[str, tuple[Any, str]]) -> _Preset:
    """Copy of ``preset`` with ``values`` (field -> (value or None, option)) set in ``section``.

    What every family does with ``--epochs`` and the like: None leaves the preset's value.

    Raises:
        OptionError: naming the option whose value the section's validation refuses.
    """
    for name, (value, option) in values.items():
        if value is None:
            continue
        try:
            sub = dataclasses.replace(getattr(preset, section), **{name: value})
        except ValueError as exc:
            raise OptionError(option, str(exc)) from exc
        preset = dataclasses.replace(preset, **{section: sub})  # type: ignore[type-var]
    return preset


@dataclass(frozen=True)
class TrainCVAERequest:
    """``rap train cvae`` options, family-independent (None = the preset's value).

    Attributes:
        out: output folder.
        resume: continue ``out/last.pt``.
        epochs: override of the preset's CVAE epochs.
        data: training data (e.g. a shard folder); None = the family's default source.
        val_data: validation data.
        progress: progress bars.
    """

    out: Path
    resume: bool = False
    epochs: int | None = None
    data: Path | None = None
    val_data: Path | None = None
    progress: bool = True


@dataclass(frozen=True)
class TrainBiaserRequest:
    """``rap train biaser`` options (see :class:`TrainCVAERequest`).

    Attributes:
        cvae: folder of ``rap train cvae``.
        out: output folder.
        resume: continue ``out/last.pt``.
        epochs: override of the preset's biaser epochs.
        data: training data.
        val_data: validation data.
        condition_on_ego_plan: condition the biased encoder on the ego's future plan (True),
            or not (False); None keeps the preset's choice.
        progress: progress bars.
    """

    cvae: Path
    out: Path
    resume: bool = False
    epochs: int | None = None
    data: Path | None = None
    val_data: Path | None = None
    condition_on_ego_plan: bool | None = None
    progress: bool = True


@dataclass(frozen=True)
class EvalRequest:
    """``rap eval`` options.

    Attributes:
        cvae: folder of ``rap train cvae``.
        biaser: folder of ``rap train biaser``.
        out: output folder of the table files.
        sigmas: risk levels of the RAP rows (empty = the preset's).
        data: evaluation data.
        val_size: evaluate the first N scenes only.
        reference_samples: unbiased samples of the reference risk.
        futures: re-simulated true futures (``rap synth``), for the columns against truth.
        plot: also draw the evaluation figures.
        progress: progress bars.
        batch_size: scenes per forward pass (None: the family's default).
        seed: seed of the latent samples (None: the family's default).
    """

    cvae: Path
    biaser: Path
    out: Path
    sigmas: tuple[float, ...] = ()
    data: Path | None = None
    val_size: int | None = None
    reference_samples: int | None = None
    futures: Path | None = None
    plot: bool = False
    progress: bool = True
    batch_size: int | None = None
    seed: int | None = None


@dataclass(frozen=True)
class TrainSummary:
    """What a training entry point reports (the CLI prints it in one line).

    Attributes:
        best_epoch: epoch of ``best.pt``.
        metric: name of the validation metric that chose it.
        value: its value.
        checkpoint: path of ``best.pt``.
    """

    best_epoch: int
    metric: str
    value: float
    checkpoint: Path


@dataclass(frozen=True)
class EvalSummary:
    """What an evaluation entry point reports (the CLI prints a table and the paths).

    Attributes:
        title: table title.
        columns: column titles.
        rows: formatted cells, one list per row.
        paths: files written.
        notes: lines printed under the table (counts, comparisons).
        more_tables: further (title, columns, rows) tables printed after the first.
    """

    title: str
    columns: list[str]
    rows: list[list[str]]
    paths: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    more_tables: list[tuple[str, list[str], list[list[str]]]] = field(default_factory=list)


class ModelFamily(Protocol):
    """The entry points a model family provides (the ``FAMILY`` object of its module)."""

    name: str
    config_class: type

    def load_preset(self, path: Path, data: dict[str, Any]) -> Any:
        """Build and validate the family's preset from a parsed preset file."""
        ...

    def train_cvae(self, preset: Any, request: TrainCVAERequest) -> TrainSummary:
        """Train the CVAE (phase 1)."""
        ...

    def train_biaser(self, preset: Any, request: TrainBiaserRequest) -> TrainSummary:
        """Train the risk-biased encoder by Algorithm 1 (phase 2)."""
        ...

    def evaluate(self, preset: Any, request: EvalRequest) -> EvalSummary:
        """Write the family's results table (Table 3 didactic, Table 2 WOMD)."""
        ...


@dataclass(frozen=True)
class FamilyEntry:
    """A registered family: where its code and its presets are.

    Attributes:
        name: family name, the ``family`` field of its presets.
        module: dotted module path holding ``FAMILY``, imported on first use.
        presets_dir: folder of the family's preset JSON files.
    """

    name: str
    module: str
    presets_dir: Path


_BUILTIN: dict[str, FamilyEntry] = {
    "didactic": FamilyEntry("didactic", "models.didactic.family",
                            _MODELS_DIR / "didactic" / "presets"),
    "womd": FamilyEntry("womd", "models.womd.family", _MODELS_DIR / "womd" / "presets"),
}
_REGISTRY: dict[str, FamilyEntry] = dict(_BUILTIN)
_LOADED: dict[str, ModelFamily] = {}


def register_family(name: str, module: str, presets_dir: Path) -> None:
    """Register (or re-register) a family; nothing is imported until it is used.

    Args:
        name: the ``family`` field of its presets.
        module: dotted path of the module whose ``FAMILY`` attribute is the family.
        presets_dir: folder of its preset files.
    """
    if not name or not name.replace("-", "").replace("_", "").isalnum():
        raise ValueError(f"family name must be a non-empty identifier, got {name!r}")
    _REGISTRY[name] = FamilyEntry(name, module, Path(presets_dir))
    _LOADED.pop(name, None)


def family_names() -> list[str]:
    """Names of the registered families."""
    return sorted(_REGISTRY)


def get_family(name: str) -> ModelFamily:
    """Return the family object of ``name`` (its module imported on first use).

    Raises:
        ValueError: for an unregistered name, or a family whose module is missing.
    """
    if name not in _REGISTRY:
        raise ValueError(f"unknown model family {name!r}; registered: {family_names()}")
    if name not in _LOADED:
        entry = _REGISTRY[name]
        try:
            module = importlib.import_module(entry.module)
        except ModuleNotFoundError as exc:
            if exc.name is not None and entry.module.startswith(exc.name):
                raise ValueError(f"model family {name!r}: its module {entry.module} is not "
                                 "installed in this checkout") from exc
            raise
        family = getattr(module, "FAMILY", None)
        if family is None or getattr(family, "name", None) != name:
            raise ValueError(f"{entry.module}: no FAMILY object named {name!r}")
        _LOADED[name] = family
    return _LOADED[name]


def presets_dir(family: str) -> Path:
    """Folder of a family's presets."""
    if family not in _REGISTRY:
        raise ValueError(f"unknown model family {family!r}; registered: {family_names()}")
    return _REGISTRY[family].presets_dir


def preset_files() -> dict[str, Path]:
    """Every shipped preset: name (file stem) -> file, over all families' folders.

    Raises:
        ValueError: when two families ship presets of the same name.
    """
    out: dict[str, Path] = {}
    for entry in _REGISTRY.values():
        if not entry.presets_dir.is_dir():
            continue
        for path in sorted(entry.presets_dir.glob("*.json")):
            if path.stem in out:
                raise ValueError(f"preset name {path.stem!r} shipped twice: {out[path.stem]} "
                                 f"and {path}")
            out[path.stem] = path
    return out


def preset_names(family: str | None = None) -> list[str]:
    """Names of the shipped presets (of one family when given)."""
    files = preset_files()
    if family is None:
        return sorted(files)
    folder = presets_dir(family).resolve()
    return sorted(n for n, p in files.items() if p.resolve().parent == folder)


def preset_path(name_or_path: str) -> Path:
    """Resolve a shipped preset name or a path to a JSON file.

    Raises:
        ValueError: when neither a shipped preset nor an existing file matches.
    """
    candidate = Path(name_or_path)
    if candidate.suffix == ".json" and candidate.is_file():
        return candidate
    files = preset_files()
    if name_or_path in files:
        return files[name_or_path]
    raise ValueError(
        f"unknown preset {name_or_path!r}: not a JSON file and not one of {sorted(files)}"
    )


def read_preset_file(path: Path) -> tuple[str, dict[str, Any]]:
    """Parse a preset file; return its family name and its fields.

    Raises:
        ValueError: naming the file on invalid JSON, a missing or unknown ``family``.
    """
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: invalid JSON at line {exc.lineno} column {exc.colno}") from exc
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the preset ({exc.strerror})") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object, got {type(data).__name__}")
    family = data.get("family")
    if family is None:
        raise ValueError(f"{path}: missing field 'family' (one of {family_names()})")
    if family not in _REGISTRY:
        raise ValueError(f"{path}: family {family!r} is not one of {family_names()}")
    return str(family), data


def load_preset(name_or_path: str) -> Any:
    """Load and validate a preset with its family's loader; errors name the file and field."""
    path = preset_path(name_or_path)
    family, data = read_preset_file(path)
    return get_family(family).load_preset(path, data)


def family_of(preset: Any) -> ModelFamily:
    """Return the family of a loaded preset (its ``family`` field)."""
    name = getattr(preset, "family", None)
    if not isinstance(name, str):
        raise ValueError(f"preset {preset!r} has no 'family' field")
    return get_family(name)
