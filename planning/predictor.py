"""What the planner needs from a forecaster, and the simulator's own model as a reference.

`Predictor` is the Protocol the CEM planner samples from; the trained didactic models implement
it in `models/didactic/predictor.py` (`CVAEPredictor`). `OraclePredictor` samples the
simulator's true pedestrian model with privileged knowledge of the episode's hidden state
(noise-free current position, heading, favoured pace), optionally forgetting the pace; only the
per-step pace changes and the observation noise stay random. It follows the speed shift when
given the shifted config, which no learned model can: a best-case reference row.
"""

from __future__ import annotations

from typing import Protocol

import torch
from torch import Tensor

from sim.config import SimConfig
from sim.dataset import DidacticData
from sim.pedestrian import sample_paces, walk


class Predictor(Protocol):
    """Samples pedestrian futures for a batch of scenes."""

    def sample(
        self,
        agent_past: Tensor,
        robot_past: Tensor,
        robot_plan: Tensor,
        n_samples: int,
        sigma: float | None,
    ) -> Tensor:
        """Draw forecast samples.

        Args:
            agent_past: (B, 5, 2) observed pedestrian past, metres (world frame).
            robot_past: (B, 5, 2) robot past.
            robot_plan: (B, 45, 2) robot plan (the biased encoder conditions on it).
            n_samples: samples per scene.
            sigma: risk level in [0, 1] of a risk-biased predictor, None for unbiased samples.

        Returns:
            (B, n_samples, 45, 2) pedestrian futures, metres.
        """
        ...


class OraclePredictor:
    """The simulator's pedestrian model given the episode's hidden state (see module docs).

    Args:
        config: simulator parameters the episodes were drawn with (speed scale included).
        clean_now_m: (B, 2) noise-free pedestrian position at the last past step.
        heading_rad: (B,) walking directions.
        is_fast_type: (B,) bool favoured paces.
        know_pace: if False, the favoured pace of each sample is drawn from p_fast instead.
        seed: seed of the sampling generator.
    """

    def __init__(
        self,
        config: SimConfig,
        clean_now_m: Tensor,
        heading_rad: Tensor,
        is_fast_type: Tensor,
        know_pace: bool = True,
        seed: int = 0,
    ) -> None:
        self.config = config
        self.clean_now_m = clean_now_m
        self.heading_rad = heading_rad
        self.is_fast_type = is_fast_type
        self.know_pace = know_pace
        self.generator = torch.Generator().manual_seed(seed)

    @classmethod
    def for_episodes(
        cls, data: DidacticData, config: SimConfig, know_pace: bool = True, seed: int = 0
    ) -> OraclePredictor:
        """Oracle for the episodes of `data` (same order as their rows)."""
        return cls(
            config,
            data.agent_clean_now,
            data.agent_heading,
            data.agent_is_fast_type,
            know_pace,
            seed,
        )

    def sample(
        self,
        agent_past: Tensor,
        robot_past: Tensor,
        robot_plan: Tensor,
        n_samples: int,
        sigma: float | None,
    ) -> Tensor:
        """Draw futures from the true model (see `Predictor.sample`); sigma must be None."""
        if sigma is not None:
            raise ValueError(f"sigma: the oracle samples the true model only, got {sigma}")
        if n_samples < 1:
            raise ValueError(f"n_samples: must be >= 1, got {n_samples}")
        b = agent_past.shape[0]
        if b != self.clean_now_m.shape[0]:
            raise ValueError(
                f"agent_past: batch of {b} scenes, the oracle holds {self.clean_now_m.shape[0]}"
            )
        cfg = self.config
        steps = cfg.num_future
        start = self.clean_now_m.repeat_interleave(n_samples, dim=0)
        heading = self.heading_rad.double().repeat_interleave(n_samples, dim=0)
        if self.know_pace:
            fast_type = self.is_fast_type.repeat_interleave(n_samples, dim=0)
        else:
            fast_type = torch.rand(b * n_samples, generator=self.generator) < cfg.p_fast
        paces = sample_paces(fast_type, steps + 1, cfg, self.generator)
        clean = walk(start, heading, paces, cfg)[:, 1:]
        noise = torch.randn(clean.shape, generator=self.generator, dtype=torch.float64)
        noisy = clean + cfg.position_noise_std_m * noise
        return noisy.to(torch.float32).reshape(b, n_samples, steps, 2)
