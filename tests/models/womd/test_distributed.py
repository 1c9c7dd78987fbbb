"""Two gloo processes on the CPU train exactly like one process on the same data.

The two ranks each take one half of every global batch under DistributedDataParallel; the one
process takes the same two halves (same noise) and averages their losses, which is what the
global-batch mean is. Losses and final parameters must agree. The same two processes then run
`train_womd_cvae` on the fixtures: rank 0 alone writes the run folder.
"""

from __future__ import annotations

import json
import os
import socket
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp

from models.womd.config import WomdModelConfig
from models.womd.cvae import WomdCVAE
from preprocess.data.loader import TorchSampleBatch, load_samples

STEPS = 3
HALF = 2
MODEL = WomdModelConfig(width=8, mlp_hidden=16, mlp_layers=1, cg_blocks=2, latent_dim=4,
                        max_agents=6, max_map_chunks=8)


def _half(batch: TorchSampleBatch, step: int, rank: int) -> TorchSampleBatch:
    import dataclasses

    start = (step * 2 + rank) * HALF % 16
    rows = slice(start, start + HALF)
    return dataclasses.replace(batch, **{
        f.name: (getattr(batch, f.name)[rows]) for f in dataclasses.fields(batch)})


def _run_steps(batch: TorchSampleBatch, ranks: list[int], ddp: bool) -> tuple[list[float], float]:
    """STEPS optimiser steps; returns the global loss per step and a parameter checksum."""
    from models.training.distributed import DistContext, all_reduce_sum
    from models.womd.train_cvae import ElboLoss, NoiseScale, wrap_ddp

    torch.manual_seed(0)
    cvae = WomdCVAE(MODEL)
    noise = NoiseScale(1.0)  # the learned-noise ELBO: its scale's gradient is all-reduced too
    ctx = DistContext(rank=ranks[0], world_size=2) if ddp else DistContext()
    loss_fn = wrap_ddp(ElboLoss(cvae, kl_weight=1.0, free_bits=0.0, noise=noise), ctx)
    opt = torch.optim.AdamW([*cvae.parameters(), *noise.parameters()], lr=1e-2)
    losses = []
    for step in range(STEPS):
        opt.zero_grad()
        parts = []
        for rank in ranks:
            gen = torch.Generator().manual_seed(100 * step + rank)
            loss, _ = loss_fn(_half(batch, step, rank), gen)
            parts.append(loss)
        total = torch.stack(parts).mean()
        total.backward()
        opt.step()
        value = total.detach()
        if ddp:
            value = all_reduce_sum(value, ctx) / 2
        losses.append(float(value))
    checksum = float(sum(p.detach().double().sum() for p in cvae.parameters()))
    checksum += float(noise.log_sigma.detach())
    return losses, checksum


def _worker(rank: int, port: int, shards: str, out: str) -> None:
    os.environ.update({"RANK": str(rank), "WORLD_SIZE": "2", "LOCAL_RANK": str(rank),
                       "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port)})
    torch.set_num_threads(1)
    from models.training.distributed import setup_distributed

    setup_distributed("cpu")
    batch = load_samples(shards).to_torch()
    losses, checksum = _run_steps(batch, [rank], ddp=True)
    Path(out, f"rank{rank}.json").write_text(json.dumps({"losses": losses,
                                                         "checksum": checksum}))
    import dataclasses

    from models.womd.presets import load_preset
    from models.womd.train_cvae import train_womd_cvae

    preset = load_preset("womd-tiny")
    preset = dataclasses.replace(preset, cvae=dataclasses.replace(preset.cvae, epochs=1))
    result = train_womd_cvae(preset, shards, shards, Path(out) / "run", progress=False)
    Path(out, f"rank{rank}.steps").write_text(str(result.history[-1]["step"]))
    torch.distributed.destroy_process_group()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.slow
def test_two_gloo_processes_match_one_process(womd_shards: Path, tmp_path: Path) -> None:
    # fork: the children reuse the imported modules (spawn re-imports torch, ~10x slower here)
    mp.start_processes(_worker, args=(_free_port(), str(womd_shards), str(tmp_path)), nprocs=2,
                       join=True, start_method="fork")
    torch.set_num_threads(1)
    single_losses, single_sum = _run_steps(load_samples(womd_shards).to_torch(), [0, 1], False)
    for rank in range(2):
        got = json.loads((tmp_path / f"rank{rank}.json").read_text())
        assert got["losses"] == pytest.approx(single_losses, rel=1e-5)
        assert got["checksum"] == pytest.approx(single_sum, rel=1e-5)
    assert single_losses[0] != single_losses[-1]  # the parameters did move
    # train_womd_cvae under DDP: both ranks took the same number of steps, the smaller
    # rank's share (21 samples dealt 11 | 10, one sample per rank per step: 10), and rank 0
    # wrote the folder
    assert {(tmp_path / f"rank{r}.steps").read_text() for r in range(2)} == {"10"}
    assert {p.name for p in (tmp_path / "run").iterdir()} >= {"last.pt", "best.pt",
                                                              "config.json", "metrics.jsonl"}
