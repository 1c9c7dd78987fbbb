"""A shard with flipped bytes is refused by every command that reads it, naming the file.

Twenty bytes of one column chunk's data page are flipped, the file still decoding; the page
CRC that `rap preprocess` writes no longer matches. Training (both phases), `rap eval`,
`rap forecast`, `rap plot forecast`, `rap inspect`, `rap plot scene` and the viewer's WOMD tab
must each stop with one line naming the shard and its row group (exit 2), never read the
garbled values.
"""

from __future__ import annotations

import dataclasses
import io
import shutil
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from rapcli.main import app

runner = CliRunner()
BAD = "synthetic_interactive_scenario.tfrecord.parquet"


def flip_bytes(path: Path, column: str = "agent_states", count: int = 20) -> None:
    """Flip `count` bytes of row group 0's `column` chunk so that the file still decodes.

    Each flip is kept only when the shard still reads without page CRCs (the compressed
    stream stays valid, the values are silently wrong): the damage only a CRC can catch.
    """
    meta = pq.ParquetFile(path).metadata.row_group(0)
    chunk = next(meta.column(i) for i in range(meta.num_columns)
                 if meta.column(i).path_in_schema == column)
    data = bytearray(path.read_bytes())
    kept = 0
    for offset in range(chunk.data_page_offset + 64,
                        chunk.data_page_offset + chunk.total_compressed_size, 97):
        data[offset] ^= 0xFF
        try:
            pq.ParquetFile(io.BytesIO(bytes(data))).read()
            kept += 1
        except OSError:
            data[offset] ^= 0xFF
        if kept == count:
            break
    assert kept == count
    path.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def shards(tmp_path_factory: pytest.TempPathFactory, fixtures_dir: Path) -> tuple[Path, Path]:
    """(good shards, a copy with one shard's page garbled) of the committed fixtures."""
    from preprocess.config import PairMode, PreprocessConfig
    from preprocess.pipeline import run_preprocess

    root = tmp_path_factory.mktemp("corrupt")
    good = root / "good"
    assert run_preprocess([fixtures_dir], good, PreprocessConfig(pairs=PairMode.SDC),
                          show_progress=False).exit_code == 0
    bad = root / "bad"
    shutil.copytree(good, bad)
    flip_bytes(bad / BAD)
    return good, bad


@pytest.fixture(scope="module")
def pair(tmp_path_factory: pytest.TempPathFactory, shards: tuple[Path, Path]) -> tuple[Path, Path]:
    """A womd-tiny CVAE and biaser trained one epoch on the good shards."""
    from models.womd.presets import load_preset
    from models.womd.train_biaser import train_womd_biaser
    from models.womd.train_cvae import train_womd_cvae

    good, _ = shards
    preset = load_preset("womd-tiny")
    preset = dataclasses.replace(preset, cvae=dataclasses.replace(preset.cvae, epochs=1),
                                 biaser=dataclasses.replace(preset.biaser, epochs=1))
    root = tmp_path_factory.mktemp("pair")
    train_womd_cvae(preset, good, good, root / "cvae", progress=False)
    train_womd_biaser(preset, root / "cvae", good, good, root / "biaser", progress=False)
    return root / "cvae", root / "biaser"


def test_the_flipped_bytes_are_caught_by_the_page_crc_only(shards: tuple[Path, Path]) -> None:
    """Without CRC checks the garbled shard reads (else the tests below could not fail)."""
    good, bad = shards
    read = pq.ParquetFile(bad / BAD).read()  # no error: the damage is silent without CRCs
    assert not read.equals(pq.ParquetFile(good / BAD).read())
    with pytest.raises(OSError, match="CRC"):
        pq.ParquetFile(bad / BAD, page_checksum_verification=True).read()


def _names_the_shard(result: object, exit_code: int = 2) -> None:
    output = result.output  # type: ignore[attr-defined]
    assert result.exit_code == exit_code, output  # type: ignore[attr-defined]
    assert "Traceback" not in output
    errors = [line for line in output.splitlines() if "corrupt shard" in line]
    assert len(errors) == 1, output
    assert f"{BAD}: corrupt shard, row group 0 unreadable" in errors[0], output


