"""`WomdForecaster`: a trained WOMD CVAE, optionally with its biased encoder, for inference.

The interface evaluation, plotting, `rap forecast` and planners use (docs/womd.md "Python
API"): ``load`` two training folders, ``encode`` a batch once, ``sample`` any number of
unbiased (sigma None) or risk-biased forecasts from that one encoding, ``cost`` them against
the ego's ground-truth future. Forecasts are in the batch frame (the predicted agent's frame
at the current step); ``SampleBatch.to_world`` maps them back to world coordinates.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from models.latent.gaussian import sample_diag_gaussian
from models.latent.mixture import GaussianMixture, Generators, draw
from models.training.checkpoint import BEST_NAME, CheckpointError, ConfigMismatchError, check_config
from models.training.config_io import dataclass_from_dict
from models.training.distributed import pick_device
from models.womd.adapter import WomdAdapter, WomdContext
from models.womd.biased_encoder import WomdBiasedEncoder
from models.womd.checkpoints import load_womd_biaser, load_womd_cvae
from models.womd.config import WomdBiaserTrainConfig, WomdPreset
from models.womd.cvae import WomdCVAE
from models.womd.presets import preset_from_dict
from models.womd.scene_cost import womd_cost_config
from models.womd.train_cvae import RUN_FIELDS
from preprocess.data.loader import TorchSampleBatch
from preprocess.data.stream import IndexedBatch

PRESET_FIELDS = ("name", "family", "model", "data", "cvae", "biaser", "cost", "torch_threads")


def _indexed(batch: TorchSampleBatch) -> IndexedBatch:
    n = int(batch.agent_states.shape[0])
    return IndexedBatch(batch, torch.arange(n, device=batch.agent_states.device))


def preset_of(config: dict[str, Any], path: Path) -> WomdPreset:
    """Rebuild the preset sections saved in a checkpoint config as a :class:`WomdPreset`."""
    return preset_from_dict({k: v for k, v in config.items() if k in PRESET_FIELDS}, str(path))


class WomdForecaster:
    """A trained WOMD CVAE, optionally with its risk-biased encoder, ready for inference.

    Attributes:
        device: where the networks run (batches must be on it).
        has_biaser: whether ``sample`` accepts a sigma.
        config: the resolved :class:`WomdPreset` read from the checkpoint(s).
        cost_config: the TTC cost parameters of ``cost``.
    """

    def __init__(self, cvae: WomdCVAE, config: WomdPreset,
                 biaser: WomdBiasedEncoder | None = None,
                 device: str | torch.device | None = None) -> None:
        self.device = pick_device(device)
        self.cvae = cvae.to(self.device).eval()
        self.biaser = biaser.to(self.device).eval() if biaser is not None else None
        self.config = config
        self.cost_config = womd_cost_config(config.cost)
        self.adapter = WomdAdapter(self.cvae, self.biaser, self.cost_config, self.device)
        self.generator = torch.Generator().manual_seed(0)

    @property
    def has_biaser(self) -> bool:
        """True when a biased encoder is loaded."""
        return self.biaser is not None

    @classmethod
    def load(cls, cvae_dir: str | Path, biaser_dir: str | Path | None = None,
             device: str | torch.device | None = None, which: str = BEST_NAME
             ) -> WomdForecaster:
        """Load ``best.pt`` of a `rap train cvae` folder and, optionally, of a biaser folder.

        Raises:
            CheckpointError: naming the folder: missing, not a WOMD run, a biaser folder
                given as the CVAE (or the reverse), or a biaser trained on another CVAE.
        """
        cvae, cvae_config, _ = load_womd_cvae(Path(cvae_dir), which)
        biaser = None
        config_dict = dict(cvae_config)
        if biaser_dir is not None:
            biaser, biaser_config, path = load_womd_biaser(Path(biaser_dir), which)
            saved = {k: v for k, v in biaser_config["cvae_config"].items() if k != RUN_FIELDS}
            now = {k: v for k, v in cvae_config.items() if k != RUN_FIELDS}
            try:
                check_config(path, {"cvae": saved}, {"cvae": now})
            except ConfigMismatchError as exc:
                raise CheckpointError(f"--biaser {biaser_dir}: trained on another CVAE than "
                                      f"--cvae {cvae_dir} ({exc})") from exc
            if biaser_config.get("cvae_checksum") is not None:
                from models.womd.train_biaser import cvae_checksum

                if abs(cvae_checksum(cvae) - float(biaser_config["cvae_checksum"])) > 1e-6 * (
                        1.0 + abs(float(biaser_config["cvae_checksum"]))):
                    raise CheckpointError(f"--biaser {biaser_dir}: trained on other CVAE "
                                          f"weights than those of --cvae {cvae_dir}")
            try:  # its section is checked here, so that an error names the biaser's file
                dataclass_from_dict(WomdBiaserTrainConfig, dict(biaser_config["biaser"]),
                                    f"{path}: biaser")
            except ValueError as exc:
                raise CheckpointError(f"--biaser {biaser_dir}: {exc}") from exc
            config_dict["biaser"] = biaser_config["biaser"]
        return cls(cvae, preset_of(config_dict, Path(cvae_dir)), biaser, device)

    @torch.no_grad()
    def encode(self, batch: TorchSampleBatch) -> WomdContext:
        """Scene context of a batch (on ``self.device``), computed once and reused by ``sample``."""
        return self.adapter.encode_context(_indexed(batch))

    @torch.no_grad()
    def sample(self, ctx: WomdContext, batch: TorchSampleBatch, num_samples: int,
               sigma: float | Tensor | None = None,
               generator: Generators = None) -> Tensor:
        """Forecasts of the predicted agent (row 0).

        Args:
            ctx: ``self.encode(batch)``.
            batch: the same batch.
            num_samples: S.
            sigma: None: unbiased samples from the inferred prior; a float or a (B,) tensor
                in [0, 1]: samples of the biased encoder (needs ``has_biaser``).
            generator: seeds the latents (default: the forecaster's own, seeded 0 at load);
                a sequence of B generators draws row b's latents from generator b, so that a
                scene's forecasts do not depend on the other scenes of its batch.

        Returns:
            (B, S, 80, 2) positions in the batch frame, metres.
        """
        if num_samples < 1:
            raise ValueError(f"num_samples must be >= 1, got {num_samples}")
        gen = generator if generator is not None else self.generator
        if sigma is None:
            dist = ctx.prior
        else:
            if self.biaser is None:
                raise ValueError("sigma given but no biaser loaded (pass biaser_dir)")
            n = int(ctx.prior_mu.shape[0])
            sig = (torch.full((n,), float(sigma)) if not isinstance(sigma, Tensor)
                   else sigma.detach().float().reshape(-1).expand(n))
            if bool(((sig < 0) | (sig > 1)).any()):
                raise ValueError(f"sigma must lie in [0, 1], got {sigma!r}")
            dist = self.adapter.biased(ctx, _indexed(batch), sig.to(self.device))
        if isinstance(dist, GaussianMixture) or not isinstance(gen, torch.Generator):
            z = draw(dist, num_samples, gen)
        else:
            z = sample_diag_gaussian(dist[0], dist[1], num_samples, gen)
        return self.adapter.decode(ctx, z)

    @torch.no_grad()
    def cost(self, batch: TorchSampleBatch, forecasts: Tensor) -> Tensor:
        """(B, S) TTC cost of forecasts (B, S, 80, 2) against the ego's ground-truth future."""
        return self.adapter.cost(_indexed(batch), forecasts)
