"""Training throughput of the WOMD family, and what encoding the context once buys.

`rap bench train --preset womd-small --data SHARDS` (also callable as :func:`bench_training`):
- CVAE step (ELBO forward, backward, AdamW) in samples/s;
- K1 cache (K1 unbiased samples per scene, decoded and costed once before the biaser phase);
- biaser step (Algorithm 1: one scene encoding, K2 biased samples, backward, AdamW) against the
  same step in the reference design, which runs the scene encoder again for every latent
  sample; printed as a ratio measured in the same run, on the same batch;
- the shard stream alone (read, shuffle buffer, role swap), samples/s.
The batch is the first ``batch_size`` samples of the data (repeated when the data is smaller),
so the figures measure compute, not the data's size.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from models.algorithm1 import algorithm1_step, unbiased_sorted_costs
from models.training.distributed import pick_device
from models.training.trainer import seeded_setup
from models.womd.adapter import WomdAdapter, WomdContext
from models.womd.biased_encoder import WomdBiasedEncoder
from models.womd.config import WomdPreset
from models.womd.cvae import WomdCVAE, format_part_sizes
from models.womd.scene_cost import womd_cost_config
from models.womd.train_biaser import algorithm1_config
from models.womd.train_cvae import DataArg, autocast_context
from preprocess.data.loader import RoleAssignment, SampleBatch, concat_batches, load_samples
from preprocess.data.stream import IndexedBatch, ShardStream, stream_batches


class ReEncodingAdapter(WomdAdapter):
    """The reference design: every latent sample runs the scene encoder again."""

    def encode_context(self, batch: IndexedBatch) -> WomdContext:
        """Encode (once, for the prior and the biased encoder) and remember the batch."""
        self._batch = batch
        return super().encode_context(batch)

    def decode(self, ctx: WomdContext, z: torch.Tensor) -> torch.Tensor:
        """Decode each of the S samples after its own scene-encoder pass."""
        outs = []
        for s in range(z.shape[1]):
            fresh = super().encode_context(self._batch)
            outs.append(super().decode(fresh, z[:, s:s + 1]))
        return torch.cat(outs, dim=1)


def bench_batch(data: DataArg, batch_size: int) -> SampleBatch:
    """Take the first ``batch_size`` samples of the data, repeated if it holds fewer."""
    samples = load_samples(data, roles=RoleAssignment.STORED)
    reps = -(-batch_size // len(samples))
    batch = concat_batches([samples] * reps)
    rows = slice(0, batch_size)
    return dataclasses.replace(batch, **{
        f.name: getattr(batch, f.name)[rows] for f in dataclasses.fields(batch)})


def _time(fn: Callable[[], Any], repeats: int, warmup: int, device: torch.device) -> float:
    """Median seconds of ``fn`` over ``repeats`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        start = time.perf_counter()
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        times.append(time.perf_counter() - start)
    return sorted(times)[len(times) // 2]


def bench_training(preset: WomdPreset, data: DataArg, repeats: int = 5, warmup: int = 1,
                   device: str | torch.device | None = None,
                   batch_size: int | None = None) -> dict[str, Any]:
    """Measure the training stages (see the module docstring).

    Args:
        preset: the WOMD preset (sizes, K1, K2, batch size).
        data: shard folder(s).
        repeats: timed repetitions per stage (the median is reported).
        warmup: untimed repetitions first.
        device: default CUDA if available, else the CPU.
        batch_size: default the preset's CVAE batch size.

    Returns:
        A JSON-ready dict of the figures (samples/s per stage, ms per step, the ratio).
    """
    dev = pick_device(device)
    n = batch_size or preset.cvae.batch_size
    generator = seeded_setup(0, preset.torch_threads)
    batch = bench_batch(data, n).to(dev)
    indexed = IndexedBatch(batch, torch.arange(n, device=dev))
    cvae = WomdCVAE(preset.model).to(dev)
    opt = torch.optim.AdamW(cvae.parameters(), lr=1e-4)

    def cvae_step() -> None:
        with autocast_context(dev):
            loss, _ = cvae.elbo_loss(batch, 1.0, 0.01, generator)
        opt.zero_grad()
        loss.backward()
        opt.step()

    cvae_s = _time(cvae_step, repeats, warmup, dev)
    cvae.eval().requires_grad_(False)
    cost = womd_cost_config(preset.cost)
    biaser = WomdBiasedEncoder(preset.model).to(dev)
    bopt = torch.optim.AdamW(biaser.parameters(), lr=1e-4)
    alg = algorithm1_config(preset.biaser)
    ours = WomdAdapter(cvae, biaser, cost, dev)
    reference = ReEncodingAdapter(cvae, biaser, cost, dev)

    def cache() -> torch.Tensor:
        return unbiased_sorted_costs(ours, [indexed], n, alg.k1, generator, progress=False)

    cache_s = _time(cache, repeats, warmup, dev)
    k1_costs = cache()

    def step(adapter: WomdAdapter) -> Callable[[], None]:
        def run() -> None:
            out = algorithm1_step(adapter, indexed, k1_costs, alg, 1, generator)
            bopt.zero_grad()
            out.loss.backward()
            bopt.step()
        return run

    biaser_s = _time(step(ours), repeats, warmup, dev)
    reference_s = _time(step(reference), repeats, warmup, dev)
    stream = ShardStream(data, min(n, 8), preset.data.shuffle_buffer, RoleAssignment.RANDOM)
    start = time.perf_counter()
    streamed = sum(int(b.sample_index.shape[0]) for b in stream_batches(stream, 1))
    stream_s = time.perf_counter() - start
    return {
        "preset": preset.name, "device": str(dev), "batch_size": n, "k1": alg.k1, "k2": alg.k2,
        "torch_threads": torch.get_num_threads(),
        "cvae_step_ms": 1e3 * cvae_s, "cvae_samples_per_s": n / cvae_s,
        "k1_cache_ms": 1e3 * cache_s, "k1_cache_samples_per_s": n / cache_s,
        "biaser_step_ms": 1e3 * biaser_s, "biaser_samples_per_s": n / biaser_s,
        "reference_biaser_step_ms": 1e3 * reference_s,
        "reference_biaser_samples_per_s": n / reference_s,
        "reference_over_ours": reference_s / biaser_s,
        "stream_samples_per_s": streamed / stream_s if stream_s > 0 else float("nan"),
        "parameters": {**cvae.part_sizes(),
                       "biased_encoder": sum(p.numel() for p in biaser.parameters())},
    }


def format_bench(result: dict[str, Any]) -> str:
    """Human-readable lines of :func:`bench_training`'s figures."""
    r = result
    return "\n".join([
        f"preset {r['preset']} on {r['device']} ({r['torch_threads']} threads), batch "
        f"{r['batch_size']}, K1 {r['k1']}, K2 {r['k2']}",
        f"CVAE step:        {r['cvae_step_ms']:9.1f} ms  {r['cvae_samples_per_s']:9.1f} samples/s",
        f"K1 cache:         {r['k1_cache_ms']:9.1f} ms  {r['k1_cache_samples_per_s']:9.1f} "
        "samples/s",
        f"biaser step:      {r['biaser_step_ms']:9.1f} ms  {r['biaser_samples_per_s']:9.1f} "
        "samples/s (context encoded once per scene)",
        f"reference design: {r['reference_biaser_step_ms']:9.1f} ms  "
        f"{r['reference_biaser_samples_per_s']:9.1f} samples/s (encoder re-run per sample)",
        f"ratio reference / ours: {r['reference_over_ours']:.2f}x",
        f"shard stream:     {r['stream_samples_per_s']:9.1f} samples/s (read, shuffle, roles)",
        format_part_sizes(r["parameters"]),
    ])


def write_bench(result: dict[str, Any], out: Path) -> None:
    """Write the figures as JSON (atomically)."""
    from rapio.atomic import atomic_write_json

    atomic_write_json(out, result)
