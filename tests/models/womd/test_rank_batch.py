"""More ranks than the batch splits over: a usage error naming the preset, not a traceback."""

from __future__ import annotations

import pytest

from models.registry import OptionError
from models.training.distributed import DistContext
from models.womd.train_cvae import rank_batch_size


@pytest.mark.parametrize(("batch", "ranks", "per_rank"), [(4, 1, 4), (4, 2, 2), (4, 4, 1)])
def test_a_global_batch_splits_evenly_over_the_ranks(batch: int, ranks: int,
                                                     per_rank: int) -> None:
    ctx = DistContext(rank=0, world_size=ranks)
    assert rank_batch_size(batch, ctx, "cvae.batch_size") == per_rank


@pytest.mark.parametrize(("batch", "ranks"), [(2, 3), (4, 8), (6, 4)])
def test_a_batch_that_does_not_split_is_an_option_error(batch: int, ranks: int) -> None:
    with pytest.raises(OptionError, match=rf"cvae.batch_size {batch} does not split over "
                                          rf"{ranks} processes") as info:
        rank_batch_size(batch, DistContext(rank=0, world_size=ranks), "cvae.batch_size")
    assert info.value.option == "--preset"
