"""The WOMD tab with the real `WomdForecaster` (untrained womd-tiny weights, seeded)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from models.risk import cvar
from models.womd.biased_encoder import WomdBiasedEncoder
from models.womd.cvae import WomdCVAE
from models.womd.predictor import WomdForecaster
from models.womd.presets import load_preset
from preprocess.plot_scene import read_sample
from viewer.sources import ViewerSources
from viewer.womd_tab import REFERENCE_SAMPLES, WomdRequest, WomdViewer

SHARD = "synthetic_interactive_scenario.tfrecord.parquet"


def _forecaster() -> WomdForecaster:
    torch.manual_seed(0)
    preset = load_preset("womd-tiny")
    biaser = WomdBiasedEncoder(preset.model)
    with torch.no_grad():  # untrained output layers may start at zero: make sigma matter
        for p in biaser.parameters():
            p.normal_(0.0, 0.2)
    return WomdForecaster(WomdCVAE(preset.model), preset, biaser, device="cpu")


def test_real_forecaster_in_the_womd_tab(shards_dir: Path) -> None:
    sources = ViewerSources.from_options(shards_dir)
    forecaster = _forecaster()
    viewer = WomdViewer(sources, forecaster)
    view = viewer.render(WomdRequest(SHARD, 0, sigma=0.9, num_samples=8, seed=2))
    assert view.forecasts_m["unbiased"].shape == (8, 80, 2)
    assert view.forecasts_m["biased"].shape == (8, 80, 2)
    batch = read_sample(sources.shard(SHARD), 0).to("cpu")
    ctx = forecaster.encode(batch)
    expected = forecaster.sample(ctx, batch, 8, 0.9, torch.Generator().manual_seed(3))
    np.testing.assert_allclose(view.forecasts_m["biased"], expected[0].numpy(), atol=1e-5)
    np.testing.assert_allclose(view.costs["biased"],
                               forecaster.cost(batch, expected)[0].numpy(), atol=1e-5)
    ref = forecaster.sample(ctx, batch, REFERENCE_SAMPLES, None,
                            torch.Generator().manual_seed(12345))
    key = f"CVaR reference at sigma 0.9 ({REFERENCE_SAMPLES} unbiased)"
    assert abs(view.numbers[key] - float(cvar(forecaster.cost(batch, ref)[0], 0.9))) < 1e-5
    moved = viewer.render(WomdRequest(SHARD, 0, sigma=0.1, num_samples=8, seed=2))
    assert not np.array_equal(moved.image_rgb, view.image_rgb)
    np.testing.assert_array_equal(moved.forecasts_m["unbiased"], view.forecasts_m["unbiased"])
