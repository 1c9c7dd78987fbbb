"""Process-group setup for `torchrun` and the few collectives the training tasks need.

`torchrun --nproc-per-node N -m rapcli train ...` starts N processes with RANK, WORLD_SIZE,
LOCAL_RANK and MASTER_ADDR/PORT set; :func:`setup_distributed` joins the group (NCCL on CUDA,
gloo on the CPU) and picks the device: ``cuda:LOCAL_RANK`` when CUDA is available, else the
CPU. Without those variables everything runs in one process and the collectives are no-ops.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class DistContext:
    """Where this process stands.

    Attributes:
        rank: global rank.
        world_size: processes in the group (1 without torchrun).
        local_rank: rank on this machine (picks the GPU).
        device: the device this process trains on.
    """

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")

    @property
    def is_main(self) -> bool:
        """True on the process that writes checkpoints, logs and progress bars."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        """True when more than one process takes part."""
        return self.world_size > 1


def pick_device(requested: str | torch.device | None = None, local_rank: int = 0) -> torch.device:
    """Pick ``requested`` if given, else ``cuda:local_rank`` when CUDA is available, else the CPU.

    Raises:
        ValueError: a CUDA device is requested but CUDA is not available.
    """
    if requested is not None:
        device = torch.device(requested)
        if device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError(f"device {requested!r}: CUDA is not available on this machine")
        return device
    if torch.cuda.is_available():
        return torch.device("cuda", local_rank)
    return torch.device("cpu")


def setup_distributed(device: str | torch.device | None = None) -> DistContext:
    """Join the torchrun process group if the environment says so; pick the device.

    Safe to call twice (an existing group is reused).
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistContext(device=pick_device(device))
    rank = int(os.environ["RANK"])
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    chosen = pick_device(device, local_rank)
    if chosen.type == "cuda":
        torch.cuda.set_device(chosen)
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if chosen.type == "cuda" else "gloo")
    return DistContext(rank, world, local_rank, chosen)


def all_reduce_sum(values: torch.Tensor, ctx: DistContext) -> torch.Tensor:
    """Sum a tensor over all ranks (identity in one process). Returns a new tensor."""
    out = values.detach().clone()
    if ctx.distributed:
        on = out.to(ctx.device) if ctx.device.type == "cuda" else out
        dist.all_reduce(on, op=dist.ReduceOp.SUM)
        out = on.to(values.device)
    return out


def all_ranks_finite(value: torch.Tensor, ctx: DistContext) -> bool:
    """Tell whether ``value`` is finite on every rank (all ranks stop together, none hangs)."""
    flag = torch.tensor([0.0 if bool(torch.isfinite(value.detach()).all()) else 1.0])
    return float(all_reduce_sum(flag, ctx)) == 0.0


def barrier(ctx: DistContext) -> None:
    """Wait for every rank (no-op in one process)."""
    if ctx.distributed:
        dist.barrier()


def all_gather_tensor(value: torch.Tensor, ctx: DistContext) -> list[torch.Tensor]:
    """Every rank's copy of ``value`` (same shape and dtype on all ranks), in rank order.

    On the CPU in one process: ``[value]``. The results are on ``value``'s device.
    """
    if not ctx.distributed:
        return [value.detach().clone()]
    on = value.detach().to(ctx.device) if ctx.device.type == "cuda" else value.detach()
    parts = [torch.empty_like(on) for _ in range(ctx.world_size)]
    dist.all_gather(parts, on.contiguous())
    return [p.to(value.device) for p in parts]
