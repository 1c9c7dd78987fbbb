"""The inference benchmark's memory probe and result on known cases (no timed assertions)."""

from __future__ import annotations

import pytest
import torch

from models.womd.bench_inference import _cpu_tensor_peak_bytes, bench_forecast
from tests.models.womd_eval.stub import StubForecaster, make_batch


def test_cpu_tensor_peak_known_answer() -> None:
    def call() -> None:
        a = torch.ones(1_000_000)  # 4 MB
        b = a * 2.0  # 4 MB more: 8 MB live
        del a
        c = b + 1.0  # back to 8 MB after a's free
        del b, c

    peak = _cpu_tensor_peak_bytes(call)
    assert peak == pytest.approx(8_000_000, rel=0.01)


def test_bench_result_shape() -> None:
    result = bench_forecast(StubForecaster(), make_batch(1), sample_counts=(1, 16), repeats=2,
                            warmup=0)
    assert result.ratio_to_one_sample[1] == 1.0 and set(result.latency_ms_median) == {1, 16}
    assert result.peak_memory_mib is not None and result.peak_memory_mib >= 0.0
    assert any("16 / 1 samples" in line for line in result.lines())
    with pytest.raises(ValueError, match="must include 1"):
        bench_forecast(StubForecaster(), make_batch(1), sample_counts=(16,))
