"""Inference benchmark of a trained WOMD forecaster: latency per number of samples, peak memory.

The design goal (docs/design.md section 5): the scene context is encoded once per scene,
so drawing 16 samples should cost at most 1.5x drawing one. The benchmark times a whole
forecast call (encode the scene + draw S samples) at batch 1 for each S, prints the ratio to
the one-sample call of the same run, and measures the peak memory of a 20-sample call:
`torch.cuda.max_memory_allocated` on CUDA; on the CPU the peak of live tensor memory from the
torch profiler's memory events, with the rise of the resident set size (Linux VmHWM after
resetting it through /proc/self/clear_refs) and tracemalloc's peak of Python-level
allocations beside it.
"""

from __future__ import annotations

import resource
import statistics
import time
import tracemalloc
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch

from models.womd.forecast_api import Forecaster, make_generator
from preprocess.data.loader import SampleBatch


@dataclass
class InferenceBenchResult:
    """Latency and memory figures of one run (milliseconds, mebibytes)."""

    device: str
    sigma: float | None
    repeats: int
    sample_counts: list[int]
    latency_ms_median: dict[int, float]
    latency_ms_min: dict[int, float]
    ratio_to_one_sample: dict[int, float]
    goal_16_over_1: float = 1.5
    memory_samples: int = 20
    peak_memory_mib: float | None = None
    peak_memory_kind: str = ""
    python_peak_mib: float | None = None
    rss_peak_mib: float | None = None
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (int keys as strings)."""
        out = asdict(self)
        for key in ("latency_ms_median", "latency_ms_min", "ratio_to_one_sample"):
            out[key] = {str(k): v for k, v in out[key].items()}
        return out

    def lines(self) -> list[str]:
        """Human-readable summary lines."""
        out = [f"device {self.device}, batch 1, sigma {self.sigma}, {self.repeats} repeats "
               "(encode + sample, median):"]
        for s in self.sample_counts:
            out.append(f"  {s:4d} samples: {self.latency_ms_median[s]:8.2f} ms "
                       f"(min {self.latency_ms_min[s]:.2f}), "
                       f"{self.ratio_to_one_sample[s]:.2f}x one sample")
        if 16 in self.ratio_to_one_sample:
            ratio = self.ratio_to_one_sample[16]
            verdict = "met" if ratio <= self.goal_16_over_1 else "MISSED"
            out.append(f"  16 / 1 samples: {ratio:.2f}x (goal <= {self.goal_16_over_1}x: "
                       f"{verdict})")
        if self.peak_memory_mib is not None:
            out.append(f"  peak memory, {self.memory_samples} samples: "
                       f"{self.peak_memory_mib:.2f} MiB ({self.peak_memory_kind})")
        if self.python_peak_mib is not None:
            out.append(f"  Python-level peak (tracemalloc): {self.python_peak_mib:.2f} MiB")
        out += [f"  note: {n}" for n in self.notes]
        return out


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


@torch.no_grad()
def _forecast_once(forecaster: Forecaster, batch: Any, samples: int, sigma: float | None,
                   generator: torch.Generator) -> None:
    ctx = forecaster.encode(batch)
    forecaster.sample(ctx, batch, samples, sigma=sigma, generator=generator)


def _read_status_kib(name: str) -> int | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(name + ":"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _reset_rss_peak() -> bool:
    """Reset the kernel's resident-set high-water mark (Linux 4.0+); False when not possible."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return True


def _measure_memory(forecaster: Forecaster, batch: Any, samples: int, sigma: float | None,
                    generator: torch.Generator, result: InferenceBenchResult) -> None:
    device = forecaster.device
    if device.type == "cuda":
        _sync(device)
        torch.cuda.reset_peak_memory_stats(device)
        before = torch.cuda.memory_allocated(device)
        _forecast_once(forecaster, batch, samples, sigma, generator)
        _sync(device)
        peak = torch.cuda.max_memory_allocated(device)
        result.peak_memory_mib = (peak - before) / 2**20
        result.peak_memory_kind = (f"torch.cuda.max_memory_allocated above the "
                                   f"{before / 2**20:.1f} MiB held before the call")
        return
    result.peak_memory_mib = _cpu_tensor_peak_bytes(
        lambda: _forecast_once(forecaster, batch, samples, sigma, generator)) / 2**20
    result.peak_memory_kind = "peak of live CPU tensor memory during the call (torch profiler)"
    tracemalloc.start()
    reset = _reset_rss_peak()
    before_kib = _read_status_kib("VmRSS")
    _forecast_once(forecaster, batch, samples, sigma, generator)
    hwm_kib = _read_status_kib("VmHWM")
    _, py_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    result.python_peak_mib = py_peak / 2**20
    if reset and before_kib is not None and hwm_kib is not None:
        result.rss_peak_mib = (hwm_kib - before_kib) / 1024
        result.notes.append(f"peak RSS rose {result.rss_peak_mib:.1f} MiB above the "
                            f"{before_kib / 1024:.0f} MiB resident before the call (VmHWM; "
                            "memory the allocator kept from earlier calls is reused unseen)")
    else:
        maxrss_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        result.notes.append(f"process max RSS since start {maxrss_mib:.0f} MiB (VmHWM could "
                            "not be reset)")


