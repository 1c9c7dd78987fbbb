"""Preprocessing configuration: what a sample holds and how bad input is treated.

The config is saved (as JSON, with its hash) in every shard's metadata and in the manifest, so
a shard can always be traced back to the settings that made it, and a re-run can tell whether
an existing shard was made with the same settings.
"""

from __future__ import annotations

import enum
import hashlib
import json
from dataclasses import asdict, dataclass, fields
from typing import Any, Final

# Reference neighbour selection (docs/design.md section 5): up to 50, moving within 50 m,
# static within 30 m.
DEFAULT_MAX_NEIGHBOURS: Final[int] = 50
DEFAULT_MOVING_RADIUS_M: Final[float] = 50.0
DEFAULT_STATIC_RADIUS_M: Final[float] = 30.0


class PairMode(str, enum.Enum):
    """Which (ego, predicted agent) pairs a scenario yields.

    INTERACTIVE: scenarios with exactly two objects_of_interest, one sample per pair (the paper's
    WOMD setting, section 5.4); both role assignments are recoverable at load time.
    SDC: the self-driving car is the ego and each tracks_to_predict agent is the predicted agent,
    so the regular (non-interactive) splits are usable too.
    """

    INTERACTIVE = "interactive"
    SDC = "sdc"


class OnError(str, enum.Enum):
    """What a bad record (not WOMD, NaN coordinates...) does to its file.

    FAIL: the file fails as a whole: no shard is written for it, the error (file, record, byte
    offset) is reported, the run carries on with the other files and exits non-zero. Nothing is
    dropped silently, and because a re-run skips complete shards only the bad file is redone.
    SKIP: the bad record is skipped and counted (with its location in the manifest); the rest
    of the file is written.
    A broken framing (truncated file, CRC mismatch) fails the file in both modes: the rest of
    the file cannot be read reliably.
    """

    FAIL = "fail"
    SKIP = "skip"


class FormatChoice(str, enum.Enum):
    """`--format` of `rap preprocess`: detect per file, or force one `SourceFormat`."""

    AUTO = "auto"
    SCENARIO = "scenario"
    TF_EXAMPLE = "tf_example"


@dataclass(frozen=True)
class PreprocessConfig:
    """Settings of `rap preprocess`. Validated on construction; hashed for the shard metadata.

    Attributes:
        pairs: which pairs become samples (see `PairMode`).
        on_error: what a bad record does (see `OnError`).
        max_neighbours: neighbours kept per sample besides the pair (nearest first).
        moving_radius_m: a moving neighbour is kept within this distance of the pair.
        static_radius_m: a static neighbour is kept within this distance of the pair.
        static_speed_mps: an agent slower than this at the current step counts as static.
        chunk_points: points per map chunk.
        chunk_spacing_m: spacing of the resampled polyline points, metres.
        max_map_chunks: M, the nearest map chunks kept per sample.
        map_radius_m: chunks farther than this from both agents of the pair are dropped.
        row_group_size: samples per Parquet row group (bounds a worker's memory).
        compression_level: zstd level.
        byte_stream_split: BYTE_STREAM_SPLIT encoding on float columns.
    """

    pairs: PairMode = PairMode.INTERACTIVE
    on_error: OnError = OnError.FAIL
    max_neighbours: int = DEFAULT_MAX_NEIGHBOURS
    moving_radius_m: float = DEFAULT_MOVING_RADIUS_M
    static_radius_m: float = DEFAULT_STATIC_RADIUS_M
    static_speed_mps: float = 0.5
    chunk_points: int = 20
    chunk_spacing_m: float = 1.0
    max_map_chunks: int = 128
    map_radius_m: float = 80.0
    row_group_size: int = 64
    compression_level: int = 3
    byte_stream_split: bool = True

    def __post_init__(self) -> None:
        # Accept plain strings (from JSON or the CLI) for the enums.
        object.__setattr__(self, "pairs", _as_enum(PairMode, "pairs", self.pairs))
        object.__setattr__(self, "on_error", _as_enum(OnError, "on_error", self.on_error))
        for name in ("max_neighbours", "row_group_size", "compression_level"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < (0 if name == "max_neighbours" else 1):
                raise ValueError(
                    f"PreprocessConfig.{name} must be a positive integer, got {value!r}"
                )
        if not isinstance(self.chunk_points, int) or self.chunk_points < 2:
            raise ValueError(
                f"PreprocessConfig.chunk_points must be an integer >= 2, got {self.chunk_points!r}"
            )
        if not isinstance(self.max_map_chunks, int) or self.max_map_chunks < 1:
            raise ValueError(
                "PreprocessConfig.max_map_chunks must be a positive integer, "
                f"got {self.max_map_chunks!r}"
            )
        for name in ("moving_radius_m", "static_radius_m", "chunk_spacing_m", "map_radius_m"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not value > 0:
                raise ValueError(f"PreprocessConfig.{name} must be > 0, got {value!r}")
        if not isinstance(self.static_speed_mps, (int, float)) or self.static_speed_mps < 0:
            raise ValueError(
                f"PreprocessConfig.static_speed_mps must be >= 0, got {self.static_speed_mps!r}"
            )

    @property
    def max_agents(self) -> int:
        """Agent rows per sample: the pair plus the neighbours."""
        return 2 + self.max_neighbours

    def sample_fields(self) -> dict[str, Any]:
        """Return the fields that change what a sample contains (the hash covers these only).

        `on_error`, `row_group_size`, `compression_level` and `byte_stream_split` change how
        bad records are handled or how bytes are laid out, not the samples themselves.
        """
        keep = {
            "pairs",
            "max_neighbours",
            "moving_radius_m",
            "static_radius_m",
            "static_speed_mps",
            "chunk_points",
            "chunk_spacing_m",
            "max_map_chunks",
            "map_radius_m",
        }
        return {k: v for k, v in self.to_dict().items() if k in keep}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (enums as their string values)."""
        out = asdict(self)
        out["pairs"] = self.pairs.value
        out["on_error"] = self.on_error.value
        return out

    def to_json(self) -> str:
        """Canonical JSON (sorted keys), as stored in the shard metadata."""
        return json.dumps(self.to_dict(), sort_keys=True)

    @property
    def hash(self) -> str:
        """16 hex digits of the sha256 of the sample-defining fields (canonical JSON)."""
        blob = json.dumps(self.sample_fields(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PreprocessConfig:
        """Rebuild from `to_dict` output; unknown keys are an error naming them."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"PreprocessConfig: unknown fields {unknown}")
        return cls(**data)


def _as_enum(enum_cls: type[enum.Enum], name: str, value: object) -> Any:
    if isinstance(value, enum_cls):
        return value
    try:
        return enum_cls(value)
    except ValueError:
        choices = ", ".join(str(m.value) for m in enum_cls)
        raise ValueError(
            f"PreprocessConfig.{name} must be one of {choices}, got {value!r}"
        ) from None
