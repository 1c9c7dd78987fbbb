"""Forecasts of the predicted agent at a replanning step, in each scene's layout frame.

- `LearnedForecasts`: the scene so far as a shard-format sample (`scenes.scenario_batch`), the
  ego's row carrying the plan the forecasts are conditioned on (the warm-started initial plan
  of the solve, as the didactic planner conditions on its initial plan), through a trained
  forecaster's public API (`encode` once per step for all scenes, then `sample`): unbiased
  (sigma None) or risk-biased at sigma.
- `OracleForecasts`: the simulator's own re-simulated futures of the scene (futures.parquet of
  `rap synth generate --resample K`), drawn at the current step with the ego as the recorded
  scene drove it; at a later step their remaining part, extended at constant velocity.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from planning.closed_loop.scenes import (
    EpisodeScene,
    layout_to_world,
    scenario_samples,
    window_scenario,
    world_to_layout,
)
from preprocess.config import PreprocessConfig
from preprocess.data.loader import EGO_ROW
from preprocess.shards.futures import FutureSet
from synth.reactive import ReactiveScenes
from synth.scene import CURRENT

PAST = CURRENT + 1


@dataclass
class StepView:
    """What a forecast source may read at a replanning step.

    Attributes:
        scenes: the episodes' scenes (S).
        world: their closed-loop state (step `world.t`).
        plan_xy_m: (S, T, 2) the ego plan to condition on (layout frame).
        plan_vel_mps: (S, T, 2) its velocities.
        pred_now_m: (S, 2) predicted agent's position now (layout frame).
    """

    scenes: Sequence[EpisodeScene]
    world: ReactiveScenes
    plan_xy_m: np.ndarray
    plan_vel_mps: np.ndarray
    pred_now_m: np.ndarray


class ForecastSource(Protocol):
    """Samples of the predicted agent's future."""

    def forecasts(
        self, view: StepView, n_samples: int, generator: torch.Generator
    ) -> np.ndarray:
        """(S, n, T, 2) positions, layout frame, steps t + 1 .. t + T."""
        ...


