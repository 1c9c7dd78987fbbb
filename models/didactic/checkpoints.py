"""Rebuild the didactic CVAE and biased encoder from their training folders."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from models.didactic.biased_encoder import BiasedEncoder
from models.didactic.config import (
    BiaserTrainConfig,
    CVAETrainConfig,
    DataConfig,
    DidacticPreset,
    ModelConfig,
)
from models.didactic.cvae import DidacticCVAE
from models.didactic.presets import preset_from_dict
from models.training.checkpoint import BEST_NAME, CheckpointError, check_config, load_checkpoint
from models.training.config_io import dataclass_from_dict, to_jsonable
from riskcore.cost import TTCCostConfig

LEGACY_BIASER_DEFAULTS: dict[str, Any] = {"sigma_gate": False}
"""Biaser fields whose meaning for a checkpoint without them is not today's default.

``sigma_gate`` arrived (default True) after biasers had been trained without the gate, so
a saved config without the field describes an ungated encoder. Every other missing field of
a saved config takes today's default (:func:`with_todays_defaults`).
"""

_SECTIONS: dict[str, type] = {"data": DataConfig, "model": ModelConfig,
                              "cvae": CVAETrainConfig, "biaser": BiaserTrainConfig,
                              "cost": TTCCostConfig}


def with_todays_defaults(config: dict[str, Any], where: str = "checkpoint") -> dict[str, Any]:
    """Return a saved resolved config with every missing field of its sections filled in.

    Sections ``data``, ``model``, ``cvae``, ``biaser``, ``cost`` (and the same inside a
    biaser's ``cvae_config``) are rebuilt through their dataclasses: a field added since the
    checkpoint was written takes today's default (``LEGACY_BIASER_DEFAULTS`` excepted), so
    such a checkpoint resumes, loads and compares equal to a config that leaves the field
    at its default.

    Args:
        config: the ``config`` of a checkpoint payload.
        where: the checkpoint, for error messages.

    Raises:
        CheckpointError: naming the checkpoint and field when a saved section is invalid.
    """
    out = dict(config)
    for name, cls in _SECTIONS.items():
        if isinstance(out.get(name), dict):
            section = dict(out[name])
            if cls is BiaserTrainConfig:
                section = {**LEGACY_BIASER_DEFAULTS, **section}
            try:
                out[name] = to_jsonable(dataclass_from_dict(cls, section, f"{where}:{name}"))
            except (TypeError, ValueError) as exc:
                raise CheckpointError(f"{where}: saved config section {name!r}: {exc}") from exc
    if isinstance(out.get("cvae_config"), dict):
        out["cvae_config"] = with_todays_defaults(out["cvae_config"], f"{where}:cvae_config")
    return out


def _checkpoint_file(run_dir: Path, which: str) -> Path:
    path = run_dir / which if run_dir.is_dir() else run_dir
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found (expected a training folder "
                              f"holding {which}, or a .pt file)")
    return path


def _load_phase(
    run_dir: Path, which: str, phase: str, expect_model: ModelConfig | None
) -> tuple[dict[str, Any], ModelConfig, Path]:
    """Read a checkpoint of one training phase and check its model config.

    Returns:
        (the checkpoint payload, its model config, the checkpoint path).
    """
    path = _checkpoint_file(run_dir, which)
    payload = load_checkpoint(path)
    family = payload["config"].get("family", "didactic")  # didactic runs predate the field
    if family != "didactic":
        raise CheckpointError(f"{path}: a {family!r} checkpoint, not a didactic one (use a "
                              f"{family} preset)")
    config = payload["config"] = with_todays_defaults(payload["config"], str(path))
    if config.get("phase") != phase:
        raise CheckpointError(f"{path}: not a {phase} checkpoint (phase {config.get('phase')!r})")
    model_cfg = dataclass_from_dict(ModelConfig, config["model"], f"{path}:model")
    if expect_model is not None:
        # the saved fields with today's defaults filled in: a checkpoint written before a
        # model field existed equals a config that leaves that field at its default
        check_config(path, {"model": to_jsonable(model_cfg)},
                     {"model": to_jsonable(expect_model)})
    return payload, model_cfg, path


def load_cvae(
    run_dir: Path, which: str = BEST_NAME, expect_model: ModelConfig | None = None
) -> tuple[DidacticCVAE, dict[str, Any], Path]:
    """Load the frozen CVAE of a ``rap train cvae`` folder.

    Args:
        run_dir: the training folder (or a checkpoint file).
        which: ``best.pt`` or ``last.pt``.
        expect_model: when given, the checkpoint's model config must equal it.

    Returns:
        (cvae in eval mode with frozen parameters, its saved config, checkpoint path).
    """
    payload, model_cfg, path = _load_phase(run_dir, which, "cvae", expect_model)
    config = payload["config"]
    cvae = DidacticCVAE(model_cfg)
    cvae.load_state_dict(payload["modules"]["cvae"])
    cvae.eval()
    cvae.requires_grad_(False)
    return cvae, config, path


def load_biaser(
    run_dir: Path, which: str = BEST_NAME, expect_model: ModelConfig | None = None
) -> tuple[BiasedEncoder, dict[str, Any], Path]:
    """Load the biased encoder of a ``rap train biaser`` folder (eval mode, frozen)."""
    payload, model_cfg, path = _load_phase(run_dir, which, "biaser", expect_model)
    config = payload["config"]
    biaser_cfg = dataclass_from_dict(BiaserTrainConfig, config["biaser"], f"{path}:biaser")
    biaser = BiasedEncoder(model_cfg, residual=biaser_cfg.residual,
                           sigma_gate=biaser_cfg.sigma_gate)
    biaser.load_state_dict(payload["modules"]["biaser"])
    biaser.eval()
    biaser.requires_grad_(False)
    return biaser, config, path


def preset_of(config: dict[str, Any], path: Path) -> DidacticPreset:
    """Rebuild the preset sections saved in a checkpoint config, as a :class:`DidacticPreset`."""
    fields = {k: v for k, v in config.items() if k in DidacticPreset.__dataclass_fields__}
    return preset_from_dict(fields, str(path))
