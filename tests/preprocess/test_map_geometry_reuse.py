"""Map chunks built once and reused: the samples of every window are the same bytes."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from preprocess.build.polylines import build_map_chunks, map_chunk_geometry
from preprocess.build.samples import build_samples
from preprocess.config import PairMode, PreprocessConfig
from preprocess.womd.reader import iter_scenarios
from preprocess.womd.scenario import Scenario


def _real(samples: Path, name: str) -> Scenario:
    records = list(iter_scenarios(samples / f"{name}.tfrecord"))
    assert records[0].scenario is not None
    return records[0].scenario


def _same_samples(a: object, b: object) -> None:
    for f in fields(a):  # type: ignore[arg-type]
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, f.name
            assert x.tobytes() == y.tobytes(), f.name
        else:
            assert x == y, f.name


@pytest.mark.parametrize("name", ["scenario_regular", "scenario_interactive"])
def test_samples_with_prebuilt_chunks_are_the_same_bytes(womd_samples: Path, name: str) -> None:
    scenario = _real(womd_samples, name)
    config = PreprocessConfig(pairs=PairMode.SDC)
    geometry = map_chunk_geometry(scenario.map, config.chunk_points, config.chunk_spacing_m)
    want, skips = build_samples(scenario, config)
    assert want.num_samples > 0
    got, skips2 = build_samples(scenario, config, geometry)
    _same_samples(got, want)
    assert skips == skips2
    # once the point-major coordinates exist, a second scenario of the same map reuses them
    again, _ = build_samples(scenario, config, geometry)
    _same_samples(again, want)


def test_chunks_of_one_geometry_take_each_windows_signal_states(womd_samples: Path) -> None:
    scenario = _real(womd_samples, "scenario_regular")
    geometry = map_chunk_geometry(scenario.map, 20, 1.0)
    assert geometry.tl_states.shape == (geometry.num_chunks, 0)
    for last in (10, 40, 90):
        steps = np.arange(last - 10, last + 1)
        fresh = build_map_chunks(scenario.map, scenario.traffic_lights, steps, 20, 1.0)
        reused = build_map_chunks(
            scenario.map, scenario.traffic_lights, steps, 20, 1.0, geometry
        )
        assert reused.points_xy_m is geometry.points_xy_m  # shared, not rebuilt
        for f in ("points_xy_m", "valid", "types", "feature_ids", "tl_states"):
            np.testing.assert_array_equal(getattr(reused, f), getattr(fresh, f), err_msg=f)
        assert (fresh.tl_states != -1).any()  # the record has signals: the test can fail
