"""Golden values: digests of the arrays of the committed fixtures' shards, both pair modes.

The pinned digests were produced by the code before the preprocessing speed work (commit
262ef05), so every optimisation since must leave the output bit for bit as it was. To
regenerate after a change meant to alter the output, run the procedure in
tests/preprocess/shard_digest.py and say why in the commit. Float columns are pinned bit
for bit: a CPU whose BLAS rounds the 2 x 2 map rotation differently (no FMA) may differ in
the last bit of map_points; compare with `rap inspect` before regenerating.
"""

from __future__ import annotations

from pathlib import Path

from tests.preprocess.shard_digest import FIXTURES, shard_digests

PINNED = {
    ("interactive", "synthetic_interactive_scenario.tfrecord"): (1, "f8157038677ea0b2"),
    ("interactive", "synthetic_interactive_tf_example.tfrecord"): (1, "1a6552fcf91d905a"),
    ("interactive", "synthetic_regular_scenario.tfrecord"): (0, "f73a708af798dd4b"),
    ("sdc", "synthetic_interactive_scenario.tfrecord"): (9, "0850613a2ac77fb9"),
    ("sdc", "synthetic_interactive_tf_example.tfrecord"): (9, "460a88f8d2a861dd"),
    ("sdc", "synthetic_regular_scenario.tfrecord"): (3, "5305238584f4f00f"),
}


def test_fixture_shards_are_bit_identical_to_the_pinned_output(tmp_path: Path) -> None:
    assert shard_digests(sorted(FIXTURES.glob("*.tfrecord")), tmp_path) == PINNED
