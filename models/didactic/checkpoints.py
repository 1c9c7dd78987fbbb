"""Rebuild the didactic CVAE and biased encoder from their training folders."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from models.didactic.biased_encoder import BiasedEncoder
from models.didactic.config import DidacticPreset, ModelConfig
from models.didactic.cvae import DidacticCVAE
from models.didactic.presets import preset_from_dict
from models.training.checkpoint import BEST_NAME, CheckpointError, check_config, load_checkpoint
from models.training.config_io import dataclass_from_dict, to_jsonable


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
    config = payload["config"]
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
    biaser = BiasedEncoder(model_cfg, residual=bool(config["biaser"].get("residual", True)),
                           sigma_gate=bool(config["biaser"].get("sigma_gate", False)))
    biaser.load_state_dict(payload["modules"]["biaser"])
    biaser.eval()
    biaser.requires_grad_(False)
    return biaser, config, path


def preset_of(config: dict[str, Any], path: Path) -> DidacticPreset:
    """Rebuild the preset sections saved in a checkpoint config, as a :class:`DidacticPreset`."""
    fields = {k: v for k, v in config.items() if k in DidacticPreset.__dataclass_fields__}
    return preset_from_dict(fields, str(path))
