"""Distributed training draws like one process: rank streams, one summary line, few lost samples.

N ranks under DistributedDataParallel are one process with an N times larger batch only if
each rank draws its own noise for its share of the global batch. The checks: every rank's
loop generator is its own (rank 0 keeps the seed, so one process is unchanged); two gloo
processes on the CPU draw, together, what one process drawing the global batch draws (same
distribution, halves uncorrelated, not copies); a resumed run continues every rank's own
stream; and the WOMD family under the CLI on the fixtures: different draws per rank, only rank
0 prints ``best epoch``, and an epoch of 2 ranks x 1 sample leaves out 1 sample of 21 (10
steps per rank), not 3 (9 steps), in both phases (CVAE, then the biased encoder).
"""

from __future__ import annotations

import json
import os
import socket
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp
from torch import Tensor, nn

from models.training.distributed import DistContext
from models.training.trainer import Trainer, TrainerConfig, rank_seed, seeded_setup

STEPS = 40
HALF = 8
SEED = 11


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _join_group(rank: int, port: int) -> DistContext:
    os.environ.update({"RANK": str(rank), "WORLD_SIZE": "2", "LOCAL_RANK": str(rank),
                       "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port)})
    torch.set_num_threads(1)
    from models.training.distributed import setup_distributed

    return setup_distributed("cpu")


def _spawn(worker: Callable[..., None], *args: Any) -> None:
    # fork: the children reuse the imported modules (spawn re-imports torch, far slower);
    # a first optimiser step and checkpoint in this process first, so that the children
    # inherit what torch initialises lazily then (seconds each, twice on two cores)
    with tempfile.TemporaryDirectory() as warm:
        _fit(Path(warm), 1, 1, DistContext())
    mp.start_processes(worker, args=(_free_port(), *args), nprocs=2, join=True,
                       start_method="fork")


class DrawTask:
    """A stub task whose every step draws ``n`` standard normals from the loop generator."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.weight = nn.Linear(1, 1)
        self.modules: dict[str, nn.Module] = {"w": self.weight}
        self.draws: list[Tensor] = []

    def make_optimizer(self) -> torch.optim.Optimizer:
        return torch.optim.SGD(self.weight.parameters(), lr=0.0)

    def batches(self, epoch: int, generator: torch.Generator) -> Iterator[int]:
        return iter(range(STEPS))

    def num_batches(self) -> int:
        return STEPS

    def train_step(self, batch: int, epoch: int, generator: torch.Generator
                   ) -> tuple[Tensor, dict[str, float]]:
        eps = torch.randn(self.n, generator=generator)
        self.draws.append(eps)
        return self.weight.weight.sum() * 0.0, {"eps": float(eps.mean())}

    def validate(self, epoch: int) -> dict[str, float]:
        return {"m": 0.0}


def _fit(out: Path, epochs: int, n: int, ctx: DistContext, resume: bool = False) -> DrawTask:
    generator = seeded_setup(SEED, rank=ctx.rank)
    task = DrawTask(n)
    config = TrainerConfig(out_dir=out, epochs=epochs, seed=SEED, selection_metric="val_m",
                           progress=False, write_outputs=ctx.is_main, dist=ctx)
    Trainer(config, task, {"name": "draws"}, generator, log=lambda m: None).fit(resume=resume)
    return task


def _draw_worker(rank: int, port: int, out: str) -> None:
    """Epoch 1, then a resumed run for epoch 2 (the checkpoints hold both ranks' streams)."""
    ctx = _join_group(rank, port)
    first = _fit(Path(out), 1, HALF, ctx)
    torch.distributed.barrier()  # rank 0 has written last.pt before rank 1 reads it
    resumed = _fit(Path(out), 2, HALF, ctx, resume=True)
    torch.save(torch.stack(first.draws + resumed.draws), Path(out, f"rank{rank}.pt"))
    torch.distributed.destroy_process_group()


def _uninterrupted(seed: int, n: int) -> Tensor:
    """(2 STEPS, n): the draws of one generator seeded with ``seed``, n per step, 2 epochs."""
    gen = torch.Generator().manual_seed(seed)
    return torch.stack([torch.randn(n, generator=gen) for _ in range(2 * STEPS)])


def _ks_statistic(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sample Kolmogorov-Smirnov statistic: the largest gap of the empirical CDFs."""
    grid = np.sort(np.concatenate([a, b]))
    cdf_a = np.searchsorted(np.sort(a), grid, side="right") / len(a)
    cdf_b = np.searchsorted(np.sort(b), grid, side="right") / len(b)
    return float(np.abs(cdf_a - cdf_b).max())


def test_each_rank_gets_its_own_loop_stream_and_rank_zero_keeps_the_seed() -> None:
    draws = [torch.randn(2000, generator=seeded_setup(SEED, rank=r)) for r in range(3)]
    # one process (rank 0) keeps exactly the stream it had before ranks were told apart
    assert torch.equal(draws[0], torch.randn(2000, generator=torch.Generator().manual_seed(SEED)))
    assert rank_seed(SEED, 0) == SEED
    for a in range(3):
        for b in range(a + 1, 3):
            assert not torch.equal(draws[a], draws[b])
            assert abs(float(torch.corrcoef(torch.stack([draws[a], draws[b]]))[0, 1])) < 0.1
    # the global RNG (parameter initialisation) is the same on every rank
    seeded_setup(SEED, rank=0)
    init0 = torch.rand(5)
    seeded_setup(SEED, rank=1)
    assert torch.equal(init0, torch.rand(5))
    assert rank_seed(SEED, 1) == rank_seed(SEED, 1) != rank_seed(SEED, 2)


def test_two_gloo_ranks_draw_like_one_process_and_resume_their_own_streams(
    tmp_path: Path,
) -> None:
    _spawn(_draw_worker, str(tmp_path))
    halves = [torch.load(tmp_path / f"rank{r}.pt") for r in range(2)]  # (2 STEPS, HALF)
    # two ranks' draws differ at every step (the same seed on both made them copies)
    assert all(not torch.equal(a, b) for a, b in zip(halves[0], halves[1], strict=True))
    # each rank drew its own stream, continued across the resume as if uninterrupted
    for rank in range(2):
        assert torch.equal(halves[rank], _uninterrupted(rank_seed(SEED, rank), HALF))

    one = _uninterrupted(SEED, 2 * HALF)  # one process drawing the whole global batch
    two = torch.cat(halves, dim=1)  # the global batch of the 2-rank run, rank by rank
    for global_batch in (one, two):
        first, second = global_batch[:, :HALF].flatten(), global_batch[:, HALF:].flatten()
        # halves of a global batch are independent (copies would give a correlation of 1)
        assert abs(float(torch.corrcoef(torch.stack([first, second]))[0, 1])) < 0.15
        # the per-step mean of the global batch has variance 1 / (2 HALF) (copies: 1 / HALF)
        var = float(global_batch.double().mean(dim=1).var()) * 2 * HALF
        assert 0.7 < var < 1.4
    # and the two runs' draws come from one distribution (KS at the 0.1 % level)
    n = one.numel()
    assert _ks_statistic(one.flatten().numpy(), two.flatten().numpy()) < 1.95 * (2 / n) ** 0.5


def _cli_worker(rank: int, port: int, shards: str, out: str) -> None:
    _join_group(rank, port)
    from typer.testing import CliRunner

    import models.algorithm1
    from models.womd.train_cvae import ElboLoss
    from rapcli.main import app

    probes: dict[str, list[list[float]]] = {"cvae": [], "biaser": []}

    def probe(phase: str, generator: torch.Generator | None) -> None:
        assert generator is not None
        copy = torch.Generator().set_state(generator.get_state())
        probes[phase].append(torch.randn(16, generator=copy).tolist())  # stream left untouched

    forward, step = ElboLoss.forward, models.algorithm1.algorithm1_step

    def elbo_spy(self: ElboLoss, batch: Any, generator: torch.Generator | None) -> Any:
        probe("cvae", generator)
        return forward(self, batch, generator)

    def step_spy(*args: Any) -> Any:
        probe("biaser", args[-1])
        return step(*args)

    ElboLoss.forward = elbo_spy  # type: ignore[method-assign]
    models.algorithm1.algorithm1_step = step_spy  # type: ignore[assignment]
    common = ["--preset", "womd-tiny", "--data", shards, "--val-data", shards, "--epochs", "1",
              "--no-progress"]
    cvae = CliRunner().invoke(app, ["train", "cvae", "--out", str(Path(out, "run")), *common])
    torch.distributed.barrier()
    biaser = CliRunner().invoke(app, ["train", "biaser", "--cvae", str(Path(out, "run")),
                                      "--out", str(Path(out, "biaser")), *common])
    Path(out, f"rank{rank}.json").write_text(json.dumps(
        {"exit": [cvae.exit_code, biaser.exit_code], "stdout": [cvae.stdout, biaser.stdout],
         "probes": probes}))
    torch.distributed.destroy_process_group()


@pytest.mark.slow
def test_womd_training_under_two_ranks_draws_per_rank_prints_once_and_loses_one_sample(
    womd_shards: Path, tmp_path: Path,
) -> None:
    _spawn(_cli_worker, str(womd_shards), str(tmp_path))
    ranks = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in range(2)]
    assert [r["exit"] for r in ranks] == [[0, 0], [0, 0]], [r["stdout"] for r in ranks]
    for k, (phase, folder) in enumerate([("cvae", "run"), ("biaser", "biaser")]):
        first, second = (r["probes"][phase] for r in ranks)
        # 21 samples dealt 11 | 10, one sample per rank per step (global batch 2): 10 steps
        assert len(first) == len(second) == 10, phase
        # each rank draws its own noise (and sigmas, latents) at every step
        assert all(a != b for a, b in zip(first, second, strict=True)), phase
        # rank 0 alone prints the summary, after it wrote the checkpoint it names
        assert "best epoch 1" in ranks[0]["stdout"][k]
        assert "best epoch" not in ranks[1]["stdout"][k]
        assert (tmp_path / folder / "best.pt").is_file()
        row = json.loads((tmp_path / folder / "metrics.jsonl").read_text().splitlines()[-1])
        assert row["step"] == 10 and row["skipped_samples"] == 1, phase
