"""Seeded didactic datasets: generated once (vectorised), stored, and reused.

A sample is one episode of the training distribution: a pedestrian from `sim.pedestrian` with
a random start and heading, and a random robot trajectory from `sim.robot`, both split into
5 past and 45 future steps in the world frame (robot at x = 0 at t = 0). Splits have the
paper's sizes and fixed seeds. A cached file is keyed by the config hash, the seed and the size,
written atomically (``rapio.atomic``) and checked against its config on load.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from enum import Enum
from pathlib import Path
from typing import Final

import torch
from torch import Tensor

from rapio.atomic import atomic_path
from sim.config import SimConfig
from sim.pedestrian import sample_pedestrians, sample_starts
from sim.robot import sample_robot_trajectories

DEFAULT_CACHE_DIR: Final[Path] = Path("runs/didactic/data")
FORMAT_VERSION: Final[int] = 1


class Split(str, Enum):
    """Dataset split."""

    TRAIN = "train"
    VAL = "val"
    TEST = "test"


SPLIT_SIZES: Final[dict[Split, int]] = {Split.TRAIN: 100_000, Split.VAL: 10_000, Split.TEST: 30_000}
SPLIT_SEEDS: Final[dict[Split, int]] = {Split.TRAIN: 2022_0, Split.VAL: 2022_1, Split.TEST: 2022_2}


@dataclass
class DidacticData:
    """A batch of didactic episodes, float32 positions in metres (world frame).

    Attributes:
        agent_past: (N, P, 2) observed pedestrian positions (P = 5, the last is "now").
        agent_future: (N, T, 2) observed pedestrian future positions (T = 45).
        robot_past: (N, P, 2) robot positions.
        robot_future: (N, T, 2) robot future positions.
        agent_is_fast_type: (N,) bool, the pedestrian favours the fast speed.
        agent_is_fast: (N, P + T) bool, pace of each step (see sim.pedestrian).
        agent_heading: (N,) float32 walking direction in rad.
        agent_start: (N, 2) float32 noise-free start position.
        agent_clean_now: (N, 2) float32 noise-free position at the last past step (oracles).
    """

    agent_past: Tensor
    agent_future: Tensor
    robot_past: Tensor
    robot_future: Tensor
    agent_is_fast_type: Tensor
    agent_is_fast: Tensor
    agent_heading: Tensor
    agent_start: Tensor
    agent_clean_now: Tensor

    def __post_init__(self) -> None:
        n = self.agent_past.shape[0]
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, Tensor) or value.shape[0] != n:
                shape = tuple(value.shape) if isinstance(value, Tensor) else type(value)
                raise ValueError(f"DidacticData.{f.name}: expected {n} rows, got {shape}")

    def __len__(self) -> int:
        return int(self.agent_past.shape[0])

    def subset(self, idx: Tensor | slice | list[int]) -> DidacticData:
        """Rows selected by an index tensor, a list or a slice."""
        index = torch.as_tensor(idx) if isinstance(idx, list) else idx
        return DidacticData(**{f.name: getattr(self, f.name)[index] for f in fields(self)})

    def to_dict(self) -> dict[str, Tensor]:
        """Field name -> tensor."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def generate(n: int, seed: int, config: SimConfig | None = None) -> DidacticData:
    """Generate n training-distribution episodes (vectorised: 100k in about a second).

    Args:
        n: number of episodes.
        seed: seed of the torch generator; the same (n, seed, config) gives the same data.
        config: simulator parameters (defaults when None).

    Returns:
        The episodes.
    """
    cfg = config if config is not None else SimConfig()
    if n < 0:
        raise ValueError(f"n: must be >= 0, got {n}")
    gen = torch.Generator().manual_seed(seed)
    start, heading = sample_starts(n, cfg, gen)
    peds = sample_pedestrians(start, heading, cfg, gen)
    robot = sample_robot_trajectories(n, cfg, gen)
    p = cfg.num_past
    return DidacticData(
        agent_past=peds.positions_m[:, :p].contiguous(),
        agent_future=peds.positions_m[:, p:].contiguous(),
        robot_past=robot[:, :p].contiguous(),
        robot_future=robot[:, p:].contiguous(),
        agent_is_fast_type=peds.is_fast_type,
        agent_is_fast=peds.is_fast,
        agent_heading=peds.heading_rad,
        agent_start=start.to(torch.float32),
        agent_clean_now=peds.clean_positions_m[:, p - 1].contiguous(),
    )


def cache_path(cache_dir: Path, split: Split, config: SimConfig, seed: int, size: int) -> Path:
    """File that stores a split (name carries the config hash, the seed and the size)."""
    name = f"didactic-{Split(split).value}-{config.config_hash()}-seed{seed}-n{size}.pt"
    return Path(cache_dir) / name


def save(data: DidacticData, path: Path, config: SimConfig, seed: int) -> None:
    """Write a dataset atomically (``rapio.atomic.atomic_path``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format_version": FORMAT_VERSION,
        "config": config.to_dict(),
        "seed": seed,
        "tensors": data.to_dict(),
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load(path: Path, config: SimConfig | None = None) -> DidacticData:
    """Read a dataset written by `save`, checking format and (if given) the config.

    Raises:
        ValueError: naming the file, if it is unreadable, of another format or config.
    """
    try:
        payload = torch.load(path, weights_only=True)
    except Exception as exc:  # corrupt or truncated file: say which one
        raise ValueError(
            f"{path}: cannot read didactic dataset ({exc}); delete it to regenerate"
        ) from exc
    if not isinstance(payload, dict) or payload.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path}: not a didactic dataset of format version {FORMAT_VERSION}")
    if config is not None and payload["config"] != config.to_dict():
        raise ValueError(f"{path}: stored config differs from the requested one")
    try:
        return DidacticData(**payload["tensors"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: malformed tensors ({exc})") from exc


def load_or_generate(
    split: Split,
    config: SimConfig | None = None,
    cache_dir: Path = DEFAULT_CACHE_DIR,
    size: int | None = None,
) -> DidacticData:
    """Read a split from the cache, or generate it with its fixed seed and store it.

    Args:
        split: which split (fixes the seed and the default size).
        config: simulator parameters (defaults when None).
        cache_dir: folder of the cached files.
        size: number of episodes (default: the paper's size of the split).

    Returns:
        The episodes.
    """
    cfg = config if config is not None else SimConfig()
    split = Split(split)
    n = SPLIT_SIZES[split] if size is None else size
    seed = SPLIT_SEEDS[split]
    path = cache_path(Path(cache_dir), split, cfg, seed, n)
    if path.exists():
        return load(path, cfg)
    data = generate(n, seed, cfg)
    save(data, path, cfg, seed)
    return data


def generate_splits(
    splits: list[Split],
    config: SimConfig | None = None,
    cache_dir: Path = DEFAULT_CACHE_DIR,
    size: int | None = None,
) -> dict[Split, Path]:
    """Make sure the given splits are cached; return their files.

    Args:
        splits: which splits.
        config: simulator parameters (defaults when None).
        cache_dir: folder of the cached files.
        size: number of episodes per split (default: each split's paper size).

    Returns:
        Split -> cached file.
    """
    cfg = config if config is not None else SimConfig()
    out: dict[Split, Path] = {}
    for split in splits:
        split = Split(split)
        n = SPLIT_SIZES[split] if size is None else size
        load_or_generate(split, cfg, cache_dir, n)
        out[split] = cache_path(Path(cache_dir), split, cfg, SPLIT_SEEDS[split], n)
    return out
