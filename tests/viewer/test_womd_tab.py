"""WOMD tab callbacks on the preprocessed fixtures, without a model and with a stub forecaster."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from models.risk import cvar
from preprocess.data.loader import RoleAssignment
from preprocess.plot_scene import read_sample
from tests.viewer.stubs import StubForecaster
from viewer.callbacks import Callbacks, parse_sample_label, sample_label
from viewer.render import cost_colours
from viewer.sources import PathRefused, ViewerSources
from viewer.womd_tab import REFERENCE_SAMPLES, WomdRequest, WomdViewer

SHARD = "synthetic_interactive_scenario.tfrecord.parquet"


@pytest.fixture
def sources(shards_dir: Path) -> ViewerSources:
    return ViewerSources.from_options(shards_dir)


def test_sample_list_and_filters(sources: ViewerSources) -> None:
    viewer = WomdViewer(sources)
    rows = viewer.samples(SHARD)
    assert [r["index"] for r in rows] == [0]
    first = read_sample(sources.shard(SHARD), 0)
    assert rows[0]["scenario_id"] == first.scenario_id[0]
    assert (rows[0]["predicted type"], rows[0]["ego type"]) == ("VEHICLE", "VEHICLE")
    assert viewer.filter_samples(SHARD, ["VEHICLE"]) == rows
    assert viewer.filter_samples(SHARD, ["PEDESTRIAN"]) == []
    assert viewer.filter_samples(SHARD, [], "left_turn") == rows
    assert viewer.filter_samples(SHARD, [], "no-such-id") == []
    assert viewer.index_of(SHARD, first.scenario_id[0]) == 0
    with pytest.raises(KeyError, match="no sample with scenario id"):
        viewer.index_of(SHARD, "nope")
    assert viewer.samples("synthetic_regular_scenario.tfrecord.parquet") == []
    assert parse_sample_label(sample_label(rows[0])) == 0


def test_scene_without_a_model(sources: ViewerSources) -> None:
    viewer = WomdViewer(sources, None, note="no WOMD checkpoints given")
    view = viewer.render(WomdRequest(SHARD, 0))
    assert view.image_rgb.ndim == 3 and view.image_rgb.shape[2] == 3
    assert view.image_rgb.dtype == np.uint8 and view.image_rgb.std() > 0
    assert view.forecasts_m == {} and view.numbers == {}
    assert view.message == "no WOMD checkpoints given"
    swapped = viewer.render(WomdRequest(SHARD, 0, swapped=True))
    assert not np.array_equal(swapped.image_rgb, view.image_rgb)
    assert viewer.scene(WomdRequest(SHARD, 0, swapped=True)).batch.swapped[0]
    zoomed = viewer.render(WomdRequest(SHARD, 0, extent_m=10.0))
    assert not np.array_equal(zoomed.image_rgb, view.image_rgb)
    with pytest.raises(IndexError, match=r"sample index 3 out of range \(1 samples\)"):
        viewer.render(WomdRequest(SHARD, 3))
    with pytest.raises(PathRefused):
        viewer.render(WomdRequest("/etc/passwd", 0))


def test_forecasts_are_the_forecasters_and_coloured_by_its_cost(sources: ViewerSources) -> None:
    stub = StubForecaster()
    viewer = WomdViewer(sources, stub)
    request = WomdRequest(SHARD, 0, sigma=0.8, num_samples=16, seed=3)
    view = viewer.render(request)
    # known answer: the same seeded calls on the same batch
    batch = read_sample(sources.shard(SHARD), 0, RoleAssignment.STORED).to("cpu")
    ctx = stub.encode(batch)
    unbiased = stub.sample(ctx, batch, 16, None, torch.Generator().manual_seed(3))
    biased = stub.sample(ctx, batch, 16, 0.8, torch.Generator().manual_seed(4))
    np.testing.assert_allclose(view.forecasts_m["unbiased"], unbiased[0].numpy())
    np.testing.assert_allclose(view.forecasts_m["biased"], biased[0].numpy())
    np.testing.assert_allclose(view.costs["biased"], stub.cost(batch, biased)[0].numpy(),
                               rtol=1e-6)
    ref = stub.sample(ctx, batch, REFERENCE_SAMPLES, None, torch.Generator().manual_seed(12345))
    expected_ref = float(cvar(stub.cost(batch, ref)[0], 0.8))
    assert view.numbers[f"CVaR reference at sigma 0.8 ({REFERENCE_SAMPLES} unbiased)"] == \
        pytest.approx(expected_ref, rel=1e-6)
    assert view.numbers["mean cost, biased (16)"] == pytest.approx(
        float(view.costs["biased"].mean()))
    # the drawn lines are those forecasts, coloured on the shared cost scale
    scene = viewer.scene(request)
    drawn = np.stack(scene.handles["biased"].get_segments())
    np.testing.assert_allclose(drawn, view.forecasts_m["biased"], rtol=1e-6)
    colours = scene.handles["biased"].get_colors()
    expected_colours = cost_colours(view.costs["biased"], scene.vmax)
    np.testing.assert_allclose(colours[:, :3], expected_colours[:, :3])
    # the biased draw leans towards the ego: costlier than the unbiased one
    assert view.costs["biased"].mean() > view.costs["unbiased"].mean()


def test_sigma_move_reuses_the_context_and_changes_the_image(sources: ViewerSources) -> None:
    stub = StubForecaster()
    viewer = WomdViewer(sources, stub)
    images = [viewer.render(WomdRequest(SHARD, 0, sigma=s)).image_rgb for s in (0.0, 1.0, 1.0)]
    assert stub.encode_calls == 1  # one context per scene (docs/viewer.md, Responsiveness)
    assert not np.array_equal(images[0], images[1])
    assert np.array_equal(images[1], images[2])  # seeded: same request, same picture
    viewer.render(WomdRequest(SHARD, 0, swapped=True))
    assert stub.encode_calls == 2


def test_without_biaser_only_unbiased(sources: ViewerSources) -> None:
    view = WomdViewer(sources, StubForecaster(has_biaser=False)).render(WomdRequest(SHARD, 0))
    assert list(view.forecasts_m) == ["unbiased"]
    assert "No --biaser" in view.message


def test_callbacks_report_errors_on_the_page(sources: ViewerSources) -> None:
    callbacks = Callbacks(didactic=None, womd=WomdViewer(sources, StubForecaster()))  # type: ignore[arg-type]
    image, numbers, error = callbacks.womd_view("../../etc/passwd", "0: x", False, 0.5, 16,
                                                40, 0, 0)
    assert image is None and error.startswith("**Error:** refused '../../etc/passwd'")
    image, numbers, error = callbacks.womd_view(SHARD, "7: x", False, 0.5, 16, 40, 0, 0)
    assert image is None and "out of range (1 samples)" in error
    image, numbers, error = callbacks.womd_view(SHARD, "0: x", False, 0.5, 16, 40, 0, 0)
    assert error == "" and image is not None and "CVaR reference" in numbers
    update, note = callbacks.womd_samples(SHARD, ["PEDESTRIAN"], "")
    assert update["choices"] == [] and "No sample" in note
    update, note = callbacks.womd_samples("elsewhere.parquet", [], "")
    assert "refused" in note


def test_true_cvar_from_re_simulated_futures(sources: ViewerSources) -> None:
    from dataclasses import dataclass

    @dataclass
    class FutureSet:  # the fields of preprocess.shards.futures.FutureSet the viewer reads
        futures_xy_m: np.ndarray

    stub = StubForecaster()
    batch = read_sample(sources.shard(SHARD), 0)
    # K = 5 known futures in the batch frame, stored in world coordinates as the file does
    rng = np.random.default_rng(0)
    local = batch.agent_states[0, 0, 11:, :2][None] + rng.normal(0, 2.0, (5, 80, 2))
    world = batch.to_world(local[None].astype(np.float32))[0]
    key = (batch.scenario_id[0], int(batch.agent_track_ids[0, 0]))
    viewer = WomdViewer(sources, stub, futures={key: FutureSet(world)})
    view = viewer.render(WomdRequest(SHARD, 0, sigma=0.6))
    expected = cvar(stub.cost(batch.to("cpu"), torch.from_numpy(local.astype(np.float32))[None])[0],
                    0.6)
    assert view.numbers["true CVaR at sigma 0.6 (5 re-simulated futures)"] == pytest.approx(
        float(expected), rel=1e-4)
    swapped = viewer.render(WomdRequest(SHARD, 0, swapped=True))
    assert "No re-simulated futures" in swapped.message
    assert not any(k.startswith("true CVaR") for k in swapped.numbers)


def test_true_cvar_from_a_real_rap_synth_futures_file(tmp_path: Path) -> None:
    """`rap view --futures` on a file `rap synth generate --resample` wrote (no stand-in)."""
    from preprocess.pipeline import run_preprocess
    from synth.generate import SynthConfig, run_generate
    from viewer.app import load_futures

    k = 4
    run_generate(SynthConfig(scenes=2, seed=5, resample=k), tmp_path / "raw", show_progress=False)
    summary = run_preprocess([tmp_path / "raw"], tmp_path / "shards", show_progress=False)
    assert summary.exit_code == 0
    plain = ViewerSources.from_options(tmp_path / "shards")  # --futures needs a --cvae there
    sources = ViewerSources(plain.shards_dir, plain.shard_files, (),
                            tmp_path / "raw" / "futures.parquet")
    futures = load_futures(sources)
    assert futures is not None and len(futures) == 2
    shard = sources.shard_files[0].name
    batch = read_sample(sources.shard(shard), 0)
    known = futures[(batch.scenario_id[0], int(batch.agent_track_ids[0, 0]))]
    # The re-simulations share the recorded past, so each starts where the agent is.
    local = np.stack([
        np.stack([np.cos(-batch.frame_yaw_rad[0]), -np.sin(-batch.frame_yaw_rad[0])]),
        np.stack([np.sin(-batch.frame_yaw_rad[0]), np.cos(-batch.frame_yaw_rad[0])]),
    ]) @ (known.futures_xy_m - batch.frame_origin_xy_m[0]).reshape(-1, 2).T
    local = local.T.reshape(k, 80, 2)
    current = batch.agent_states[0, 0, 10, :2]
    assert np.linalg.norm(local[:, 0] - current, axis=-1).max() < 5.0
    stub = StubForecaster()
    view = WomdViewer(sources, stub, futures=futures).render(WomdRequest(shard, 0, sigma=0.5))
    expected = cvar(stub.cost(batch.to("cpu"), torch.from_numpy(local.astype(np.float32))[None])[0],
                    0.5)
    assert view.numbers[f"true CVaR at sigma 0.5 ({k} re-simulated futures)"] == pytest.approx(
        float(expected), rel=1e-4, abs=1e-6)
