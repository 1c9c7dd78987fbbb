"""The didactic forecaster behind the planner's predictor Protocol.

``CVAEPredictor.sample(agent_past, robot_past, robot_plan, n_samples, sigma)`` returns
(B, n_samples, 45, 2) pedestrian futures: from the inferred prior when ``sigma`` is None
(unbiased CVAE), else from the risk-biased encoder conditioned on the robot plan. The
context is encoded once per call and all samples decoded in one batched decoder pass.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor

from models.didactic.biased_encoder import BiasedEncoder
from models.didactic.checkpoints import load_biaser, load_cvae
from models.didactic.cvae import DidacticCVAE
from models.latent.mixture import sample_latent
from models.training.checkpoint import BEST_NAME, check_config


class CVAEPredictor:
    """Unbiased or risk-biased samples of the didactic CVAE (inference only, no gradients).

    The networks see the pedestrian past and, for the biased encoder, the robot plan; the
    robot past is accepted for the Protocol and unused (the pedestrian ignores the robot in
    the simulator, so the unbiased model does not condition on it either).
    """

    def __init__(self, cvae: DidacticCVAE, biaser: BiasedEncoder | None = None,
                 seed: int = 0) -> None:
        self.cvae = cvae.eval()
        self.biaser = biaser.eval() if biaser is not None else None
        self.generator = torch.Generator().manual_seed(seed)

    @classmethod
    def from_checkpoints(cls, cvae_dir: Path | str, biaser_dir: Path | str | None = None,
                         seed: int = 0, which: str = BEST_NAME) -> CVAEPredictor:
        """Load ``best.pt`` of a CVAE folder and, optionally, of a biaser folder.

        Raises:
            ConfigMismatchError: when the biaser was trained on a CVAE of another config.
        """
        cvae, cvae_config, _ = load_cvae(Path(cvae_dir), which)
        biaser = None
        if biaser_dir is not None:
            biaser, biaser_config, path = load_biaser(Path(biaser_dir), which)
            check_config(path, {"cvae": biaser_config["cvae_config"]}, {"cvae": cvae_config})
        return cls(cvae, biaser, seed)

    @torch.no_grad()
    def sample(self, agent_past: Tensor, robot_past: Tensor, robot_plan: Tensor,
               n_samples: int, sigma: float | None) -> Tensor:
        """Forecast samples.

        Args:
            agent_past: (B, 5, 2) pedestrian past, metres.
            robot_past: (B, 5, 2) robot past (unused, see the class docstring).
            robot_plan: (B, 45, 2) robot plan the biased encoder conditions on.
            n_samples: samples per scene.
            sigma: risk level in [0, 1], or None for the unbiased CVAE.

        Returns:
            (B, n_samples, 45, 2) pedestrian futures, metres.
        """
        if n_samples < 1:
            raise ValueError(f"n_samples must be >= 1, got {n_samples}")
        agent_past = agent_past.float()
        context = self.cvae.encode_context(agent_past)
        if sigma is None:
            dist = context.prior
        else:
            if self.biaser is None:
                raise ValueError("sigma given but no biaser loaded (pass biaser_dir)")
            if not 0.0 <= sigma <= 1.0:
                raise ValueError(f"sigma must lie in [0, 1], got {sigma}")
            sigmas = torch.full((agent_past.shape[0],), float(sigma))
            dist = self.biaser(context, sigmas, robot_plan.float())
        return self.cvae.decode(context, sample_latent(dist, n_samples, self.generator))
