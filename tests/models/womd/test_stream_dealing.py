"""Dealing samples to ranks and workers: disjoint, complete, at most one batch per rank lost.

The fixtures' shards hold 21 samples in row groups of 9, 9 and 3. Dealt in whole row groups to
2 ranks they split 12 | 9 and an epoch of 1-sample batches stops at 9 steps, leaving out 3
samples; dealt by rows they split 11 | 10: 10 steps, 1 sample left out.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch.utils.data

from preprocess.data.stream import ShardStream, StreamUnit, deal_units, reader_quotas

N_SAMPLES = 21


@pytest.mark.parametrize(
    ("total", "world", "workers", "batch", "expected"),
    [
        (21, 2, 1, 1, [11, 10]),
        (21, 2, 1, 2, [11, 10]),
        (21, 2, 2, 2, [6, 5, 6, 4]),  # rank 0: 11 rows = 5 batches (3 + 2) + 1; rank 1: 10
        (7, 3, 1, 4, [3, 2, 2]),
        (2, 2, 2, 1, [1, 0, 1, 0]),
    ],
    ids=["2x1-b1", "2x1-b2", "2x2-b2", "3x1-b4", "fewer-rows-than-readers"],
)
def test_reader_quotas_hand_computed(total: int, world: int, workers: int, batch: int,
                                     expected: list[int]) -> None:
    assert reader_quotas(total, world, workers, batch) == expected


def test_dealing_cuts_units_at_the_quotas_and_covers_every_row_once() -> None:
    units = [StreamUnit(Path("a"), 0, 0, 9, 0), StreamUnit(Path("a"), 1, 0, 9, 9),
             StreamUnit(Path("b"), 0, 0, 3, 18)]
    parts = deal_units(units, [11, 10], seed=0, epoch=1, shuffle=False)
    assert [sum(u.num_rows for u in p) for p in parts] == [11, 10]
    # in order: rows 0-8 and 9-10 to reader 0, rows 11-17 and 18-20 to reader 1
    assert [(u.first_index, u.start, u.stop) for u in parts[0]] == [(0, 0, 9), (9, 0, 2)]
    assert [(u.first_index, u.start, u.stop) for u in parts[1]] == [(11, 2, 9), (18, 0, 3)]
    for epoch in range(1, 5):
        rows = sorted(u.first_index + i for p in deal_units(units, [6, 5, 4, 6], 3, epoch, True)
                      for u in p for i in range(u.num_rows))
        assert rows == list(range(N_SAMPLES))
    with pytest.raises(ValueError, match="quotas sum to 20 rows, the units hold 21"):
        deal_units(units, [10, 10], 0, 1, False)


@pytest.mark.parametrize(("batch", "workers", "steps", "skipped"),
                         [(1, 0, 10, 1), (2, 0, 5, 1), (2, 2, 5, 1), (4, 0, 2, 5)],
                         ids=["b1", "b2", "b2-2workers", "b4"])
def test_an_epoch_of_two_ranks_loses_at_most_one_batch_per_rank(
    womd_shards: Path, batch: int, workers: int, steps: int, skipped: int,
) -> None:
    for epoch in (1, 2, 3):
        used = []
        for rank in range(2):
            stream = ShardStream(womd_shards, batch_size=batch, shuffle_buffer=4, seed=2,
                                 rank=rank, world_size=2, num_workers=workers)
            stream.set_epoch(epoch)
            assert stream.steps_per_epoch() == steps
            assert stream.skipped_samples() == skipped <= 2 * batch
            for reader in range(rank * max(workers, 1), (rank + 1) * max(workers, 1)):
                used += [int(i) for _, index in stream.iter_reader(reader) for i in index]
        # every rank yields at least `steps` full batches of distinct samples
        assert len(used) >= 2 * steps * batch and len(set(used)) == len(used)


def test_ranks_with_several_loader_workers_read_disjoint_samples_covering_the_data(
    womd_shards: Path,
) -> None:
    """Through the DataLoader itself (each worker finds its reader from its rank and id)."""
    seen: list[list[int]] = []
    for rank in range(2):
        stream = ShardStream(womd_shards, batch_size=1, shuffle_buffer=4, seed=4, rank=rank,
                             world_size=2, num_workers=2, drop_last=False)
        stream.set_epoch(1)
        loader = torch.utils.data.DataLoader(stream, batch_size=None, num_workers=2)
        seen.append([int(i) for b in loader for i in b.sample_index])
    assert not set(seen[0]) & set(seen[1])
    assert sorted(seen[0] + seen[1]) == list(range(N_SAMPLES))
