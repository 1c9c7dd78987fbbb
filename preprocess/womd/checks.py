"""Checks every decoded scenario passes, whichever format it came from.

A record that parses but is not WOMD is the decoders' job (`NotWomdError`); this module
checks the content of a decoded `Scenario`: step counts, indices in range, finite
coordinates. Each failure raises `InvalidScenarioError` naming the file, record and offset,
and the track, step or map feature at fault.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from preprocess.errors import InvalidScenarioError
from preprocess.womd.scenario import WOMD_NUM_STEPS, ObjectType, Scenario, SignalState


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
        InvalidScenarioError: wrong number of steps, an index out of range, or a NaN/inf
            coordinate in a valid track state or in a map point.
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
    _check_finite_states(scenario, place)
    points = scenario.map.points_m
    if points.size and not _all_finite(points):
        point = int(np.flatnonzero(~np.isfinite(points).all(axis=1))[0])
        feature = int(np.searchsorted(scenario.map.point_offsets, point, side="right") - 1)
        raise place.invalid(
            f"non-finite coordinate in map feature id {int(scenario.map.ids[feature])} "
            f"(feature {feature}, point {point - int(scenario.map.point_offsets[feature])})"
        )
    stops = scenario.traffic_lights.stop_points_m
    bad_stop = scenario.traffic_lights.valid & ~np.isfinite(stops).all(axis=-1)
    if bad_stop.any():
        step, slot = (int(v[0]) for v in np.nonzero(bad_stop))
        raise place.invalid(f"non-finite traffic-light stop point at step {step}, slot {slot}")


def _all_finite(values: np.ndarray) -> bool:
    """Tell whether every value is finite, in one pass when it is.

    A finite sum proves it (inf and NaN propagate through a sum); only an infinite or NaN
    sum needs the element-wise test.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        if np.isfinite(values.sum(dtype=np.float64)):
            return True
    return bool(np.isfinite(values).all())


def _check_finite_states(scenario: Scenario, place: RecordPlace) -> None:
    tracks = scenario.tracks
    arrays = (tracks.xyz_m, tracks.size_m, tracks.heading_rad, tracks.velocity_mps)
    # Flat reductions first: numpy reduces over a length-3 last axis ~50x slower.
    if all(_all_finite(a) for a in arrays):
        return
    finite = (
        np.isfinite(tracks.xyz_m).all(axis=-1)
        & np.isfinite(tracks.size_m).all(axis=-1)
        & np.isfinite(tracks.heading_rad)
        & np.isfinite(tracks.velocity_mps).all(axis=-1)
    )
    bad = tracks.valid & ~finite
    if bad.any():
        track, step = (int(v[0]) for v in np.nonzero(bad))
        raise place.invalid(
            f"non-finite value in valid state of track id {int(tracks.ids[track])} "
            f"(track {track}) at step {step}"
        )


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
