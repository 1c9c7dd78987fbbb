"""Streaming training batches over sample shards, split by rank and DataLoader worker.

The data is cut into *units* (one Parquet row group, or a row range of one). Every epoch the
units are permuted with ``(seed, epoch)``, laid end to end and cut into the row quotas of the
``world_size x max(num_workers, 1)`` readers (:func:`reader_quotas`; a unit that straddles a
cut is split there), so every rank computes the same split from the footers alone. The ranks'
shares differ by at most one sample, and within a rank every reader but the last holds whole
batches, so an epoch of full batches leaves out at most one batch per rank
(:meth:`ShardStream.skipped_samples`). A reader streams its units through a shuffle buffer of
``shuffle_buffer`` samples (each buffered sample is a copy, so memory is bounded by the buffer
plus one row group whatever the dataset size), assigns roles (seeded, per reader and epoch)
and yields batches of ``batch_size``. The same seed and epoch give the same batches, run
after run. Each batch carries the global index of its samples (position in the sorted
shards), the key of per-sample caches such as Algorithm 1's K1 costs; with ``fixed_roles``
a RANDOM role assignment is drawn once per sample (seed and index) instead of per epoch, so
such a cache stays valid.

Every rank must take the same number of optimiser steps under DistributedDataParallel:
:meth:`ShardStream.steps_per_epoch` is the smallest number of batches any rank's readers hold,
and :func:`stream_batches` stops there.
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


def reader_quotas(total: int, world_size: int, readers_per_rank: int,
                  batch_size: int) -> list[int]:
    """Rows of each reader, rank by rank (reader ``rank * readers_per_rank + worker``).

    The ranks' shares differ by at most one sample (the first ``total % world_size`` ranks
    hold one more). Within a rank the full batches are spread over its readers as evenly as
    possible and the rank's remainder (fewer rows than a batch) goes to its last reader, so
    the rank yields ``share // batch_size`` full batches whatever its number of readers.

    Returns:
        ``world_size * readers_per_rank`` row counts summing to ``total``.
    """
    quotas: list[int] = []
    for rank in range(world_size):
        share = total // world_size + (1 if rank < total % world_size else 0)
        batches = share // batch_size
        rank_quotas = [(batches // readers_per_rank + (1 if w < batches % readers_per_rank
                                                       else 0)) * batch_size
                       for w in range(readers_per_rank)]
        rank_quotas[-1] += share - sum(rank_quotas)
        quotas += rank_quotas
    return quotas


def deal_units(units: Sequence[StreamUnit], quotas: Sequence[int], seed: int, epoch: int,
               shuffle: bool) -> list[list[StreamUnit]]:
    """Deal units to readers: seeded permutation per epoch, laid end to end, cut at the quotas.

    Args:
        units: every unit of the data.
        quotas: rows of each reader (:func:`reader_quotas`); they must sum to the units' rows.
        seed: with ``epoch``, seeds the permutation.
        epoch: epoch number.
        shuffle: permute the units (else keep their order).

    Returns:
        One list of units per quota, holding exactly that many rows (a unit crossing a cut is
        split into two row ranges); together they cover every row once.
    """
    if sum(quotas) != sum(u.num_rows for u in units):
        raise ValueError(f"quotas sum to {sum(quotas)} rows, the units hold "
                         f"{sum(u.num_rows for u in units)}")
    order = (np.random.default_rng([seed, epoch]).permutation(len(units)) if shuffle
             else np.arange(len(units)))
    parts: list[list[StreamUnit]] = [[] for _ in quotas]
    reader, room = 0, (quotas[0] if quotas else 0)
    for i in order:
        unit = units[int(i)]
        while unit.num_rows:
            while room == 0:
                reader += 1
                room = quotas[reader]
            take = min(room, unit.num_rows)
            parts[reader].append(StreamUnit(unit.path, unit.row_group, unit.start,
                                            unit.start + take, unit.first_index))
            room -= take
            unit = StreamUnit(unit.path, unit.row_group, unit.start + take, unit.stop,
                              unit.first_index + take)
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
        self.units = list_units(source)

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

    def reader_quotas(self) -> list[int]:
        """Rows of every reader (the same each epoch; :func:`reader_quotas`)."""
        return reader_quotas(self.num_samples, self.world_size, self.readers_per_rank,
                             self.batch_size)

    def reader_units(self, reader: int) -> list[StreamUnit]:
        """Units of global reader ``reader`` (rank * readers_per_rank + worker) this epoch."""
        return deal_units(self.units, self.reader_quotas(), self.seed, self.epoch,
                          self.shuffle)[reader]

    def _reader_batches(self, rows: int) -> int:
        return rows // self.batch_size if self.drop_last else -(-rows // self.batch_size)

    def steps_per_epoch(self) -> int:
        """Batches every rank yields this epoch (the minimum over ranks; equal under DDP)."""
        quotas = self.reader_quotas()
        k = self.readers_per_rank
        return min(sum(self._reader_batches(rows) for rows in quotas[r * k:(r + 1) * k])
                   for r in range(self.world_size))

    def skipped_samples(self) -> int:
        """Count the samples (all ranks) that an epoch of :meth:`steps_per_epoch` steps leaves out.

        With ``drop_last``: the data less ``world_size x steps x batch_size``, at most one batch
        per rank. Without it, the rows of the ranks that hold more batches than the steps
        beyond those steps (exact with one reader per rank, whose partial batch comes last).
        """
        steps = self.steps_per_epoch()
        if self.drop_last:
            return self.num_samples - self.world_size * steps * self.batch_size
        quotas = self.reader_quotas()
        k = self.readers_per_rank
        return sum(max(0, sum(quotas[r * k:(r + 1) * k]) - steps * self.batch_size)
                   for r in range(self.world_size))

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
                files[unit.path] = pq.ParquetFile(unit.path)
            table = files[unit.path].read_row_group(unit.row_group)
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
