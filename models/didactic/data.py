"""The didactic data as the models see it, and loading it from ``sim.dataset``."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol

import torch
from torch import Tensor

from models.didactic.config import DataConfig


class TrajectoryData(Protocol):
    """Scenes of the didactic simulator (``sim.dataset.DidacticData`` satisfies this).

    Attributes:
        agent_past: (N, 5, 2) pedestrian past, metres.
        agent_future: (N, 45, 2) pedestrian future.
        robot_past: (N, 5, 2) robot past.
        robot_future: (N, 45, 2) robot future.
    """

    agent_past: Tensor
    agent_future: Tensor
    robot_past: Tensor
    robot_future: Tensor

    def __len__(self) -> int:
        """Return the number of scenes."""
        ...


@dataclass
class TensorData:
    """A plain in-memory :class:`TrajectoryData` (tests, subsets, random stand-ins)."""

    agent_past: Tensor
    agent_future: Tensor
    robot_past: Tensor
    robot_future: Tensor

    def __len__(self) -> int:
        """Return the number of scenes."""
        return int(self.agent_past.shape[0])


def take(data: TrajectoryData, index: Tensor | slice) -> TensorData:
    """Rows ``index`` of ``data`` as a :class:`TensorData`."""
    return TensorData(data.agent_past[index], data.agent_future[index],
                      data.robot_past[index], data.robot_future[index])


def head(data: TrajectoryData, size: int | None) -> TrajectoryData:
    """Return the first ``size`` scenes (all when None or larger than the data)."""
    if size is None or size >= len(data):
        return data
    return take(data, slice(0, size))


def shuffled_batches(
    n: int, batch_size: int, generator: torch.Generator
) -> Iterator[Tensor]:
    """Index tensors of a seeded random permutation of ``range(n)`` in batches."""
    perm = torch.randperm(n, generator=generator)
    for start in range(0, n, batch_size):
        yield perm[start : start + batch_size]


def load_splits(config: DataConfig) -> tuple[TrajectoryData, TrajectoryData]:
    """Training and validation splits from the cached simulator data (generated once).

    ``sim.dataset.load_or_generate`` generates a split once with its fixed seed and caches it;
    a smaller ``train_size``/``val_size`` is its own cached file of that size (same seed).
    """
    from pathlib import Path

    from sim.config import SimConfig
    from sim.dataset import Split, load_or_generate

    sim_config = SimConfig()
    cache = Path(config.cache_dir)
    train = load_or_generate(Split.TRAIN, sim_config, cache, size=config.train_size)
    val = load_or_generate(Split.VAL, sim_config, cache, size=config.val_size)
    return train, val


def load_split(config: DataConfig, split: str, size: int | None) -> TrajectoryData:
    """Return the first ``size`` scenes (None: all) of a simulator split (cached once).

    Args:
        config: gives the cache folder.
        split: "train", "val" or "test" (``sim.dataset.Split``; each has its own seed).
        size: scenes wanted; a smaller size is its own cached file of the same seed.
    """
    from pathlib import Path

    from sim.config import SimConfig
    from sim.dataset import Split, load_or_generate

    return load_or_generate(Split(split), SimConfig(), Path(config.cache_dir), size=size)
