"""Streaming training batches over sample shards, split by rank and DataLoader worker.

The data is cut into *units* (one Parquet row group, or a row range of one when there are
fewer row groups than readers). Every epoch the units are permuted with ``(seed, epoch)`` and
dealt to the ``world_size x max(num_workers, 1)`` readers, each unit to the reader holding the
fewest rows so far, so the split is balanced and every rank computes the same split from the
footers alone. A reader streams its units through a shuffle buffer of ``shuffle_buffer``
samples (each buffered sample is a copy, so memory is bounded by the buffer plus one row group
whatever the dataset size), assigns roles (seeded, per reader and epoch) and yields batches of
``batch_size``. The same seed and epoch give the same batches, run after run. Each batch
carries the global index of its samples (position in the sorted shards), the key of per-sample
caches such as Algorithm 1's K1 costs; with ``fixed_roles`` a RANDOM role assignment is drawn
once per sample (seed and index) instead of per epoch, so such a cache stays valid.

Every rank must take the same number of optimiser steps under DistributedDataParallel:
:meth:`ShardStream.steps_per_epoch` is the smallest number of full batches any rank's readers
hold, and :func:`stream_batches` stops there.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import torch.utils.data

from preprocess.data.loader import (
    RoleAssignment,
    SampleBatch,
    TorchSampleBatch,
    _swap_rows,  # the loader's one re-centring routine, reused for per-sample swaps
    assign_roles,
    batch_from_table,
    concat_batches,
    shard_paths,
)
from preprocess.shards.reader import open_shard, read_row_group
from preprocess.shards.schema import check_schema_version, read_shard_metadata


class DataSourceError(ValueError):
    """A data folder or file that cannot be streamed (missing, empty, mixed configs)."""


@dataclass
class IndexedBatch:
    """A batch and the global index of each of its samples.

    Attributes:
        batch: the samples (torch tensors).
        sample_index: (B,) int64 position of each sample in the sorted shards of the data.
    """

    batch: TorchSampleBatch
    sample_index: Any

    def to(self, device: Any) -> IndexedBatch:
        """Move the tensors to ``device``."""
        return IndexedBatch(self.batch.to(device), self.sample_index.to(device))


@dataclass(frozen=True)
class StreamUnit:
    """Rows ``[start, stop)`` of one row group of one shard (row ``start``: ``first_index``)."""

    path: Path
    row_group: int
    start: int
    stop: int
    first_index: int = 0

    @property
    def num_rows(self) -> int:
        """Rows in the unit."""
        return self.stop - self.start


def list_units(source: str | Path | Sequence[str | Path], min_units: int = 1) -> list[StreamUnit]:
    """Units of the shards of ``source``, checked (schema version, one preprocessing config).

    Args:
        source: a shard folder, a shard file, or a list of them.
        min_units: row groups are cut into row ranges until there are at least this many
            units (so every reader gets data even from a single small shard).

    Raises:
        DataSourceError: a missing path, a folder without shards, shards of different
            preprocessing configs, or no rows at all (each message names the path).
        SchemaVersionError: a shard of another schema version (names the file).
    """
    items = [source] if isinstance(source, (str, Path)) else list(source)
    for item in items:
        if not Path(item).exists():
            raise DataSourceError(f"{item}: data folder or shard not found")
    paths = shard_paths(items)
    if not paths:
        raise DataSourceError(f"{source}: no *.parquet shards found")
    units: list[StreamUnit] = []
    hashes: dict[str, str] = {}
    offset = 0
    for path in paths:
        meta = read_shard_metadata(path)
        check_schema_version(meta)
        hashes[str(path)] = meta.config_hash
        parquet = pq.ParquetFile(path).metadata
        for group in range(parquet.num_row_groups):
            rows = parquet.row_group(group).num_rows
            if rows:
                units.append(StreamUnit(path, group, 0, rows, offset))
            offset += rows
    if len(set(hashes.values())) > 1:
        raise DataSourceError(f"{source}: shards made with different preprocessing configs "
                              f"cannot be batched together: {hashes}")
    if not units:
        raise DataSourceError(f"{source}: the shards hold no samples")
    while len(units) < min_units and any(u.num_rows > 1 for u in units):
        units = [piece for u in units for piece in _halves(u)]
    return units


def _halves(unit: StreamUnit) -> list[StreamUnit]:
    if unit.num_rows < 2:
        return [unit]
    half = unit.num_rows // 2
    mid = unit.start + half
    return [StreamUnit(unit.path, unit.row_group, unit.start, mid, unit.first_index),
            StreamUnit(unit.path, unit.row_group, mid, unit.stop, unit.first_index + half)]


def deal_units(units: Sequence[StreamUnit], readers: int, seed: int, epoch: int,
               shuffle: bool) -> list[list[StreamUnit]]:
    """Deal units to readers: seeded permutation per epoch, each to the least-loaded reader.

    Returns:
        ``readers`` lists of units (their concatenation is a permutation of ``units``).
    """
    order = (np.random.default_rng([seed, epoch]).permutation(len(units)) if shuffle
             else np.arange(len(units)))
    parts: list[list[StreamUnit]] = [[] for _ in range(readers)]
    loads = [0] * readers
    for i in order:
        target = int(np.argmin(loads))
        parts[target].append(units[int(i)])
        loads[target] += units[int(i)].num_rows
    return parts


def take_rows(batch: SampleBatch, rows: np.ndarray) -> SampleBatch:
    """Copy the given rows of a batch."""
    out: dict[str, Any] = {}
    for f in fields(SampleBatch):
        value = getattr(batch, f.name)
        out[f.name] = [value[int(i)] for i in rows] if isinstance(value, list) else value[rows]
    return SampleBatch(**out)


class ShardStream(torch.utils.data.IterableDataset):
    """Seeded, split, shuffled batches from shards (a torch IterableDataset).

    Attributes:
        units: every unit of the data.
        batch_size: samples per batch of this rank.
    """

    def __init__(
        self,
        source: str | Path | Sequence[str | Path],
        batch_size: int,
        shuffle_buffer: int = 512,
        roles: RoleAssignment = RoleAssignment.STORED,
        seed: int = 0,
        rank: int = 0,
        world_size: int = 1,
        num_workers: int = 0,
        shuffle: bool = True,
        drop_last: bool = True,
        fixed_roles: bool = False,
    ) -> None:
        if batch_size < 1 or shuffle_buffer < 1:
            raise ValueError(f"batch_size and shuffle_buffer must be >= 1, got {batch_size!r} "
                             f"and {shuffle_buffer!r}")
        if not 0 <= rank < world_size:
            raise ValueError(f"rank must lie in [0, world_size={world_size}), got {rank!r}")
        self.source = source
        self.batch_size = batch_size
        self.shuffle_buffer = shuffle_buffer
        self.roles = RoleAssignment(roles)
        self.seed = seed
        self.rank = rank
        self.world_size = world_size
        self.num_workers = num_workers
        self.shuffle = shuffle
        self.drop_last = drop_last
        self.fixed_roles = fixed_roles
        self.epoch = 0
        self.units = list_units(source, min_units=self.readers_total)

    @property
    def readers_per_rank(self) -> int:
        """DataLoader workers per rank (at least one reader: the main process)."""
        return max(self.num_workers, 1)

    @property
    def readers_total(self) -> int:
        """Readers over all ranks."""
        return self.world_size * self.readers_per_rank

    @property
    def num_samples(self) -> int:
        """Samples of the whole data (all ranks)."""
        return sum(u.num_rows for u in self.units)

    def set_epoch(self, epoch: int) -> None:
        """Choose the epoch (the split, the order and the role swaps depend on it)."""
        self.epoch = epoch

    def reader_units(self, reader: int) -> list[StreamUnit]:
        """Units of global reader ``reader`` (rank * readers_per_rank + worker) this epoch."""
        return deal_units(self.units, self.readers_total, self.seed, self.epoch,
                          self.shuffle)[reader]

    def _reader_batches(self, rows: int) -> int:
        return rows // self.batch_size if self.drop_last else -(-rows // self.batch_size)

    def steps_per_epoch(self) -> int:
        """Batches every rank yields this epoch (the minimum over ranks; equal under DDP)."""
        parts = deal_units(self.units, self.readers_total, self.seed, self.epoch, self.shuffle)
        per_rank = []
        for rank in range(self.world_size):
            readers = parts[rank * self.readers_per_rank:(rank + 1) * self.readers_per_rank]
            per_rank.append(sum(self._reader_batches(sum(u.num_rows for u in r))
                                for r in readers))
        return min(per_rank)

    def __iter__(self) -> Iterator[IndexedBatch]:
        """Batches of the calling reader (DataLoader worker, or the main process)."""
        info = torch.utils.data.get_worker_info()
        worker = info.id if info is not None else 0
        reader = self.rank * self.readers_per_rank + worker
        for batch, index in self.iter_reader(reader):
            yield IndexedBatch(batch.to_torch(), torch.from_numpy(index))

    def iter_reader(self, reader: int) -> Iterator[tuple[SampleBatch, np.ndarray]]:
        """Numpy batches and sample indices of one reader (shuffle buffer, then roles)."""
        rng = np.random.default_rng([self.seed, self.epoch, reader])
        buffer: list[tuple[SampleBatch, int]] = []
        files: dict[Path, pq.ParquetFile] = {}
        for unit in self.reader_units(reader):
            if unit.path not in files:
                files[unit.path] = open_shard(unit.path)  # page CRCs checked
            table = read_row_group(files[unit.path], unit.path, unit.row_group)
            chunk = batch_from_table(table.slice(unit.start, unit.num_rows))
            buffer.extend((take_rows(chunk, np.array([i])), unit.first_index + i)
                          for i in range(len(chunk)))
            while len(buffer) >= max(self.shuffle_buffer, self.batch_size):
                yield self._emit(buffer, rng)
        if self.shuffle:
            rng.shuffle(buffer)
        while len(buffer) >= self.batch_size or (buffer and not self.drop_last):
            yield self._emit(buffer, rng)

    def _emit(self, buffer: list[tuple[SampleBatch, int]], rng: np.random.Generator
              ) -> tuple[SampleBatch, np.ndarray]:
        n = min(self.batch_size, len(buffer))
        picked: list[tuple[SampleBatch, int]] = []
        for _ in range(n):
            i = int(rng.integers(len(buffer))) if self.shuffle else 0
            if self.shuffle:
                buffer[i], buffer[-1] = buffer[-1], buffer[i]
                picked.append(buffer.pop())
            else:
                picked.append(buffer.pop(0))
        batch = concat_batches([b for b, _ in picked])
        index = np.array([i for _, i in picked], dtype=np.int64)
        if self.fixed_roles and self.roles is RoleAssignment.RANDOM:
            swap = np.array([np.random.default_rng([self.seed, int(i)]).random() < 0.5
                             for i in index])
            return (_swap_rows(batch, swap) if swap.any() else batch), index
        return assign_roles(batch, self.roles, rng), index


def stream_batches(stream: ShardStream, epoch: int, num_steps: int | None = None
                   ) -> Iterator[IndexedBatch]:
    """Yield one epoch's batches through a DataLoader (workers as configured), equal steps.

    Args:
        stream: the stream (its epoch is set here, before the workers start).
        epoch: epoch number.
        num_steps: batches to yield (default: :meth:`ShardStream.steps_per_epoch`).
    """
    stream.set_epoch(epoch)
    steps = stream.steps_per_epoch() if num_steps is None else num_steps
    if steps <= 0:
        return
    loader = torch.utils.data.DataLoader(stream, batch_size=None,
                                         num_workers=stream.num_workers)
    for step, batch in enumerate(loader):
        yield batch
        if step + 1 >= steps:
            break
