"""Table 2's cells depend only on the data, the pair, the seed and their own options.

Each column group draws from its own stream with one generator per scene, so adding
`--futures` or `--plot`, another `--batch-size` or another sigma list leaves every cell that
both tables have as it is; another `--seed` changes them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import torch

from models.womd.biased_encoder import WomdBiasedEncoder
from models.womd.cvae import WomdCVAE
from models.womd.forecast_api import load_forecaster
from models.womd.futures_truth import read_futures
from models.womd.predictor import WomdForecaster
from models.womd.presets import load_preset
from models.womd.table2 import Table2Config, Table2Result, evaluate_table2, scene_generators
from preprocess.data.loader import RoleAssignment, iter_batches, load_samples
from tests.models.womd_eval.stub import write_futures_file


@pytest.fixture(scope="module")
def futures(fixture_shards: Path, tmp_path_factory: pytest.TempPathFactory) -> Any:
    path = tmp_path_factory.mktemp("streams") / "futures.parquet"
    write_futures_file(path, load_samples(fixture_shards), [-2.0, 0.0, 2.0, 4.0])
    return read_futures(path)


def _mixture_forecaster() -> WomdForecaster:
    preset = load_preset("womd-tiny-mixture")
    torch.manual_seed(0)
    biaser = WomdBiasedEncoder(preset.model)
    with torch.no_grad():  # a non-zero offset, so that sigma changes the distribution
        for p in biaser.parameters():
            p.add_(0.05)
    return WomdForecaster(WomdCVAE(preset.model), preset, biaser, device="cpu")


def _run(forecaster: Any, shards: Path, futures: Any, **options: Any) -> dict[tuple, Any]:
    config = Table2Config(**{"sigmas": (0.0, 0.95), "reference_samples": 16,
                             "curve_max_samples": 4, "batch_size": 4, **options})
    batches = iter_batches(shards, batch_size=config.batch_size, roles=RoleAssignment.STORED)
    result: Table2Result = evaluate_table2(forecaster, batches, config, futures, progress=False)
    return {(row.model, row.sigma, key): (value.mean, value.stderr)
            for row in result.rows for key, value in row.stats.items() if value is not None}


def _same_shared_cells(a: dict[tuple, Any], b: dict[tuple, Any]) -> int:
    # Up to float32 rounding: another batch size gives the networks other matrix shapes
    # (differences near 1e-8); drawing from a shared stream changed cells by whole percents.
    shared = set(a) & set(b)
    for key in shared:
        assert a[key] == pytest.approx(b[key], rel=1e-5, abs=1e-7), key
    return len(shared)


@pytest.mark.parametrize("which", ["gaussian", "mixture"])
def test_cells_do_not_depend_on_futures_plot_batch_size_or_other_sigmas(
        which: str, tiny_pair: tuple[Path, Path], fixture_shards: Path, futures: Any) -> None:
    forecaster = (load_forecaster(*tiny_pair, device="cpu") if which == "gaussian"
                  else _mixture_forecaster())
    base = _run(forecaster, fixture_shards, futures)
    assert ("RAP", 0.95, "energy_score") in base and ("unbiased CVAE", None,
                                                      "energy_distance") in base
    n_base = len(base)
    assert _same_shared_cells(base, _run(forecaster, fixture_shards, None)) >= n_base // 3
    assert _same_shared_cells(base, _run(forecaster, fixture_shards, futures,
                                         plot=True)) == n_base
    assert _same_shared_cells(base, _run(forecaster, fixture_shards, futures,
                                         batch_size=3)) == n_base
    assert _same_shared_cells(base, _run(forecaster, fixture_shards, futures,
                                         sigmas=(0.95,))) > 0
    other_seed = _run(forecaster, fixture_shards, futures, seed=1)
    key = ("unbiased CVAE", None, "fde")
    assert other_seed[key] != pytest.approx(base[key], rel=1e-9)


def test_scene_generators_are_per_scene_and_per_stream() -> None:
    a = scene_generators(0, 1, 5, 3)
    b = scene_generators(0, 1, 6, 1)
    assert torch.equal(torch.randn(4, generator=a[1]), torch.randn(4, generator=b[0]))
    c = scene_generators(0, 2, 6, 1)
    d = scene_generators(0, 1, 6, 1, sigma=0.5)
    first = torch.randn(4, generator=scene_generators(0, 1, 6, 1)[0])
    assert not torch.equal(first, torch.randn(4, generator=c[0]))
    assert not torch.equal(first, torch.randn(4, generator=d[0]))
