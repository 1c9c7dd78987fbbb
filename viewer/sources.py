"""What the viewer may read: the shards and checkpoints named on the command line, nothing else.

The browser never sends a path. It sends the *name* of a shard file, which is looked up among
the files found in `--shards DIR` when the viewer started; anything else (another name, a
path, `..`) is refused with `PathRefused`. Checkpoint folders are fixed at start-up and never
chosen in the page. Only JSON is read here (no torch), so `rap view` checks its options
before loading any model.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

CONFIG_NAME = "config.json"
BEST_NAME = "best.pt"
DIDACTIC = "didactic"
WOMD = "womd"
FAMILIES = (DIDACTIC, WOMD)


class SourceError(ValueError):
    """A bad `rap view` source option.

    Attributes:
        option: the command-line option at fault, e.g. "--cvae".
    """

    def __init__(self, option: str, message: str) -> None:
        self.option = option
        super().__init__(f"{option}: {message}")


class PathRefused(ValueError):
    """A file asked for by the page that is not one of the sources named on the command line."""


@dataclass(frozen=True)
class CheckpointPair:
    """A trained CVAE folder and, optionally, its risk-biased encoder folder.

    Attributes:
        family: model family read from the folders' config.json ("didactic" or "womd").
        cvae_dir: `rap train cvae` output folder.
        biaser_dir: `rap train biaser` output folder, or None.
    """

    family: str
    cvae_dir: Path
    biaser_dir: Path | None = None


@dataclass(frozen=True)
class ViewerSources:
    """Everything the viewer may read, resolved once at start-up.

    Attributes:
        shards_dir: the `--shards` folder.
        shard_files: its `*.parquet` files, sorted.
        pairs: trained checkpoints, at most one pair per family.
        futures_file: `--futures` file (re-simulated futures, true CVaR), or None.
    """

    shards_dir: Path
    shard_files: tuple[Path, ...]
    pairs: tuple[CheckpointPair, ...] = ()
    futures_file: Path | None = None

    @property
    def shard_names(self) -> list[str]:
        """File names of the shards, in order (what the page lists)."""
        return [p.name for p in self.shard_files]

    def shard(self, name: str) -> Path:
        """Return the shard file called `name`, refusing anything not found in `--shards`.

        Raises:
            PathRefused: `name` is a path, or not one of the shard files.
        """
        allowed = {p.name: p for p in self.shard_files}
        if name in allowed:
            return allowed[name]
        listed = ", ".join(sorted(allowed)) or "none"
        raise PathRefused(
            f"refused {name!r}: the viewer only reads the shards named on the command line "
            f"(--shards {self.shards_dir}: {listed})"
        )

    def pair(self, family: str) -> CheckpointPair | None:
        """Return the checkpoint pair of `family`, or None when none was given."""
        for p in self.pairs:
            if p.family == family:
                return p
        return None

    @classmethod
    def from_options(
        cls,
        shards: str | Path,
        cvae: Sequence[str | Path] = (),
        biaser: Sequence[str | Path] = (),
        futures: str | Path | None = None,
    ) -> ViewerSources:
        """Check the `rap view` options and resolve them.

        Args:
            shards: folder of Parquet shards (`rap preprocess --out`).
            cvae: CVAE training folders, at most one per family.
            biaser: biaser training folders, each of a family given in `cvae`.
            futures: `futures.parquet` of `rap synth generate --resample`.

        Raises:
            SourceError: naming the option and the folder at fault.
        """
        shards_dir = Path(shards).expanduser().resolve()
        if not shards_dir.is_dir():
            raise SourceError("--shards", f"{shards} is not a folder")
        files = tuple(sorted(p for p in shards_dir.glob("*.parquet") if p.is_file()))
        if not files:
            raise SourceError("--shards", f"{shards} holds no *.parquet shard files")
        cvae_by_family: dict[str, Path] = {}
        for folder in cvae:
            path, family = _checkpoint_folder("--cvae", folder, "cvae")
            if family in cvae_by_family:
                raise SourceError("--cvae", f"two {family} CVAE folders given "
                                            f"({cvae_by_family[family]}, {path}); give one")
            cvae_by_family[family] = path
        biaser_by_family: dict[str, Path] = {}
        for folder in biaser:
            path, family = _checkpoint_folder("--biaser", folder, "biaser")
            if family not in cvae_by_family:
                raise SourceError("--biaser", f"{path} is a {family} biaser but no {family} "
                                              "--cvae folder was given")
            if family in biaser_by_family:
                raise SourceError("--biaser", f"two {family} biaser folders given; give one")
            biaser_by_family[family] = path
        futures_path = None
        if futures is not None:
            futures_path = Path(futures).expanduser().resolve()
            if not futures_path.is_file():
                raise SourceError("--futures", f"{futures} is not a file")
            if cvae_by_family.get(WOMD) is None:
                raise SourceError("--futures", "the true CVaR needs a WOMD --cvae folder")
        pairs = tuple(
            CheckpointPair(f, d, biaser_by_family.get(f)) for f, d in cvae_by_family.items()
        )
        return cls(shards_dir, files, pairs, futures_path)


def read_run_config(folder: Path) -> dict[str, Any]:
    """Read the resolved config.json of a training folder (raises OSError / ValueError)."""
    text = (folder / CONFIG_NAME).read_text(encoding="utf-8")
    config = json.loads(text)
    if not isinstance(config, dict):
        raise ValueError(f"{folder / CONFIG_NAME}: not a JSON object")
    return config


def checkpoint_family(config: dict[str, Any]) -> str:
    """Return the family of a training folder's config (older folders are didactic)."""
    family = config.get("family") or DIDACTIC
    return str(family)


def _checkpoint_folder(option: str, folder: str | Path, phase: str) -> tuple[Path, str]:
    """Check that `folder` is a finished training folder of `phase`; return it and its family."""
    path = Path(folder).expanduser().resolve()
    what = f"a `rap train {phase}` output folder"
    if not path.is_dir():
        raise SourceError(option, f"{folder} is not a folder (expected {what})")
    if not (path / CONFIG_NAME).is_file():
        raise SourceError(option, f"{folder} has no {CONFIG_NAME}: not {what}")
    if not (path / BEST_NAME).is_file():
        raise SourceError(option, f"{folder} has no {BEST_NAME}: training not finished "
                                  f"(or not {what})")
    try:
        config = read_run_config(path)
    except (OSError, ValueError) as exc:
        raise SourceError(option, f"{folder}/{CONFIG_NAME} is unreadable ({exc})") from exc
    found = config.get("phase")
    if found is not None and found != phase:
        raise SourceError(option, f"{folder} is a {found} folder, not {what}")
    family = checkpoint_family(config)
    if family not in FAMILIES:
        raise SourceError(option, f"{folder}: unknown model family {family!r} "
                                  f"(the viewer knows {', '.join(FAMILIES)})")
    return path, family
