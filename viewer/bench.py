"""Benchmark of the viewer: the time of a sigma-slider move beside one forecast call.

A slider move is what the server does between the browser's request and its reply: the
tab's callback (biased samples, their costs, the CEM plan for the didactic tab, the blitted
frame) plus the PNG encoding of the images. The baseline, measured in the same run on the
same scene, is one call of the forecaster for the same number of samples (the didactic
`CVAEPredictor.sample`, or the WOMD forecaster's `sample` on an encoded context). Both are
medians over the moves; the ratio says how many forecast calls a redraw costs.
"""

from __future__ import annotations

import io
import statistics
import time
from collections.abc import Callable
from typing import Any

from viewer.sources import DIDACTIC, ViewerSources


def _median_s(fn: Callable[[], Any], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _encode(image: Any) -> int:
    """Encode an image as the page does (Gradio saves it with PIL in `IMAGE_FORMAT`)."""
    from PIL import Image

    from viewer.render import IMAGE_FORMAT

    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format=IMAGE_FORMAT)
    return buffer.tell()


def bench_didactic(sources: ViewerSources, num_samples: int = 16, moves: int = 10,
                   start: str = "safer-fast") -> dict[str, Any]:
    """Median time of a sigma move of the didactic tab and of one forecast call.

    Raises:
        ValueError: no didactic --cvae/--biaser pair was given.
    """
    from viewer.didactic_tab import DidacticRequest, DidacticViewer, preset_starts

    pair = sources.pair(DIDACTIC)
    if pair is None or pair.biaser_dir is None:
        raise ValueError("--cvae/--biaser: the didactic benchmark needs a didactic pair")
    viewer = DidacticViewer(pair)
    x, y = preset_starts()[start]
    sigmas = [0.05 + 0.9 * i / max(moves - 1, 1) for i in range(moves)]
    viewer.render(DidacticRequest(x, y, sigma=0.95, num_samples=num_samples))  # per-start part
    it = iter(sigmas * 2)

    def move() -> None:
        view = viewer.render(DidacticRequest(x, y, sigma=next(it), num_samples=num_samples))
        _encode(view.scene_rgb)
        _encode(view.histogram_rgb)

    redraw = _median_s(move, moves)
    data = viewer.episodes(DidacticRequest(x, y, num_samples=num_samples))
    one = slice(0, 1)
    args = (data.agent_past[one], data.robot_past[one], data.robot_future[one])
    forecast = _median_s(lambda: viewer.predictor.sample(*args, num_samples, 0.95), moves * 5)
    return {"tab": "didactic", "samples": num_samples, "moves": moves,
            "redraw_s": redraw, "forecast_call_s": forecast, "ratio": redraw / forecast}


def bench_womd(sources: ViewerSources, forecaster: Any, num_samples: int = 16,
               moves: int = 10) -> dict[str, Any]:
    """Median time of a sigma move of the WOMD tab (first sample of the first non-empty shard)."""
    import torch

    from viewer.womd_tab import WomdRequest, WomdViewer

    viewer = WomdViewer(sources, forecaster)
    shard = next((s for s in sources.shard_names if viewer.samples(s)), None)
    if shard is None:
        raise ValueError(f"--shards {sources.shards_dir}: no shard holds a sample")
    viewer.render(WomdRequest(shard, 0, sigma=0.95, num_samples=num_samples))
    it = iter([0.05 + 0.9 * i / max(moves - 1, 1) for i in range(moves)] * 2)

    def move() -> None:
        _encode(viewer.render(WomdRequest(shard, 0, sigma=next(it),
                                       num_samples=num_samples)).image_rgb)

    redraw = _median_s(move, moves)
    scene = viewer.scene(WomdRequest(shard, 0))
    g = torch.Generator().manual_seed(0)
    forecast = _median_s(lambda: forecaster.sample(scene.context, scene.torch_batch,
                                                   num_samples, 0.95, g), moves * 5)
    return {"tab": "womd", "samples": num_samples, "moves": moves, "shard": shard,
            "redraw_s": redraw, "forecast_call_s": forecast, "ratio": redraw / forecast}


def format_result(result: dict[str, Any]) -> str:
    """One line: the redraw time, the forecast call time and their ratio."""
    return (f"{result['tab']}: sigma move redraw {1e3 * result['redraw_s']:.1f} ms "
            f"(median of {result['moves']}, {result['samples']} samples, image encoding "
            f"included) | one forecast call {1e3 * result['forecast_call_s']:.2f} ms | "
            f"ratio {result['ratio']:.0f}x")
