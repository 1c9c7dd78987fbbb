"""The WOMD risk-biased encoder f_psi(x, sigma, ego) -> N(mu_b, diag Sigma_b) (paper sec. 4, 5.4).

It sees the frozen CVAE's scene encoding (the predicted agent and both global contexts), the
ego's vector after the interactions, the ego's own 11-step past through a separate MLP, and
the risk level as two features: sigma itself and exp(10 (sigma - 1)), the reference's risk
feature exp(10 (sigma - 0.5)) divided by e^5 so that it lies in (0, 1] instead of
(0.007, 148). With ``condition_on_ego_plan`` it also sees the ego's future (the plan; the
ground truth in training and evaluation), which the paper leaves out to avoid leaking it.

Output: an offset to the inferred prior, scaled by sigma, with a zero-initialised last layer,
so training starts from the unbiased distribution and sigma = 0 (CVaR_0 = the mean) gives
the prior itself, the KL-minimal solution.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from models.latent.mixture import GaussianMixture, LatentKind, shift_mixture
from models.latent.networks import MLP, GaussianEncoder, MixtureEncoder
from models.womd.config import FUTURE_STEPS, PAST_STEPS, WomdModelConfig
from models.womd.encoders import SceneEncoding
from models.womd.features import (
    AGENT_STEP_FEATURES,
    FUTURE_FEATURES,
    ego_past_features,
    future_features,
    row_future,
)
from preprocess.data.loader import EGO_ROW, TorchSampleBatch


def risk_features(sigma: Tensor) -> Tensor:
    """(B,) sigma -> (B, 2): sigma and exp(10 (sigma - 1))."""
    s = sigma.float()
    return torch.stack([s, torch.exp(10.0 * (s - 1.0))], dim=-1)


class WomdBiasedEncoder(nn.Module):
    """MLPs over [scene encoding, ego, ego past, risk (, ego plan)] -> biased latent Gaussian."""

    def __init__(self, config: WomdModelConfig, condition_on_ego_plan: bool = False) -> None:
        super().__init__()
        self.config = config
        self.condition_on_ego_plan = condition_on_ego_plan
        d, h, n = config.width, config.mlp_hidden, config.mlp_layers
        self.ego_past_mlp = MLP(PAST_STEPS * AGENT_STEP_FEATURES, d, h, n)
        self.plan_mlp = (MLP(FUTURE_STEPS * FUTURE_FEATURES, d, h, n)
                         if condition_on_ego_plan else None)
        in_dim = 3 * d + d + d + 2 + (d if condition_on_ego_plan else 0)
        self.encoder: nn.Module
        if config.latent == LatentKind.MIXTURE:
            # Offsets of every component's logit, mean and log-variance: the biased mixture
            # can move weight between components as well as shift them.
            self.encoder = MixtureEncoder(in_dim, config.components, config.latent_dim, h, n,
                                          -1e9, 1e9)
        else:
            self.encoder = GaussianEncoder(in_dim, config.latent_dim, h, n, config.min_logvar,
                                           config.max_logvar)
        mlp = self.encoder.mlp
        assert isinstance(mlp, nn.Sequential)
        last = mlp[-1]
        assert isinstance(last, nn.Linear)
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)

    def forward(
        self,
        encoding: SceneEncoding,
        prior_mu: Tensor | GaussianMixture,
        prior_logvar: Tensor | None,
        sigma: Tensor,
        batch: TorchSampleBatch,
    ) -> tuple[Tensor, Tensor] | GaussianMixture:
        """Biased latent distribution.

        Args:
            encoding: the frozen CVAE's scene encoding (batch B).
            prior_mu: (B, D) inferred prior mean, or the inferred prior mixture.
            prior_logvar: (B, D) its log-variance (None with a mixture).
            sigma: (B,) risk levels in [0, 1].
            batch: the loader batch (the ego's past, and its future with the plan option).

        Returns:
            mu_b (B, D) and logvar_b (B, D), or the biased mixture: prior + sigma x offsets
            of every component's logit, mean and log-variance.
        """
        ego_past = self.ego_past_mlp(ego_past_features(batch, self.config))
        parts = [encoding.features, encoding.ego, ego_past, risk_features(sigma)]
        if self.plan_mlp is not None:
            future, valid = row_future(batch, EGO_ROW)
            parts.append(self.plan_mlp(future_features(future, valid, self.config)))
        out = self.encoder(torch.cat([p.float() for p in parts], dim=-1))
        if isinstance(prior_mu, GaussianMixture):
            assert isinstance(out, GaussianMixture)
            return shift_mixture(prior_mu, out, sigma.float(), self.config.min_logvar,
                                 self.config.max_logvar)
        assert prior_logvar is not None
        mu, logvar = out
        gate = sigma.float().unsqueeze(-1)
        return (prior_mu + gate * mu,
                torch.clamp(prior_logvar + gate * logvar, self.config.min_logvar,
                            self.config.max_logvar))
