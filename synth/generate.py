"""`rap synth generate`: write N generated scenes as WOMD TFRecords, with labels and futures.

Output directory:
- `{prefix}.tfrecord-{f:05d}-of-{F:05d}`: the records, scenes split into F contiguous runs of
  indices (like WOMD's shards); any F and worker count write the same scenes.
- `scenes.parquet`: one row per scene: family, decision, stated probabilities, the pair's
  track IDs, summary numbers (what the records do not say; read by `rap synth stats`).
- `futures.parquet` (with `--resample K`): K re-simulated futures per scene (FUTURES.md
  layout, docs/synth.md).
- `synth_config.json`: the resolved config, beside the outputs.
A run writes its whole set into a hidden staging folder inside the output directory and moves
it in only once every file is complete, `synth_config.json` last: an interrupted or failed
run leaves nothing of itself, and a folder holding an earlier set is refused, or, with
`overwrite`, has that set's files removed (those the new set does not have too) before the
new one moves in. Files of the folder that belong to no set are left alone. The staging
folder's name carries the process ID and host of its run (`rapio.atomic.make_staging_dir`);
a run killed with -9 cannot remove its own, so the next run into the folder removes every
staging folder whose process has gone, and leaves those of a run still going.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Final

from preprocess.womd.scenario import SourceFormat
from rapio.atomic import atomic_path, atomic_write_json, make_staging_dir, remove_stale_staging
from rapio.errors import FieldError
from synth.build import GeneratedScene, encode, generate_scenes
from synth.families import FAMILIES

CHUNK_SCENES: Final[int] = 32
"""Scenes simulated side by side in one numpy state (amortises per-call overhead)."""
MAX_INDEX: Final[int] = 2**63 - 1
"""Scene indices and seeds are stored as int64."""
MAX_RESAMPLE: Final[int] = 4096
"""Largest --resample K: a chunk simulates CHUNK_SCENES x K futures side by side."""
FUTURE_BYTES: Final[int] = 80 * 2 * 8
"""Bytes of one re-simulated future (80 steps, x and y, float64)."""
MAX_FUTURES_BYTES: Final[int] = 4 * 2**30
"""Largest total of futures held in memory by one run (scenes x resample x FUTURE_BYTES)."""
CONFIG_NAME: Final[str] = "synth_config.json"
SCENES_NAME: Final[str] = "scenes.parquet"
FUTURES_NAME: Final[str] = "futures.parquet"
RECORD_GLOB: Final[str] = "*.tfrecord-[0-9][0-9][0-9][0-9][0-9]-of-[0-9][0-9][0-9][0-9][0-9]"
"""Record files of a set, whatever their prefix."""
STATS_FILES: Final[tuple[str, ...]] = ("stats/synth-stats.png", "stats/synth-stats.json")
"""What `rap synth stats` writes by default inside a set: stale once the set is replaced."""


class ExistingSetError(ValueError):
    """The output folder already holds a generated set (and overwriting was not asked).

    Attributes:
        folder: the output folder.
        files: the set's files found there.
    """

    def __init__(self, folder: Path, files: list[Path]) -> None:
        self.folder, self.files = folder, files
        names = ", ".join(p.name for p in files[:3]) + (", ..." if len(files) > 3 else "")
        super().__init__(f"{folder}: already holds a generated set ({len(files)} files: "
                         f"{names}); pass overwrite=True to replace that set whole")


def set_files(out_dir: Path) -> list[Path]:
    """Files of a generated set in ``out_dir`` (config, labels, futures, records, stats)."""
    named = [out_dir / n for n in (CONFIG_NAME, SCENES_NAME, FUTURES_NAME, *STATS_FILES)]
    return [p for p in named if p.is_file()] + sorted(out_dir.glob(RECORD_GLOB))


@dataclass(frozen=True)
class SynthConfig:
    """Settings of one `rap synth generate` run (saved as synth_config.json).

    Attributes:
        scenes: N, number of scenes.
        seed: dataset seed; scene i depends only on (seed, start + i).
        start: index of the first scene (a validation split uses indices after training's).
        files: F, output TFRecord files.
        format: record format.
        families: families the scenes cycle through (scene i is families[i % len]).
        resample: K re-simulated futures per scene (0: no futures.parquet).
        prefix: file name prefix (e.g. "training", "validation").
    """

    scenes: int
    seed: int = 0
    start: int = 0
    files: int = 1
    format: SourceFormat = SourceFormat.SCENARIO
    families: tuple[str, ...] = field(default_factory=lambda: tuple(FAMILIES))
    resample: int = 0
    prefix: str = "synth"

    def __post_init__(self) -> None:
        object.__setattr__(self, "format", SourceFormat(self.format))
        object.__setattr__(self, "families", tuple(self.families))
        for name in ("scenes", "files"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise FieldError("SynthConfig", name,
                                 f"SynthConfig.{name} must be a positive integer, got {value!r}")
        for name in ("seed", "start", "resample"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 0:
                raise FieldError("SynthConfig", name,
                                 f"SynthConfig.{name} must be an integer >= 0, got {value!r}")
        if self.start + self.scenes - 1 > MAX_INDEX:
            raise FieldError("SynthConfig", "start",
                             f"SynthConfig.start: scene indices are int64, so start + scenes - 1 "
                             f"must be at most {MAX_INDEX}, got {self.start + self.scenes - 1}")
        if self.seed > MAX_INDEX:
            raise FieldError("SynthConfig", "seed",
                             f"SynthConfig.seed must be at most {MAX_INDEX}, got {self.seed}")
        if self.resample > MAX_RESAMPLE:
            raise FieldError("SynthConfig", "resample",
                             f"SynthConfig.resample must be at most {MAX_RESAMPLE}, got "
                             f"{self.resample}")
        held = self.scenes * self.resample * FUTURE_BYTES
        if held > MAX_FUTURES_BYTES:
            raise FieldError(
                "SynthConfig", "resample",
                f"SynthConfig.resample: {self.scenes} scenes x {self.resample} futures hold "
                f"{held / 2**30:.1f} GiB in memory until futures.parquet is written (at most "
                f"{MAX_FUTURES_BYTES / 2**30:.0f} GiB); generate fewer scenes per run")
        if self.files > self.scenes:
            raise FieldError("SynthConfig", "files",
                             f"SynthConfig.files={self.files} > scenes={self.scenes}")
        if not self.families:
            raise FieldError("SynthConfig", "families",
                             "SynthConfig.families must name at least one family")
        unknown = [f for f in self.families if f not in FAMILIES]
        if unknown:
            raise FieldError(
                "SynthConfig", "families",
                f"SynthConfig.families: unknown {unknown}; known: {', '.join(FAMILIES)}")
        if not self.prefix or "/" in self.prefix:
            raise FieldError(
                "SynthConfig", "prefix",
                f"SynthConfig.prefix must be a plain file name part, got {self.prefix!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        out = asdict(self)
        out["format"] = self.format.value
        out["families"] = list(self.families)
        return out

    def file_name(self, f: int) -> str:
        """Name of output file f (WOMD style: prefix.tfrecord-00000-of-00016)."""
        return f"{self.prefix}.tfrecord-{f:05d}-of-{self.files:05d}"

    def file_scenes(self, f: int) -> range:
        """Global scene indices of file f: contiguous, sizes differ by at most one."""
        lo = self.start + f * self.scenes // self.files
        hi = self.start + (f + 1) * self.scenes // self.files
        return range(lo, hi)


@dataclass
class GenerateSummary:
    """What a run wrote and how long it took."""

    out_dir: Path
    files: list[Path]
    scenes: int
    bytes_written: int
    wall_s: float
    workers: int

    @property
    def scenes_per_s(self) -> float:
        """Scenes per second (wall clock)."""
        return self.scenes / max(self.wall_s, 1e-9)


def _chunk(
    task: tuple[SynthConfig, list[int]],
) -> tuple[list[bytes], list[dict[str, Any]], list[dict[str, Any]]]:
    """Worker: generate and encode one chunk of scenes."""
    config, indices = task
    scenes = generate_scenes(config.seed, indices, config.families, config.resample)
    return (
        [encode(g.scenario, config.format) for g in scenes],
        [_label_row(g) for g in scenes],
        [_futures_row(g) for g in scenes] if config.resample else [],
    )


def _label_row(g: GeneratedScene) -> dict[str, Any]:
    row = asdict(g.label)
    row["outcomes"] = list(row["outcomes"])
    row["outcome_probs"] = list(row["outcome_probs"])
    row["situation"] = json.dumps(row["situation"], sort_keys=True)
    return row


def _futures_row(g: GeneratedScene) -> dict[str, Any]:
    assert g.futures is not None
    return {
        "scenario_id": g.label.scenario_id,
        "track_id": g.label.predicted_track_id,
        "ego_track_id": g.label.ego_track_id,
        "family": g.label.family,
        "outcomes": list(g.label.outcomes),
        "outcome_probs": list(g.label.outcome_probs),
        "decisions": g.futures.decisions,
        "futures_xy_m": g.futures.futures_xy_m,
    }


def _tasks(config: SynthConfig) -> Iterator[tuple[int, tuple[SynthConfig, list[int]]]]:
    for f in range(config.files):
        idx = list(config.file_scenes(f))
        for lo in range(0, len(idx), CHUNK_SCENES):
            yield f, (config, idx[lo : lo + CHUNK_SCENES])


def run_generate(
    config: SynthConfig, out_dir: str | Path, workers: int = 1, show_progress: bool = True,
    overwrite: bool = False,
) -> GenerateSummary:
    """Generate `config.scenes` scenes into `out_dir`, as one set.

    Args:
        config: what to generate.
        out_dir: output directory (created).
        workers: processes (chunks of scenes run in parallel; the parent writes the files in
            order, so the output does not depend on `workers`).
        show_progress: progress bar on stderr.
        overwrite: replace a set already in `out_dir` whole (its files the new set does not
            have are removed too); without it such a folder is refused.

    Raises:
        rapio.errors.FieldError: workers < 1, or `out_dir` is a regular file (and every
            refused `SynthConfig` field, when the config is built).
        ExistingSetError: `out_dir` holds a set and `overwrite` is False (nothing written).
    """
    if workers < 1:
        raise FieldError("run_generate", "workers", f"workers must be >= 1, got {workers}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FieldError("run_generate", "out", f"{out}: a regular file, not a folder")
    existing = set_files(out) if out.is_dir() else []
    if existing and not overwrite:
        raise ExistingSetError(out, existing)
    out.mkdir(parents=True, exist_ok=True)
    from preprocess.workers import sigterm_raises

    remove_stale_staging(out, STAGING_PREFIX)
    staging = make_staging_dir(out, STAGING_PREFIX)
    with sigterm_raises():  # `kill PID` cleans up as Ctrl-C does (preprocess.workers.Terminated)
        try:
            summary = _generate_into(config, staging, workers, show_progress)
            for path in set_files(out):  # the earlier set, config first (the completeness mark)
                path.unlink()
            moved = [p for p in sorted(staging.iterdir()) if p.name != CONFIG_NAME]
            for path in [*moved, staging / CONFIG_NAME]:
                path.replace(out / path.name)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    summary.out_dir = out
    summary.files = [out / p.name for p in summary.files]
    return summary


STAGING_PREFIX: Final[str] = ".synth-staging-"
"""Start of a run's hidden staging folder name (`rapio.atomic.make_staging_dir`)."""


def _generate_into(config: SynthConfig, out: Path, workers: int,
                   show_progress: bool) -> GenerateSummary:
    """Write the whole set into the (empty) folder ``out``.

    With ``workers`` > 1 the chunks run on the project's worker pool
    (`preprocess.workers.run_pool`, as `rap preprocess`): workers ignore Ctrl-C and die with
    the parent, and a worker that dies fails the run with the scenes it held named.
    """
    from preprocess.workers import PoolCallbacks, run_pool

    start = time.perf_counter()
    tasks = list(_tasks(config))
    with _progress(config.scenes, show_progress) as advance:
        writer = _SetWriter(config, out, tasks, advance)
        try:
            if workers > 1:
                run_pool([t for _, t in tasks], workers, _chunk_job,
                         PoolCallbacks(done=writer.add, failed=writer.failed,
                                       tick=lambda key, count: None))
            else:
                for key, (_, task) in enumerate(tasks):
                    writer.add(key, _chunk(task))
        finally:
            writer.close()  # an unfinished record file is dropped (the run's staging folder)
    labels, futures, paths, written = writer.labels, writer.futures, writer.paths, writer.written
    _write_labels(out / SCENES_NAME, labels)
    if config.resample:
        from preprocess.shards.futures import write_futures

        write_futures(out / FUTURES_NAME, futures, config.resample, config.seed)
    wall = time.perf_counter() - start
    atomic_write_json(
        out / CONFIG_NAME,
        {**config.to_dict(), "workers": workers, "wall_s": round(wall, 2)},
        indent=2,
    )
    return GenerateSummary(out, paths, config.scenes, written, wall, workers)


class GenerationFailedError(RuntimeError):
    """A chunk of scenes could not be generated (its worker died or raised).

    Attributes:
        first_scene, last_scene: the scene indices the chunk held.
        file: the record file they belong to.
    """

    def __init__(self, first_scene: int, last_scene: int, file: str, why: str) -> None:
        self.first_scene, self.last_scene, self.file = first_scene, last_scene, file
        super().__init__(f"scenes {first_scene}..{last_scene} of {file}: {why}")


def _chunk_job(task: tuple[SynthConfig, list[int]], on_scenario: Any = None) -> Any:
    """`run_pool` job: one chunk (the pool's progress callback is not used)."""
    return _chunk(task)


class _SetWriter:
    """Writes chunk results in task order, each record file whole (atomically), as they come.

    Results may arrive out of order (several workers); those ahead of the next one wait in
    ``pending``, so the files do not depend on the number of workers.
    """

    def __init__(self, config: SynthConfig, out: Path,
                 tasks: list[tuple[int, tuple[SynthConfig, list[int]]]], advance: Any) -> None:
        self.config, self.out, self.tasks, self.advance = config, out, tasks, advance
        self.last_of_file = {f: key for key, (f, _) in enumerate(tasks)}
        self.pending: dict[int, Any] = {}
        self.next_key = 0
        self.labels: list[dict[str, Any]] = []
        self.futures: list[dict[str, Any]] = []
        self.paths: list[Path] = []
        self.written = 0
        self._file: contextlib.ExitStack | None = None
        self._fh: Any = None

    def add(self, key: int, result: Any) -> None:
        """Take chunk ``key``'s result; write every chunk that is now next in order."""
        self.pending[key] = result
        while self.next_key in self.pending:
            self._write(self.next_key, self.pending.pop(self.next_key))
            self.next_key += 1

    def failed(self, key: int, why: str) -> None:
        """Stop the run: raised inside the pool, which then stops its workers."""
        f, (_, indices) = self.tasks[key]
        raise GenerationFailedError(indices[0], indices[-1], self.config.file_name(f), why)

    def close(self) -> None:
        """Close a record file left open by an interrupted run (its temporary is dropped)."""
        if self._fh is not None:
            self._fh.close()
            self._fh = self._file = None

    def _write(self, key: int, result: Any) -> None:
        from preprocess.womd.tfrecord import encode_record

        f = self.tasks[key][0]
        path = self.out / self.config.file_name(f)
        if self._fh is None:
            self._file = contextlib.ExitStack()
            tmp = self._file.enter_context(atomic_path(path))
            self._fh = self._file.enter_context(open(tmp, "wb"))
        records, rows, frows = result
        for row in rows:  # where each scene's record lies
            row["file"] = path.name
            row["record_index"] = row["index"] - self.config.file_scenes(f).start
        for data in records:
            framed = encode_record(data)
            self._fh.write(framed)
            self.written += len(framed)
        self.labels += rows
        self.futures += frows
        self.advance(len(rows))
        if key == self.last_of_file[f]:  # the file is whole: rename it into place
            assert self._file is not None
            self._file.close()
            self._file = self._fh = None
            self.paths.append(path)


def _write_labels(path: Path, rows: list[dict[str, Any]]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pylist(rows)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")


class _progress:
    """A rich progress bar over scenes (a no-op when disabled)."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.enabled = total, enabled
        self._bar: Any = None

    def __enter__(self) -> Any:
        if not self.enabled:
            return lambda n: None
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._bar = Progress(
            TextColumn("synth"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("scenes"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            transient=False,
        )
        self._bar.__enter__()
        task = self._bar.add_task("synth", total=self.total)
        return lambda n: self._bar.advance(task, n)

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)


def read_labels(out_dir: str | Path) -> list[dict[str, Any]]:
    """Rows of `scenes.parquet` (situation decoded from JSON)."""
    import pyarrow.parquet as pq

    rows = pq.read_table(Path(out_dir) / SCENES_NAME).to_pylist()
    for row in rows:
        row["situation"] = json.loads(row["situation"])
    return rows