def _cpu_tensor_peak_bytes(call: Callable[[], None]) -> int:
    """Peak of live CPU tensor bytes during ``call``, from the torch profiler's memory events.

    Allocations and frees are attributed to the operator that made them (its net change at
    its start) or, outside operators, recorded as "[memory]" events; their running sum in
    time order peaks at the call's high-water mark of tensor memory (at operator
    granularity: a temporary freed inside one operator is not seen).
    """
    # The legacy (non-Kineto) profiler: Kineto's first start took about 12 s on the 2-core
    # machine, the legacy one milliseconds, with the same memory events.
    with torch.autograd.profiler.profile(profile_memory=True, use_kineto=False) as prof:
        call()
    changes = []
    for event in prof.function_events:
        if event.name == "[memory]":
            changes.append((event.time_range.start, event.cpu_memory_usage))
        elif event.self_cpu_memory_usage:
            changes.append((event.time_range.start, event.self_cpu_memory_usage))
    live = peak = 0
    for _, delta in sorted(changes):
        live += delta
        peak = max(peak, live)
    return peak


def bench_forecast(
    forecaster: Forecaster,
    scene: SampleBatch,
    sample_counts: Sequence[int] = (1, 16, 256),
    repeats: int = 20,
    warmup: int = 3,
    memory_samples: int = 20,
    sigma: float | None = None,
    seed: int = 0,
) -> InferenceBenchResult:
    """Time forecast calls at batch 1 and measure the peak memory of one call.

    Args:
        forecaster: trained forecaster.
        scene: a batch of one sample.
        sample_counts: numbers of samples S to time; 1 must be among them (the baseline).
        repeats: timed calls per S (the median is reported).
        warmup: untimed calls per S before timing.
        memory_samples: S of the memory measurement.
        sigma: None for unbiased samples, else the biased encoder's risk level.
        seed: seed of the latent draws.
    """
    if 1 not in sample_counts:
        raise ValueError(f"sample_counts: must include 1 (the baseline), got {list(sample_counts)}")
    if repeats < 1 or warmup < 0:
        raise ValueError(f"repeats must be >= 1 and warmup >= 0, got {repeats}, {warmup}")
    if len(scene) != 1:
        raise ValueError(f"scene: the benchmark runs at batch 1, got {len(scene)} samples")
    device = forecaster.device
    batch = scene.to(device)
    generator = make_generator(device, seed)
    medians: dict[int, float] = {}
    minima: dict[int, float] = {}
    for s in sample_counts:
        for _ in range(warmup):
            _forecast_once(forecaster, batch, s, sigma, generator)
        _sync(device)
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            _forecast_once(forecaster, batch, s, sigma, generator)
            _sync(device)
            times.append((time.perf_counter() - start) * 1e3)
        medians[s] = statistics.median(times)
        minima[s] = min(times)
    result = InferenceBenchResult(
        device=str(device), sigma=sigma, repeats=repeats, sample_counts=list(sample_counts),
        latency_ms_median=medians, latency_ms_min=minima,
        ratio_to_one_sample={s: medians[s] / medians[1] for s in sample_counts},
        memory_samples=memory_samples,
    )
    _measure_memory(forecaster, batch, memory_samples, sigma, generator, result)
    return result


def untrained_forecaster(preset_name: str, device: str | None = None, seed: int = 0) -> Any:
    """Build a WomdForecaster with freshly initialised networks of a preset's sizes.

    Latency and memory depend on the architecture, not on the weight values, so a preset can
    be benchmarked before anything is trained (e.g. the paper-size `womd`).

    Args:
        preset_name: a womd preset name or JSON path.
        device: torch device, None for CUDA when available.
        seed: seed of the initial weights.
    """
    from models.womd.biased_encoder import WomdBiasedEncoder
    from models.womd.cvae import WomdCVAE
    from models.womd.predictor import WomdForecaster
    from models.womd.presets import load_preset

    preset = load_preset(preset_name)
    torch.manual_seed(seed)
    cvae = WomdCVAE(preset.model)
    biaser = WomdBiasedEncoder(preset.model, preset.biaser.condition_on_ego_plan)
    return WomdForecaster(cvae, preset, biaser, device)
