"""Streaming shards: split by rank and worker, seeded per epoch, bounded buffer, bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from preprocess.data.loader import RoleAssignment
from preprocess.data.stream import DataSourceError, ShardStream, stream_batches
from preprocess.shards.schema import META_SCHEMA_VERSION, SchemaVersionError

N_SAMPLES = 21


def _epoch_indices(stream: ShardStream, reader: int) -> list[int]:
    return [int(i) for _, index in stream.iter_reader(reader) for i in index]


def test_readers_of_all_ranks_and_workers_cover_every_sample_once(womd_shards: Path) -> None:
    seen: list[int] = []
    for rank in range(2):
        stream = ShardStream(womd_shards, batch_size=1, shuffle_buffer=4, seed=3, rank=rank,
                             world_size=2, num_workers=2, drop_last=False)
        stream.set_epoch(1)
        for worker in range(2):
            seen += _epoch_indices(stream, rank * 2 + worker)
    assert sorted(seen) == list(range(N_SAMPLES))


def test_order_is_reproducible_per_epoch_and_changes_between_epochs(womd_shards: Path) -> None:
    def order(epoch: int) -> list[int]:
        stream = ShardStream(womd_shards, batch_size=3, shuffle_buffer=5, seed=0)
        return [int(i) for b in stream_batches(stream, epoch) for i in b.sample_index]

    assert order(1) == order(1)
    assert order(1) != order(2)
    assert len(order(1)) == (N_SAMPLES // 3) * 3  # full batches only in training


def test_steps_per_epoch_is_equal_on_every_rank_and_the_loader_stops_there(
    womd_shards: Path,
) -> None:
    counts = []
    for rank in range(2):
        stream = ShardStream(womd_shards, batch_size=2, shuffle_buffer=4, seed=1, rank=rank,
                             world_size=2)
        counts.append((stream.steps_per_epoch(), len(list(stream_batches(stream, 1)))))
    assert counts[0][0] == counts[1][0] == counts[0][1] == counts[1][1] > 0


def test_dataloader_workers_yield_the_same_batches_as_the_readers(womd_shards: Path) -> None:
    stream = ShardStream(womd_shards, batch_size=2, shuffle_buffer=4, seed=5, num_workers=2)
    stream.set_epoch(1)
    direct = sorted(int(i) for r in range(2) for _, ix in stream.iter_reader(r) for i in ix)
    loaded = sorted(int(i) for b in stream_batches(stream, 1) for i in b.sample_index)
    assert set(loaded) <= set(direct) and len(loaded) == 2 * stream.steps_per_epoch()


def test_shuffle_buffer_bounds_what_a_reader_holds(womd_shards: Path) -> None:
    """A batch is emitted as soon as the buffer holds shuffle_buffer samples."""
    stream = ShardStream(womd_shards, batch_size=2, shuffle_buffer=4, seed=0)
    held: list[int] = []
    original = stream._emit

    def spy(buffer, rng):  # type: ignore[no-untyped-def]
        held.append(len(buffer))
        return original(buffer, rng)

    stream._emit = spy  # type: ignore[method-assign]
    list(stream.iter_reader(0))
    # at most one row group (<= 9 rows here) arrives on top of a buffer below 4 samples
    assert held and max(held) < 4 + 9


def test_random_roles_swap_some_samples_and_fixed_roles_repeat_across_epochs(
    womd_shards: Path,
) -> None:
    def swaps(epoch: int, fixed: bool) -> dict[int, bool]:
        stream = ShardStream(womd_shards, batch_size=1, shuffle_buffer=2, seed=0,
                             roles=RoleAssignment.RANDOM, fixed_roles=fixed, drop_last=False)
        stream.set_epoch(epoch)
        return {int(i[0]): bool(b.swapped[0]) for b, i in stream.iter_reader(0)}

    a, b = swaps(1, True), swaps(2, True)
    assert a == b and 0 < sum(a.values()) < N_SAMPLES
    c, d = swaps(1, False), swaps(2, False)
    assert c != d


def test_bad_sources_are_named(womd_shards: Path, tmp_path: Path) -> None:
    with pytest.raises(DataSourceError, match=r"nowhere: data folder or shard not found"):
        ShardStream(tmp_path / "nowhere", batch_size=2)
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataSourceError, match=r"empty: no \*.parquet shards found"):
        ShardStream(tmp_path / "empty", batch_size=2)
    shard = next(p for p in sorted(womd_shards.glob("*.parquet")) if pq.read_metadata(p).num_rows)
    table = pq.read_table(shard)
    meta = dict(table.schema.metadata)
    meta[META_SCHEMA_VERSION] = b"999"
    (tmp_path / "old").mkdir()
    pq.write_table(table.replace_schema_metadata(meta), tmp_path / "old" / "x.parquet")
    with pytest.raises(SchemaVersionError, match=r"x.parquet: shard schema version 999"):
        ShardStream(tmp_path / "old", batch_size=2)


def test_sample_index_addresses_the_same_sample_in_any_order(womd_shards: Path) -> None:
    stream = ShardStream(womd_shards, batch_size=1, shuffle_buffer=3, seed=9, drop_last=False)
    ordered = ShardStream(womd_shards, batch_size=1, shuffle=False, drop_last=False)
    by_index = {int(ix[0]): b.agent_states for b, ix in ordered.iter_reader(0)}
    for b, ix in stream.iter_reader(0):
        np.testing.assert_array_equal(b.agent_states, by_index[int(ix[0])])