@pytest.mark.slow
def test_training_refuses_a_corrupt_shard(tmp_path: Path, shards: tuple[Path, Path]) -> None:
    good, bad = shards
    result = runner.invoke(app, ["train", "cvae", "--preset", "womd-tiny", "--data", str(bad),
                                 "--val-data", str(good), "--out", str(tmp_path / "cvae"),
                                 "--no-progress"])
    _names_the_shard(result)
    assert not (tmp_path / "cvae" / "last.pt").exists()


def test_the_stream_names_the_shard_from_a_worker_too(shards: tuple[Path, Path]) -> None:
    from preprocess.data.stream import ShardStream, stream_batches
    from preprocess.shards.reader import CorruptShardError

    _, bad = shards
    stream = ShardStream(bad, batch_size=2, num_workers=1)
    with pytest.raises(CorruptShardError) as info:
        for _ in stream_batches(stream, 1):
            pass
    assert str(info.value).startswith(f"{bad / BAD}: corrupt shard, row group 0 unreadable")
    assert "\n" not in str(info.value)


def test_inspect_and_plot_scene_refuse_a_corrupt_shard(
    tmp_path: Path, shards: tuple[Path, Path]
) -> None:
    _, bad = shards
    _names_the_shard(runner.invoke(app, ["inspect", str(bad / BAD), "--index", "0"]))
    result = runner.invoke(app, ["inspect", str(bad), "--verify"])
    joined = "".join(result.output.splitlines())  # the table wraps long paths
    assert result.exit_code == 1, result.output
    assert f"{BAD}: unreadable" in joined and "row group 0 unreadable" in joined, joined
    _names_the_shard(runner.invoke(app, ["plot", "scene", str(bad / BAD), "--index", "0",
                                         "--out", str(tmp_path / "s.png")]))
    assert not (tmp_path / "s.png").exists()


def test_the_viewer_refuses_a_corrupt_shard(shards: tuple[Path, Path]) -> None:
    from preprocess.shards.reader import CorruptShardError
    from viewer.callbacks import error_markdown
    from viewer.sources import ViewerSources
    from viewer.womd_tab import WomdRequest, WomdViewer

    _, bad = shards
    viewer = WomdViewer(ViewerSources.from_options(bad))
    assert len(viewer.samples(BAD)) == 9  # the list's columns are intact, their CRCs checked
    with pytest.raises(CorruptShardError, match=f"{BAD}: corrupt shard, row group 0") as e:
        viewer.render(WomdRequest(BAD, 0))  # the scene needs the garbled agent states
    assert BAD in error_markdown(e.value)


@pytest.mark.slow
def test_training_the_biaser_refuses_a_corrupt_shard(
    tmp_path: Path, shards: tuple[Path, Path], pair: tuple[Path, Path]
) -> None:
    _, bad = shards
    result = runner.invoke(app, ["train", "biaser", "--preset", "womd-tiny", "--cvae",
                                 str(pair[0]), "--data", str(bad), "--val-data", str(bad),
                                 "--out", str(tmp_path / "b"), "--no-progress"])
    _names_the_shard(result)


@pytest.mark.slow
def test_eval_and_forecast_refuse_a_corrupt_shard(
    tmp_path: Path, shards: tuple[Path, Path], pair: tuple[Path, Path]
) -> None:
    _, bad = shards
    cvae, biaser = (str(p) for p in pair)
    _names_the_shard(runner.invoke(app, ["eval", "--cvae", cvae, "--biaser", biaser, "--data",
                                         str(bad), "--out", str(tmp_path / "e"),
                                         "--no-progress"]))
    assert not (tmp_path / "e").exists() or not any((tmp_path / "e").iterdir())
    _names_the_shard(runner.invoke(app, ["forecast", "--cvae", cvae, "--data", str(bad),
                                         "--out", str(tmp_path / "f.json")]))
    _names_the_shard(runner.invoke(app, ["plot", "forecast", "--cvae", cvae, "--biaser", biaser,
                                         "--data", str(bad), "--out", str(tmp_path / "f.png")]))
    assert not (tmp_path / "f.json").exists() and not (tmp_path / "f.png").exists()
