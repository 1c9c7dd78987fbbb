"""Digest of a shard's arrays: what the golden-value test of the fixtures' shards pins.

Regenerate the pinned values (after a change that is meant to change the output, e.g. a new
config default; say why in the commit):

    .venv/bin/python -m tests.preprocess.shard_digest

prints the `PINNED` table of tests/preprocess/test_shard_golden.py (committed fixtures) and,
where the real WOMD samples are present (../shared/womd-samples or RAP_WOMD_SAMPLES), the
`REAL_DIGESTS` table of tests/preprocess/test_womd_real.py.
"""

from __future__ import annotations

import hashlib
import tempfile
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from preprocess.config import PairMode, PreprocessConfig
from preprocess.pipeline import process_file
from preprocess.shards.schema import column_to_numpy

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"


def shard_digest(path: Path) -> str:
    """sha256 (first 16 hex digits) over every column's name, dtype, shape and bytes."""
    table = pq.read_table(path)
    digest = hashlib.sha256()
    for name in table.column_names:
        values = column_to_numpy(table.column(name))
        digest.update(f"{name}|{values.dtype}|{values.shape}|".encode())
        if values.dtype == object:  # strings
            digest.update("\x00".join(map(str, values.tolist())).encode())
        else:
            digest.update(np.ascontiguousarray(values).tobytes())
    return digest.hexdigest()[:16]


def shard_digests(inputs: list[Path], out_dir: Path) -> dict[tuple[str, str], tuple[int, str]]:
    """(pair mode, input file name) -> (samples, shard digest), default config otherwise."""
    result = {}
    for mode in PairMode:
        for path in inputs:
            report = process_file(path, out_dir / mode.value, PreprocessConfig(pairs=mode))
            assert report.status == "written", report.errors
            result[(mode.value, path.name)] = (
                report.samples,
                shard_digest(out_dir / mode.value / report.shard),
            )
    return result


def _main() -> None:
    from tests.conftest import _womd_samples_dir

    tables = {"PINNED": sorted(FIXTURES.glob("*.tfrecord"))}
    tables["REAL_DIGESTS"] = sorted(_womd_samples_dir().glob("*.tfrecord"))
    with tempfile.TemporaryDirectory() as tmp:
        for name, inputs in tables.items():
            print(f"{name} = {{")
            for key, value in shard_digests(inputs, Path(tmp) / name).items():
                print(f"    {key!r}: {value!r},")
            print("}")


if __name__ == "__main__":
    _main()
