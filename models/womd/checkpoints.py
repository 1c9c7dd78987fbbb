"""Rebuild the WOMD CVAE and biased encoder from their training folders, with clear errors.

A folder is checked before anything is built: it must exist, hold the checkpoint, be of the
WOMD family and of the expected phase (a biaser folder given where a CVAE folder is expected
is named as such), and, when asked, have the expected model config.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from models.training.checkpoint import BEST_NAME, CheckpointError, check_config, load_checkpoint
from models.training.config_io import dataclass_from_dict, to_jsonable
from models.womd.biased_encoder import WomdBiasedEncoder
from models.womd.config import FAMILY, WomdModelConfig
from models.womd.cvae import WomdCVAE


def checkpoint_file(run_dir: Path, which: str, option: str) -> Path:
    """Find the checkpoint of a training folder (or the file itself).

    Raises:
        CheckpointError: a missing folder or checkpoint, naming the path and the option.
    """
    if not run_dir.exists():
        raise CheckpointError(f"{option} {run_dir}: folder not found")
    path = run_dir / which if run_dir.is_dir() else run_dir
    if not path.is_file():
        raise CheckpointError(f"{option} {run_dir}: no {which} in it (expected the folder "
                              f"written by `rap train {option.lstrip('-')}`)")
    return path


def load_phase(run_dir: Path, which: str, phase: str, option: str,
               expect_model: WomdModelConfig | None = None
               ) -> tuple[dict[str, Any], WomdModelConfig, Path]:
    """Read a WOMD checkpoint of one phase and check family, phase and model config.

    Returns:
        (payload, its model config, checkpoint path).

    Raises:
        CheckpointError: naming the path: not a WOMD run, the wrong phase, or a model config
            other than ``expect_model``.
    """
    path = checkpoint_file(Path(run_dir), which, option)
    payload = load_checkpoint(path)
    config = payload.get("config", {})
    family = config.get("family")
    if family != FAMILY:
        raise CheckpointError(f"{option} {path}: not a WOMD run (family {family!r}, phase "
                              f"{config.get('phase')!r}); train it with a womd preset")
    found = config.get("phase")
    if found != phase:
        raise CheckpointError(f"{option} {path}: a {found} checkpoint, expected a {phase} one "
                              f"(give the folder of `rap train {phase}` to {option})")
    model = dataclass_from_dict(WomdModelConfig, config["model"], f"{path}:model")
    if expect_model is not None:
        check_config(path, {"model": to_jsonable(model)}, {"model": to_jsonable(expect_model)})
    return payload, model, path


def load_womd_cvae(run_dir: Path, which: str = BEST_NAME,
                   expect_model: WomdModelConfig | None = None
                   ) -> tuple[WomdCVAE, dict[str, Any], Path]:
    """Load the frozen CVAE of a `rap train cvae` folder: (cvae in eval mode, config, path)."""
    payload, model, path = load_phase(run_dir, which, "cvae", "--cvae", expect_model)
    cvae = WomdCVAE(model)
    cvae.load_state_dict(payload["modules"]["cvae"])
    cvae.eval()
    cvae.requires_grad_(False)
    return cvae, payload["config"], path


def load_womd_biaser(run_dir: Path, which: str = BEST_NAME,
                     expect_model: WomdModelConfig | None = None
                     ) -> tuple[WomdBiasedEncoder, dict[str, Any], Path]:
    """Load the biased encoder of a `rap train biaser` folder (eval mode, frozen)."""
    payload, model, path = load_phase(run_dir, which, "biaser", "--biaser", expect_model)
    config = payload["config"]
    biaser = WomdBiasedEncoder(model, bool(config["biaser"]["condition_on_ego_plan"]))
    biaser.load_state_dict(payload["modules"]["biaser"])
    biaser.eval()
    biaser.requires_grad_(False)
    return biaser, config, path