def _world_to_frame(xy_w: np.ndarray, origin: np.ndarray, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    d = xy_w - origin
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


class LearnedForecasts:
    """A trained forecaster (see module docs).

    Args:
        forecaster: `models.womd.forecast_api.load_forecaster(...)` or anything with its
            `encode` / `sample` / `device` (the public predictor API).
        sigma: None for unbiased samples, else the biased encoder's risk level.
        preprocess: the sample builder's settings (those of the training shards).
    """

    def __init__(
        self, forecaster: Any, sigma: float | None, preprocess: PreprocessConfig | None = None
    ) -> None:
        self.forecaster = forecaster
        self.sigma = sigma
        self.preprocess = preprocess if preprocess is not None else PreprocessConfig()

    def batch(self, view: StepView) -> tuple[Any, list[int]]:
        """Build the loader batch of the scene so far, the plan in the ego's future row.

        Returns:
            The batch (None if no scene gave a sample) and the scenes it holds, in order.
        """
        t = view.world.t
        maps = [sc.scene_map(self.preprocess) for sc in view.scenes]
        scs = [
            window_scenario(sc, view.world.scene_rollout(k, 0, t + 1), t, map_features=m.features)
            for k, (sc, m) in enumerate(zip(view.scenes, maps, strict=True))
        ]
        batch, kept = scenario_samples(scs, self.preprocess, [m.geometry for m in maps])
        if batch is None:
            return None, kept
        steps = view.plan_xy_m.shape[1]
        for k, j in enumerate(kept):
            sc = view.scenes[j]
            ego_id = sc.track_id(sc.plan.ego)
            if int(batch.agent_track_ids[k, EGO_ROW]) != ego_id:
                raise ValueError(f"{sc.scenario_id}: the sample's ego row is not the ego")
            world = layout_to_world(sc.placement, view.plan_xy_m[j])
            xy = _world_to_frame(world, batch.frame_origin_xy_m[k], float(batch.frame_yaw_rad[k]))
            yaw = sc.placement.yaw_rad - float(batch.frame_yaw_rad[k])
            cy, sy = np.cos(yaw), np.sin(yaw)
            v = view.plan_vel_mps[j]
            vel = np.stack([cy * v[:, 0] - sy * v[:, 1], sy * v[:, 0] + cy * v[:, 1]], -1)
            heading = np.arctan2(vel[:, 1], vel[:, 0])
            st = batch.agent_states[k, EGO_ROW]
            size = st[PAST - 1, 5:7]
            n = min(steps, st.shape[0] - PAST)
            st[PAST : PAST + n, 0:2] = xy[:n]
            st[PAST : PAST + n, 2] = heading[:n]
            st[PAST : PAST + n, 3:5] = vel[:n]
            st[PAST : PAST + n, 5:7] = size
            batch.agent_valid[k, EGO_ROW, PAST : PAST + n] = True
        return batch, kept

    def forecasts(self, view: StepView, n_samples: int, generator: torch.Generator) -> np.ndarray:
        """(S, n, T, 2) layout-frame samples (see `ForecastSource`).

        A scene whose pair gave no sample (the predicted agent has left the sensor range)
        gets the agent held where it is: there is nothing to forecast.
        """
        steps = view.plan_xy_m.shape[1]
        out = np.broadcast_to(
            view.pred_now_m[:, None, None], (len(view.scenes), n_samples, steps, 2)
        ).copy()
        batch, kept = self.batch(view)
        if batch is None:
            return out
        fc = self.forecaster
        with torch.inference_mode():  # no autograd bookkeeping at all (the same values)
            tb = batch.to(fc.device)
            ctx = fc.encode(tb)
            samples = fc.sample(ctx, tb, n_samples, sigma=self.sigma, generator=generator)
        world = batch.to_world(samples.float().cpu().numpy().astype(np.float64))  # row 0's
        for k, j in enumerate(kept):
            out[j] = world_to_layout(view.scenes[j].placement, world[k])[:, :steps]
        return out


class MissingFuturesError(ValueError):
    """A scene without re-simulated futures (the oracle needs futures.parquet)."""


class OracleForecasts:
    """The simulator's re-simulated futures (see module docs).

    Args:
        futures: `preprocess.shards.futures.read_futures(...)`: (scenario_id, track_id) ->
            FutureSet.
    """

    def __init__(self, futures: dict[tuple[str, int], FutureSet]) -> None:
        self.futures = futures

    def check(self, scenes: Sequence[EpisodeScene]) -> None:
        """Raise MissingFuturesError naming the first scene without futures."""
        for sc in scenes:
            key = (sc.scenario_id, sc.track_id(sc.plan.predicted))
            if key not in self.futures:
                raise MissingFuturesError(
                    f"no re-simulated futures for scene {sc.scenario_id} (track {key[1]}) in the "
                    "futures file: it belongs to another synth set"
                )

    def forecasts(self, view: StepView, n_samples: int, generator: torch.Generator) -> np.ndarray:
        """(S, n, T, 2) layout-frame samples (see `ForecastSource`)."""
        off = view.world.t - CURRENT
        steps = view.plan_xy_m.shape[1]
        out = []
        for sc in view.scenes:
            key = (sc.scenario_id, sc.track_id(sc.plan.predicted))
            xy = world_to_layout(sc.placement, self.futures[key].futures_xy_m)  # (K, 80, 2)
            kk = xy.shape[0]
            pick = torch.randperm(kk, generator=generator)[: min(n_samples, kk)].numpy()
            if n_samples > kk:
                pick = np.resize(pick, n_samples)
            part = xy[pick, off:]
            if off > 0:
                last = part[:, -1:]
                vel = (part[:, -1:] - part[:, -2:-1]) if part.shape[1] >= 2 else 0.0 * last
                extra = last + vel * np.arange(1, off + 1)[None, :, None]
                part = np.concatenate([part, extra], axis=1)
            out.append(part[:, :steps])
        return np.stack(out)
