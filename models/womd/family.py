"""The WOMD family's entry points for :mod:`models.registry` (``FAMILY``).

``rap train cvae|biaser --preset womd-...`` call these with the family-independent requests;
WOMD trains on shard folders, so ``--data`` and ``--val-data`` are required here.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from models.registry import (
    EvalRequest,
    EvalSummary,
    OptionError,
    TrainBiaserRequest,
    TrainCVAERequest,
    TrainSummary,
    with_options,
)
from models.training.checkpoint import CheckpointError
from models.training.trainer import NonFiniteLossError
from models.womd.config import WomdPreset


def _require(value: Path | None, option: str) -> Path:
    """Check the shard folder of ``option`` (exists, holds shards of this schema).

    Raises:
        OptionError: naming the option and the path.
    """
    from preprocess.data.stream import list_units

    if value is None:
        raise OptionError(option, f"{option} is required for a WOMD preset (a shard folder "
                                  "written by `rap preprocess`)")
    try:
        list_units(value)
    except ValueError as exc:  # DataSourceError, SchemaVersionError, unreadable shard
        raise OptionError(option, str(exc)) from exc
    return value


def _stopped(exc: Exception) -> CheckpointError:
    """Turn a non-finite loss into the one-line error the CLI prints (exit code 2)."""
    return CheckpointError(f"training stopped: {exc}")


class WomdFamily:
    """The MCG-based WOMD CVAE + biased encoder (paper section 5.4)."""

    name = "womd"
    config_class = WomdPreset

    def load_preset(self, path: Path, data: dict[str, Any]) -> WomdPreset:
        """Build the preset of a parsed file (errors name the file and the field)."""
        from models.womd.presets import preset_from_dict

        return preset_from_dict(data, str(path))

    def train_cvae(self, preset: WomdPreset, request: TrainCVAERequest) -> TrainSummary:
        """Phase 1 (:func:`models.womd.train_cvae.train_womd_cvae`)."""
        from models.womd.train_cvae import train_womd_cvae

        data = _require(request.data, "--data")
        val = _require(request.val_data, "--val-data")
        resolved = with_options(preset, "cvae", {"epochs": (request.epochs, "--epochs")})
        try:
            result = train_womd_cvae(resolved, data, val, request.out, resume=request.resume,
                                     progress=request.progress)
        except NonFiniteLossError as exc:
            raise _stopped(exc) from exc
        label = _cvae_metric_label(resolved.cvae.selection, resolved.cvae.val_samples)
        return TrainSummary(result.best_epoch, label, result.best_value, request.out / "best.pt")

    def train_biaser(self, preset: WomdPreset, request: TrainBiaserRequest) -> TrainSummary:
        """Phase 2 (:func:`models.womd.train_biaser.train_womd_biaser`)."""
        from models.womd.train_biaser import train_womd_biaser

        data = _require(request.data, "--data")
        val = _require(request.val_data, "--val-data") if request.val_data is not None else data
        resolved = with_options(preset, "biaser", {
            "epochs": (request.epochs, "--epochs"),
            "condition_on_ego_plan": (request.condition_on_ego_plan,
                                      "--condition-on-ego-plan")})
        try:
            result = train_womd_biaser(resolved, request.cvae, data, val, request.out,
                                       resume=request.resume, progress=request.progress)
        except NonFiniteLossError as exc:
            raise _stopped(exc) from exc
        return TrainSummary(result.best_epoch, "val risk |error|(4)", result.best_value,
                            request.out / "best.pt")

    def evaluate(self, preset: WomdPreset, request: EvalRequest) -> EvalSummary:
        """Table 2 (:func:`models.womd.table2.evaluate_womd`, written by the evaluation side)."""
        import importlib

        try:
            table2 = importlib.import_module("models.womd.table2")
        except ImportError as exc:
            raise OptionError("--preset", "WOMD evaluation (Table 2) is not available in this "
                                          "build yet") from exc
        result: EvalSummary = table2.evaluate_womd(preset, request)
        return result


FAMILY = WomdFamily()


def _cvae_metric_label(selection: str, val_samples: int) -> str:
    """How the CVAE's ``best.pt`` selection is printed (``cvae.selection``)."""
    labels = {"min_fde": f"val minFDE({val_samples})",
              "energy_score": f"val energy score({val_samples})",
              "energy_score_final": f"val energy score final({val_samples})"}
    return labels.get(str(selection), str(selection))
