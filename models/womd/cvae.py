"""The WOMD CVAE: scene encoder, inferred prior, posterior and decoder (paper section 5.4).

Sampling cost: :meth:`WomdCVAE.encode` runs once per scene; :meth:`WomdCVAE.decode` decodes
any number of latent samples per scene in one batched pass ((B, S) rows) of the decoder MLP,
so S samples cost one scene-encoder pass plus one decoder pass over B x S rows.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from models.latent.energy import masked_energy_score, mixture_energy_weights
from models.latent.gaussian import kl_diag_gaussians, sample_diag_gaussian
from models.latent.mixture import (
    GaussianMixture,
    LatentDist,
    LatentKind,
    draw_per_component,
    kl_joint,
)
from models.latent.networks import MLP, GaussianEncoder, MixtureEncoder
from models.womd.config import DT_S, FUTURE_STEPS, DecoderOutput, WomdModelConfig
from models.womd.encoders import SceneEncoder, SceneEncoding
from models.womd.features import FUTURE_FEATURES, future_features, row_future, scene_inputs
from models.womd.lane_paths import LANE_FEATURES, batch_lane_paths, lane_targets, path_to_xy
from preprocess.data.loader import PREDICTED_ROW, TorchSampleBatch


def format_part_sizes(sizes: dict[str, int]) -> str:
    """One line: parameters per part and the total, e.g. for the training log."""
    parts = ", ".join(f"{name} {count:,}" for name, count in sizes.items())
    return f"parameters: {parts}; total {sum(sizes.values()):,}"


class WomdCVAE(nn.Module):
    """CVAE over the predicted agent's 80-step future given the scene, KL to the inferred prior."""

    def __init__(self, config: WomdModelConfig) -> None:
        super().__init__()
        self.config = config
        d, h, n = config.width, config.mlp_hidden, config.mlp_layers
        bounds = (config.min_logvar, config.max_logvar)
        self.scene_encoder = SceneEncoder(config)
        self.is_mixture = config.latent == LatentKind.MIXTURE
        self.prior_encoder: nn.Module
        self.posterior_encoder: nn.Module
        if self.is_mixture:
            k = config.components
            self.prior_encoder = MixtureEncoder(3 * d, k, config.latent_dim, h, n, *bounds)
            self.posterior_encoder = MixtureEncoder(4 * d, k, config.latent_dim, h, n, *bounds)
        else:
            self.prior_encoder = GaussianEncoder(3 * d, config.latent_dim, h, n, *bounds)
            self.posterior_encoder = GaussianEncoder(4 * d, config.latent_dim, h, n, *bounds)
        self.future_encoder = MLP(FUTURE_STEPS * FUTURE_FEATURES, d, h, n)
        self.is_lane = DecoderOutput(config.decoder_output) is DecoderOutput.LANE
        lane_in = d if self.is_lane else 0
        self.decoder = MLP(3 * d + self.latent_size + lane_in, FUTURE_STEPS * 2,
                           config.decoder_hidden or h, config.decoder_layers or n)
        if self.is_lane:
            # The lane choice: a query from [scene, z] against each candidate's embedding.
            self.lane_encoder = MLP(LANE_FEATURES, d, h, n)
            self.lane_query = MLP(3 * d + self.latent_size, d, h, n)

    @property
    def latent_size(self) -> int:
        """Size of the decoder's latent input: D, or D + K ([z, one-hot(c)]) for the mixture."""
        extra = self.config.components if self.is_mixture else 0
        return self.config.latent_dim + extra

    def part_sizes(self) -> dict[str, int]:
        """Parameters per part (the scene encoder split into its four pieces)."""
        enc = self.scene_encoder
        parts: dict[str, nn.Module] = {
            "agent_encoder": enc.agent_encoder, "map_encoder": enc.map_encoder,
            "social_mcg": enc.social, "map_mcg": enc.map_interaction,
            "prior_encoder": self.prior_encoder,
            "posterior_encoder": nn.ModuleList([self.future_encoder, self.posterior_encoder]),
            "decoder": self.decoder,
        }
        if self.is_lane:
            parts["lane_choice"] = nn.ModuleList([self.lane_encoder, self.lane_query])
        return {name: sum(p.numel() for p in m.parameters()) for name, m in parts.items()}

    # -- encoders -------------------------------------------------------------------------
    def encode(self, batch: TorchSampleBatch) -> SceneEncoding:
        """Encode the scenes of a batch once (everything the samples share).

        With the lane decoder the encoding also carries the scenes' candidate lane paths.
        """
        encoding: SceneEncoding = self.scene_encoder(scene_inputs(batch, self.config))
        if self.is_lane:
            cfg = self.config
            encoding.lanes = batch_lane_paths(batch, cfg.max_map_chunks, cfg.lane_candidates,
                                              cfg.lane_max_offset_m, cfg.position_scale_m)
        return encoding

    def prior(self, encoding: SceneEncoding) -> LatentDist:
        """Inferred prior q_phi1(z | x): mu, logvar (B, D), or a GaussianMixture."""
        out: LatentDist = self.prior_encoder(encoding.features)
        return out

    def posterior(self, encoding: SceneEncoding, batch: TorchSampleBatch) -> LatentDist:
        """Posterior q_phi2(z | x, y) from the predicted agent's future (the prior's form)."""
        future, valid = row_future(batch, PREDICTED_ROW)
        encoded = self.future_encoder(future_features(future, valid, self.config))
        return self.posterior_encoder(torch.cat([encoding.features, encoded], dim=-1))

    # -- decoder --------------------------------------------------------------------------
    def lane_logits(self, encoding: SceneEncoding, z: Tensor) -> tuple[Tensor, Tensor]:
        """Return the lane decoder's choice for latents z (B, S, D).

        Returns (B, S, C) logits (-inf on unusable candidates) and the (B, C, d) candidate
        embeddings.
        """
        if not self.is_lane:
            raise ValueError("lane_logits: this CVAE has no lane decoder")
        lanes = encoding.lanes
        if lanes is None:
            raise ValueError("decode: the lane decoder needs the encoding's lane paths "
                             "(WomdCVAE.encode builds them)")
        batch, n_samples, _ = z.shape
        features = encoding.features.unsqueeze(1).expand(batch, n_samples, -1)
        emb = self.lane_encoder(lanes.features.to(features.dtype))
        query = self.lane_query(torch.cat([features, z.to(features.dtype)], dim=-1))
        logits = torch.einsum("bsd,bcd->bsc", query.float(), emb.float())
        logits = logits / math.sqrt(emb.shape[-1])
        return logits.masked_fill(~lanes.valid.unsqueeze(1), -torch.inf), emb

    def decode(self, encoding: SceneEncoding, z: Tensor, lane_choice: Tensor | None = None
               ) -> Tensor:
        """Decode latent samples.

        Args:
            encoding: the scenes (batch B).
            z: (B, S, D) latent samples.
            lane_choice: with the lane decoder, (B, S) candidate per sample (training decodes
                the posterior's samples on the recorded future's lane); None: the choice of
                largest logit, a function of z, so every sample's randomness is its latent.

        Returns:
            (B, S, 80, 2) future positions of the predicted agent, frame metres.
        """
        batch, n_samples, size = z.shape
        if size != self.latent_size:
            raise ValueError(f"decode: latents of size {size}, this CVAE takes "
                             f"{self.latent_size}")
        features = encoding.features.unsqueeze(1).expand(batch, n_samples, -1)
        if self.is_lane:
            return self._decode_lane(encoding, z, features, lane_choice)
        out = self.decoder(torch.cat([features, z.to(features.dtype)], dim=-1))
        out = out.view(batch, n_samples, FUTURE_STEPS, 2)
        mode = DecoderOutput(self.config.decoder_output)
        if mode is DecoderOutput.POSITION:
            return out * self.config.position_scale_m
        elif mode is DecoderOutput.ACCELERATION:
            # Twice-integrated accelerations from the current state (semi-implicit Euler):
            # v_t = v_0 + dt sum_{j<=t} a_j, p_t = p_0 + dt sum_{j<=t} v_j.
            accel = out * self.config.accel_scale_mps2
            vel = encoding.current_vel_mps[:, None, None, :] + DT_S * torch.cumsum(accel, 2)
            return encoding.current_pos_m[:, None, None, :] + DT_S * torch.cumsum(vel, 2)
        else:  # pragma: no cover - exhaustive
            raise ValueError(f"model.decoder_output: unknown mode {mode!r}")

    def _decode_lane(self, encoding: SceneEncoding, z: Tensor, features: Tensor,
                     lane_choice: Tensor | None) -> Tensor:
        """Decode on the chosen paths.

        Accelerations along (s) and across (d) the chosen path, integrated from the agent's
        current state in that path's frame (semi-implicit Euler, as the default decoder).
        """
        logits, emb = self.lane_logits(encoding, z)
        batch, n_samples, _ = z.shape
        if lane_choice is None:
            choice = logits.argmax(-1)
        else:
            if lane_choice.shape != (batch, n_samples):
                raise ValueError(f"decode: lane_choice of shape {tuple(lane_choice.shape)}, "
                                 f"expected {(batch, n_samples)}")
            choice = lane_choice.long()
        chosen = torch.gather(emb, 1, choice.unsqueeze(-1).expand(-1, -1, emb.shape[-1]))
        out = self.decoder(torch.cat([features, z.to(features.dtype), chosen], dim=-1))
        accel = out.view(batch, n_samples, FUTURE_STEPS, 2).float() * self.config.accel_scale_mps2
        assert encoding.lanes is not None
        path = encoding.lanes.take(choice)
        _, tangent = path_to_xy(path.points, path.arc, path.count, path.s0.unsqueeze(-1),
                                torch.zeros_like(path.s0).unsqueeze(-1))
        tangent = tangent[..., 0, :]  # (B, S, 2)
        normal = torch.stack([-tangent[..., 1], tangent[..., 0]], dim=-1)
        vel = encoding.current_vel_mps.float().unsqueeze(1)
        v0 = torch.stack([(vel * tangent).sum(-1), (vel * normal).sum(-1)], dim=-1)
        v = v0.unsqueeze(2) + DT_S * torch.cumsum(accel, 2)
        sd = torch.stack([path.s0, path.d0], -1).unsqueeze(2) + DT_S * torch.cumsum(v, 2)
        xy, _ = path_to_xy(path.points, path.arc, path.count, sd[..., 0], sd[..., 1])
        return xy

    # -- training objective ---------------------------------------------------------------
    def elbo_loss(
        self,
        batch: TorchSampleBatch,
        kl_weight: float,
        free_bits: float,
        generator: torch.Generator | None = None,
        log_noise_m: Tensor | None = None,
        energy_weight: float = 0.0,
        energy_samples: int = 8,
        lane_choice_weight: float = 1.0,
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """Negative ELBO with the KL to the inferred prior (paper eq. 2) and free bits.

        KL per latent dimension averaged over the batch and clamped below at ``free_bits``.
        Reconstruction, two forms (docs/womd.md, "The CVAE's reconstruction term"):

        - ``log_noise_m`` None (the reference's form): squared error (m^2, x and y summed) of
          the predicted agent's valid future steps, averaged over its valid steps, then over
          the batch; loss = recon + kl_weight * KL. As a likelihood this is a Gaussian of
          about 6.3 m standard deviation per coordinate, so the KL dominates and the latent
          carries little of the future.
        - ``log_noise_m`` a learned scalar log sigma (metres): the Gaussian negative
          log-likelihood sum_t [|err_t|^2 / (2 sigma^2) + 2 log sigma] over the valid steps
          (a calibrated decoder: sigma settles at the residual's own scale), plus
          kl_weight * KL, the whole divided by the 80 future steps to keep the loss's scale.

        Scenes with no valid future step contribute no reconstruction term.

        Prior-sample term (``energy_weight`` > 0): ``energy_weight`` times the energy score
        (``models.latent.energy.masked_energy_score``, metres, over the valid steps) of
        ``energy_samples`` reparameterised draws from the inferred prior, decoded, against
        the recorded future, averaged over the batch. The energy score is a strictly proper
        scoring rule, so this term is minimised by the true conditional distribution: it
        trains the prior and the decoder on what a forecast actually samples, which the
        ELBO does not (its reconstruction sees posterior samples only). A mixture draws
        ``energy_samples`` per component, weighted so that the score is exact in the
        component (``mixture_energy_weights``). With weight 0 nothing is drawn and the loss
        is the ELBO's, bit for bit.

        Args:
            batch: loader batch on the model's device.
            kl_weight: weight of the KL term.
            free_bits: nats per latent dimension left unpenalised.
            generator: seeds the posterior sample.
            log_noise_m: learned log noise scale, or None for the reference's form.
            energy_weight: weight of the prior-sample energy score (0: the paper's loss).
            energy_samples: prior draws per scene (per component for a mixture), >= 2.
            lane_choice_weight: with the lane decoder, weight of the choice's cross-entropy.

        Lane decoder: the posterior's samples are decoded on the candidate that fits the
        recorded future best (``models.womd.lane_paths.lane_targets``), and the loss gains
        ``lane_choice_weight`` times the cross-entropy of the choice given the posterior
        latent against that candidate (weighted by q(c | x, y) for a mixture), so the latent
        learns which lane the agent takes and prior samples choose among the lanes.

        Returns:
            The scalar loss and detached scalars ``recon_m2``, ``kl``, ``ade_m`` (and
            ``noise_m`` with a learned noise, ``energy_m`` with the prior-sample term,
            ``lane_ce`` and ``lane_acc`` with the lane decoder).
        """
        encoding = self.encode(batch)
        prior = self.prior(encoding)
        post = self.posterior(encoding, batch)
        future, valid = row_future(batch, PREDICTED_ROW)
        w = valid.float()
        count = w.sum(-1).clamp(min=1.0)
        target: Tensor | None = None
        if self.is_lane:
            assert encoding.lanes is not None
            target, target_set, has_target = lane_targets(encoding.lanes, future, valid)
        lane_terms: tuple[Tensor, Tensor] | None = None
        if isinstance(post, GaussianMixture) and isinstance(prior, GaussianMixture):
            # Exact in the component: one posterior sample per component, weighted by
            # q(c | x, y); the KL of the joint (c, z) is exact (models.latent.mixture).
            z, weights = draw_per_component(post, 1, generator)
            choice = None if target is None else target[:, None].expand(-1, z.shape[1])
            pred = self.decode(encoding, z, choice).float()  # (B, K, 80, 2)
            if target is not None:
                lane_terms = self._lane_ce(encoding, z, target_set, weights.float())
            sq_k = ((pred - future.unsqueeze(1)) ** 2).sum(-1)  # (B, K, 80)
            wk = weights.float()
            sq = (wk.unsqueeze(-1) * sq_k).sum(1)
            ade = (wk * (((sq_k + 1e-12).sqrt() * w.unsqueeze(1)).sum(-1) / count[:, None])
                   ).sum(-1)
            kl_cat, kl_dim = kl_joint(post, prior)
            kl_free = (torch.clamp(kl_dim.mean(0), min=free_bits).sum()
                       + torch.clamp(kl_cat.mean(), min=free_bits))
            kl_total = kl_cat + kl_dim.sum(-1)
        else:
            assert not isinstance(post, GaussianMixture) and not isinstance(
                prior, GaussianMixture)
            mu_q, logvar_q = post
            prior_mu, prior_logvar = prior
            z = sample_diag_gaussian(mu_q, logvar_q, 1, generator)
            choice = None if target is None else target[:, None]
            pred = self.decode(encoding, z, choice)[:, 0].float()
            if target is not None:
                lane_terms = self._lane_ce(encoding, z, target_set,
                                           torch.ones_like(z[..., 0]))
            sq = ((pred - future) ** 2).sum(-1)
            ade = ((sq + 1e-12).sqrt() * w).sum(-1) / count
            kl_dim = kl_diag_gaussians(mu_q.float(), logvar_q.float(), prior_mu.float(),
                                       prior_logvar.float())
            kl_free = torch.clamp(kl_dim.mean(0), min=free_bits).sum()
            kl_total = kl_dim.sum(-1)
        recon = (sq * w).sum(-1) / count
        parts = {"recon_m2": recon.mean().detach(), "kl": kl_total.mean().detach(),
                 "ade_m": ade.mean().detach()}
        if log_noise_m is None:
            loss = recon.mean() + kl_weight * kl_free
        else:
            log_sigma = log_noise_m.float()
            nll = ((sq * w).sum(-1) * (0.5 * torch.exp(-2.0 * log_sigma))
                   + 2.0 * log_sigma * w.sum(-1))
            loss = (nll.mean() + kl_weight * kl_free) / FUTURE_STEPS
            parts["noise_m"] = log_sigma.detach().exp()
        if lane_terms is not None:
            ce, hit = lane_terms
            has = has_target.float()
            ce_mean = (ce * has).sum() / has.sum().clamp(min=1.0)
            loss = loss + lane_choice_weight * ce_mean
            parts["lane_ce"] = ce_mean.detach()
            parts["lane_acc"] = ((hit * has).sum() / has.sum().clamp(min=1.0)).detach()
        if energy_weight > 0.0:
            score = self.prior_energy_score(encoding, prior, future, valid, energy_samples,
                                            generator)
            loss = loss + energy_weight * score.mean()
            parts["energy_m"] = score.mean().detach()
        return loss, parts

    def _lane_ce(self, encoding: SceneEncoding, z: Tensor, target_set: Tensor,
                 weights: Tensor) -> tuple[Tensor, Tensor]:
        """Cross-entropy of the lane choice given latents z (B, S, D) against the target.

        The target is a set (B, C) of equivalent candidates: the loss is -log of the choice's
        probability summed over the set. Returns (B,) the cross-entropy and (B,) the share
        of the choice's argmax inside the set, both weighted over S by ``weights`` (B, S)
        summing to 1.
        """
        logits, _ = self.lane_logits(encoding, z)
        logp = torch.log_softmax(logits, -1)
        in_set = target_set.unsqueeze(1).expand_as(logp)
        ce = -torch.logsumexp(logp.masked_fill(~in_set, -torch.inf), -1)
        hit = torch.gather(in_set, -1, logits.argmax(-1, keepdim=True)).squeeze(-1).float()
        return (weights * ce).sum(-1), (weights * hit).sum(-1).detach()

    def prior_energy_score(self, encoding: SceneEncoding, prior: LatentDist, future: Tensor,
                           valid: Tensor, n_samples: int,
                           generator: torch.Generator | None = None) -> Tensor:
        """(B,) energy score of decoded prior draws against the future, differentiable.

        ``n_samples`` reparameterised draws (per component, weighted exactly in the
        component, for a mixture); see :meth:`elbo_loss`.
        """
        if isinstance(prior, GaussianMixture):
            z, _ = draw_per_component(prior, n_samples, generator)
            obs_w, pair_w = mixture_energy_weights(prior.weights(), n_samples)
            pred = self.decode(encoding, z).float()
            return masked_energy_score(pred, future.float(), valid, pair_w, obs_w)
        z = sample_diag_gaussian(prior[0], prior[1], n_samples, generator)
        pred = self.decode(encoding, z).float()
        return masked_energy_score(pred, future.float(), valid)
