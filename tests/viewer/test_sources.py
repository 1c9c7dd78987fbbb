"""What `rap view` may read: shard names only from --shards, checkpoint folders checked up front."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.viewer.conftest import write_run
from viewer.sources import PathRefused, SourceError, ViewerSources


def test_shards_are_listed_by_name(shards_dir: Path) -> None:
    sources = ViewerSources.from_options(shards_dir)
    assert sources.shard_names == sorted(p.name for p in shards_dir.glob("*.parquet"))
    name = sources.shard_names[0]
    assert sources.shard(name) == shards_dir.resolve() / name


@pytest.mark.parametrize("asked", ["/etc/passwd", "../shards/x.parquet", "manifest.json", "",
                                   "synthetic_interactive_scenario.tfrecord"],
                         ids=["absolute", "dotdot", "other-file", "empty", "not-a-shard"])
def test_other_paths_are_refused(shards_dir: Path, asked: str) -> None:
    sources = ViewerSources.from_options(shards_dir)
    with pytest.raises(PathRefused, match="only reads the shards named on the command line"):
        sources.shard(asked)


def test_refused_even_when_the_file_exists_beside(shards_dir: Path) -> None:
    sources = ViewerSources.from_options(shards_dir)
    absolute = str(shards_dir / sources.shard_names[0])  # a path, not a name: refused
    with pytest.raises(PathRefused, match=r"--shards"):
        sources.shard(absolute)


def test_missing_or_empty_shards_folder(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match=r"^--shards: .* is not a folder"):
        ViewerSources.from_options(tmp_path / "nope")
    with pytest.raises(SourceError, match=r"^--shards: .* no \*\.parquet"):
        ViewerSources.from_options(tmp_path)


def test_missing_checkpoint_is_explained(shards_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(SourceError, match=r"^--cvae: .*nope is not a folder \(expected a "
                                          r"`rap train cvae` output folder\)"):
        ViewerSources.from_options(shards_dir, [tmp_path / "nope"])
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SourceError, match=r"^--cvae: .* has no config\.json"):
        ViewerSources.from_options(shards_dir, [empty])
    unfinished = write_run(tmp_path / "unfinished", "cvae")
    (unfinished / "best.pt").unlink()
    with pytest.raises(SourceError, match=r"has no best\.pt: training not finished"):
        ViewerSources.from_options(shards_dir, [unfinished])


def test_phases_and_families_are_checked(shards_dir: Path, tmp_path: Path) -> None:
    cvae = write_run(tmp_path / "cvae", "cvae")
    biaser = write_run(tmp_path / "biaser", "biaser")
    with pytest.raises(SourceError, match=r"^--cvae: .* is a biaser folder"):
        ViewerSources.from_options(shards_dir, [biaser])
    with pytest.raises(SourceError, match=r"^--biaser: .* no didactic --cvae"):
        ViewerSources.from_options(shards_dir, [], [biaser])
    womd = write_run(tmp_path / "womd", "cvae", "womd")
    sources = ViewerSources.from_options(shards_dir, [cvae, womd], [biaser])
    pair = sources.pair("didactic")
    assert pair is not None and pair.biaser_dir == biaser.resolve()
    womd_pair = sources.pair("womd")
    assert womd_pair is not None and womd_pair.biaser_dir is None
    with pytest.raises(SourceError, match="two didactic CVAE folders"):
        ViewerSources.from_options(shards_dir, [cvae, cvae])
    odd = write_run(tmp_path / "odd", "cvae", "lidar")
    with pytest.raises(SourceError, match="unknown model family 'lidar'"):
        ViewerSources.from_options(shards_dir, [odd])


def test_futures_needs_a_file_and_a_womd_model(shards_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(SourceError, match=r"^--futures: .* is not a file"):
        ViewerSources.from_options(shards_dir, futures=tmp_path / "futures.parquet")
    futures = tmp_path / "futures.parquet"
    futures.write_bytes(b"")
    with pytest.raises(SourceError, match="needs a WOMD --cvae"):
        ViewerSources.from_options(shards_dir, futures=futures)
