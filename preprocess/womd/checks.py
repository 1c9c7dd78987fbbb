"""Checks every decoded scenario passes, whichever format it came from.

A record that parses but is not WOMD is the decoders' job (`NotWomdError`); this module
checks the content of a decoded `Scenario`: step counts, indices in range, finite and sane
values. Each failure raises `InvalidScenarioError` naming the file, record and offset, and
the track, step or map feature at fault.

Sane values (docs/preprocess.md, "Bad values"): every coordinate, size, velocity and
heading of a valid track state, every map point, every valid traffic-light stop point and
every timestamp must be finite and within +-MAX_ABS_VALUE (1e7: metres, m/s, radians,
seconds). The bound rejects what the finite test alone lets through: a double that is
finite but overflows the float32 of the shards (1e39 would be stored as inf), and a point
so far away (a billion metres) that resampling its map feature would take gigabytes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Final

import numpy as np

from preprocess.errors import InvalidScenarioError
from preprocess.womd.scenario import (
    WOMD_NUM_STEPS,
    MapFeatures,
    ObjectType,
    Scenario,
    SignalState,
    Tracks,
)

MAX_ABS_VALUE: Final[float] = 1e7
"""Bound on |value| of every checked coordinate (m), size (m), velocity (m/s), heading (rad)
and timestamp (s). 1e7 m is more than the Earth's radius: no point of a real map frame lies
that far from its origin (WOMD coordinates are within about 1e5 m), and it is far below
the float32 limit (3.4e38) of the stored samples."""


class RecordPlace:
    """Where a record lies, for error messages: file, record index, byte offset."""

    __slots__ = ("path", "index", "offset")

    def __init__(self, path: str | Path, index: int | None, offset: int | None) -> None:
        self.path = Path(path)
        self.index = index
        self.offset = offset

    def invalid(self, reason: str) -> InvalidScenarioError:
        """Build an `InvalidScenarioError` at this place."""
        return InvalidScenarioError(self.path, reason, self.index, self.offset)


def check_scenario(
    scenario: Scenario, place: RecordPlace, num_steps: int | None = WOMD_NUM_STEPS
) -> None:
    """Raise `InvalidScenarioError` unless `scenario` is usable.

    Args:
        scenario: the decoded scenario.
        place: where the record lies (for the message).
        num_steps: required number of steps T (91 in WOMD), or None to accept any T >= 1.

    Raises:
        InvalidScenarioError: wrong number of steps, an index out of range, or a value that
            is not finite or beyond +-MAX_ABS_VALUE in a timestamp, a valid track state, a
            map point or a valid traffic-light stop point.
    """
    tracks = scenario.tracks
    num_tracks, steps = tracks.valid.shape
    if scenario.timestamps_s.shape != (steps,):
        raise place.invalid(
            f"{scenario.timestamps_s.shape[0]} timestamps but tracks have {steps} steps"
        )
    if num_steps is not None and steps != num_steps:
        raise place.invalid(f"scenario has {steps} steps, WOMD scenarios have {num_steps}")
    if not 0 <= scenario.current_time_index < steps:
        raise place.invalid(f"current_time_index {scenario.current_time_index} not in [0, {steps})")
    if not 0 <= scenario.sdc_index < num_tracks:
        raise place.invalid(f"sdc_track_index {scenario.sdc_index} not in [0, {num_tracks})")
    ttp = scenario.tracks_to_predict
    if ttp.size and (ttp.min() < 0 or ttp.max() >= num_tracks):
        raise place.invalid(f"tracks_to_predict {ttp.tolist()} not all in [0, {num_tracks})")
    times = scenario.timestamps_s
    if not _all_sane(times):
        step = int(np.flatnonzero(~_sane(times))[0])
        raise place.invalid(
            f"timestamp {float(times[step]):.6g} s of step {step} {_why(times[step])}"
        )
    bad_state = find_bad_state(scenario.tracks)
    if bad_state is not None:
        track, step, name, value = bad_state
        finite = bool(np.isfinite(value))
        what = f"value {value:.6g} of {name}" if finite else "non-finite value"
        raise place.invalid(
            f"{what} in valid state of track id {int(scenario.tracks.ids[track])} "
            f"(track {track}) at step {step}" + (f": beyond +-{MAX_ABS_VALUE:.0e}" * finite)
        )
    bad_point = find_bad_map_point(scenario.map)
    if bad_point is not None:
        feature, point, value = bad_point
        finite = bool(np.isfinite(value))
        what = f"coordinate {value:.6g}" if finite else "non-finite coordinate"
        raise place.invalid(
            f"{what} in map feature id {int(scenario.map.ids[feature])} "
            f"(feature {feature}, point {point})" + (f": beyond +-{MAX_ABS_VALUE:.0e} m" * finite)
        )
    stops = scenario.traffic_lights.stop_points_m
    if not _all_sane(stops):
        bad_stop = scenario.traffic_lights.valid & ~_sane(stops).all(axis=-1)
        if bad_stop.any():
            step, slot = (int(v[0]) for v in np.nonzero(bad_stop))
            value = stops[step, slot][~_sane(stops[step, slot])][0]
            kind = "non-finite" if not np.isfinite(value) else f"absurd ({value:.6g} m)"
            raise place.invalid(f"{kind} traffic-light stop point at step {step}, slot {slot}")


def _sane(values: np.ndarray) -> np.ndarray:
    """Element-wise: finite and within +-MAX_ABS_VALUE (False for NaN)."""
    with np.errstate(invalid="ignore"):
        return np.abs(values) <= MAX_ABS_VALUE


def _all_sane(values: np.ndarray) -> bool:
    """Tell whether every value is finite and within +-MAX_ABS_VALUE, in two reductions.

    NaN propagates through max and min and fails both comparisons; inf fails one.
    """
    if values.size == 0:
        return True
    return bool(values.max() <= MAX_ABS_VALUE and values.min() >= -MAX_ABS_VALUE)


def _why(value: float) -> str:
    return "is not finite" if not np.isfinite(value) else f"is beyond +-{MAX_ABS_VALUE:.0e}"


_STATE_FIELDS: Final[tuple[tuple[str, str, int | None], ...]] = (
    ("xyz_m", "center_x", 0), ("xyz_m", "center_y", 1), ("xyz_m", "center_z", 2),
    ("size_m", "length", 0), ("size_m", "width", 1), ("size_m", "height", 2),
    ("heading_rad", "heading", None),
    ("velocity_mps", "velocity_x", 0), ("velocity_mps", "velocity_y", 1),
)  # fmt: skip
"""(Tracks attribute, proto field name, component) of every checked state value."""


def find_bad_state(tracks: Tracks) -> tuple[int, int, str, float] | None:
    """First valid state with a value not finite or beyond +-MAX_ABS_VALUE, if any.

    Returns:
        (track index, step, proto field name, the value), in track and step order, or None.
        Invalid states may hold anything (WOMD pads them with -1 or NaN).
    """
    arrays = (tracks.xyz_m, tracks.size_m, tracks.heading_rad, tracks.velocity_mps)
    # Flat reductions first: numpy reduces over a length-3 last axis ~50x slower.
    if all(_all_sane(a) for a in arrays):
        return None
    sane = (
        _sane(tracks.xyz_m).all(axis=-1)
        & _sane(tracks.size_m).all(axis=-1)
        & _sane(tracks.heading_rad)
        & _sane(tracks.velocity_mps).all(axis=-1)
    )
    bad = tracks.valid & ~sane
    if not bad.any():
        return None
    track, step = (int(v[0]) for v in np.nonzero(bad))
    for attr, name, comp in _STATE_FIELDS:
        value = getattr(tracks, attr)[track, step]
        value = float(value if comp is None else value[comp])
        if not abs(value) <= MAX_ABS_VALUE:
            return track, step, name, value
    raise AssertionError("unreachable: a bad state has a bad field")  # pragma: no cover


def find_bad_map_point(map_features: MapFeatures) -> tuple[int, int, float] | None:
    """First map point with a coordinate not finite or beyond +-MAX_ABS_VALUE, if any.

    Returns:
        (feature index, point index within the feature, the coordinate), or None.
    """
    points = map_features.points_m
    if _all_sane(points):
        return None
    point = int(np.flatnonzero(~_sane(points).all(axis=1))[0])
    feature = int(np.searchsorted(map_features.point_offsets, point, side="right") - 1)
    row = points[point]
    value = float(row[~_sane(row)][0])
    return feature, point - int(map_features.point_offsets[feature]), value


_MAX_OBJECT_TYPE = max(int(t) for t in ObjectType)
_MAX_SIGNAL_STATE = max(int(s) for s in SignalState)


def object_type_codes(values: np.ndarray, ids: np.ndarray, place: RecordPlace) -> np.ndarray:
    """Convert to (A,) int8 ObjectType codes; InvalidScenarioError for other codes."""
    values = np.asarray(values)
    bad = (values < 0) | (values > _MAX_OBJECT_TYPE)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise place.invalid(
            f"track id {int(ids[i])} (track {i}) has object_type {values[i]}, "
            f"not an ObjectType code (0-{_MAX_OBJECT_TYPE})"
        )
    return values.astype(np.int8)


def signal_state_codes(values: np.ndarray, valid: np.ndarray, place: RecordPlace) -> np.ndarray:
    """Convert to (T, S) int8 SignalState codes (0 where not valid); error for others."""
    values = np.where(valid, np.asarray(values), 0)
    bad = (values < 0) | (values > _MAX_SIGNAL_STATE)
    if bad.any():
        step, slot = (int(v[0]) for v in np.nonzero(bad))
        raise place.invalid(
            f"traffic-light state {values[step, slot]} at step {step}, slot {slot} is not a "
            f"SignalState code (0-{_MAX_SIGNAL_STATE})"
        )
    return values.astype(np.int8)
