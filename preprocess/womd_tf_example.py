"""WOMD tf.Example records <-> `Scenario`.

Layout (DESIGN.md section 4): A agent slots (128 in WOMD) with `state/{past,current,future}/*`
of shapes (A, 10), (A, 1), (A, 80) agent-major; roadgraph samples `roadgraph_samples/*` of
N points (20000 or 30000: inferred, never assumed); traffic lights
`traffic_light_state/{past,current,future}/*` of shapes (T_part, S) step-major. Invalid
entries hold -1.

Decoding: the slot count A, the step split (past, current, future) and N are read off the
data. A slot whose `state/id` is -1 and that is invalid at every step is padding and dropped;
the other slots keep their order. Roadgraph samples that are valid are grouped into map
features by runs of equal `roadgraph_samples/id` (type from the run's first sample, the
`dir` vectors are not kept). Timestamps come from `state/*/timestamp_micros` (the largest
value over slots per step; invalid entries are -1), else from
`traffic_light_state/*/timestamp_micros`.

Packed float and int64 lists are read through the protobuf repeated containers with
np.asarray, which copies the C array in one go (about 25 us for 60000 floats).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Final

import numpy as np
from google.protobuf.message import DecodeError

from preprocess import womd_proto
from preprocess.errors import NotWomdError
from preprocess.scenario import (
    WOMD_NUM_STEPS,
    MapFeatures,
    MapType,
    Scenario,
    SourceFormat,
    Tracks,
    TrafficLights,
)
from preprocess.womd_checks import RecordPlace, check_scenario

PARTS: Final[tuple[str, ...]] = ("past", "current", "future")
STATE_FLOATS: Final[tuple[str, ...]] = (
    "x", "y", "z", "length", "width", "height", "bbox_yaw", "velocity_x", "velocity_y",
)  # fmt: skip
"""Per-step float fields decoded into Tracks (vel_yaw and speed follow from velocity)."""
REQUIRED_KEYS: Final[tuple[str, ...]] = (
    "scenario/id",
    "state/id",
    "state/type",
    "state/is_sdc",
    "state/tracks_to_predict",
    *(f"state/{part}/{name}" for part in PARTS for name in (*STATE_FLOATS, "valid")),
    "roadgraph_samples/xyz",
    "roadgraph_samples/type",
    "roadgraph_samples/id",
    "roadgraph_samples/valid",
)
_KNOWN_MAP_CODES: Final[frozenset[int]] = frozenset(int(m) for m in MapType)
_NO_RUNS: Final[np.ndarray] = np.zeros(0, dtype=np.int64)


class _Features:
    """Typed access to the feature map of one parsed Example."""

    def __init__(self, features: Mapping[str, Any], place: RecordPlace) -> None:
        self.features = features
        self.place = place

    def floats(self, key: str) -> np.ndarray:
        return np.asarray(self._list(key, "float_list").value, dtype=np.float32)

    def ints(self, key: str) -> np.ndarray:
        return np.asarray(self._list(key, "int64_list").value, dtype=np.int64)

    def has(self, key: str) -> bool:
        return key in self.features

    def _list(self, key: str, kind: str) -> Any:
        feature = self.features[key]
        have = feature.WhichOneof("kind")
        if have != kind:
            raise self.place.invalid(f"feature {key!r} holds {have}, expected {kind}")
        return getattr(feature, kind)


def parse_example(data: bytes, place: RecordPlace) -> Any:
    """Parse `data` as a tf.Example holding a WOMD scenario.

    Raises:
        NotWomdError: not a protobuf message, or a tf.Example without the WOMD keys.
    """
    try:
        example = womd_proto.Example.FromString(data)
    except DecodeError as exc:
        raise NotWomdError(
            place.path, f"not a tf.Example ({exc})", place.index, place.offset
        ) from exc
    features = example.features.feature
    missing = [key for key in REQUIRED_KEYS if key not in features]
    if missing:
        what = "has no features" if len(features) == 0 else f"lacks {len(missing)} WOMD keys"
        raise NotWomdError(
            place.path,
            f"not a WOMD tf.Example: the record {what} (e.g. {missing[0]!r})",
            place.index,
            place.offset,
        )
    return example


def is_tf_example_record(data: bytes) -> bool:
    """Whether `data` is a tf.Example with the WOMD keys (format detection)."""
    try:
        parse_example(data, RecordPlace("<bytes>", None, None))
    except NotWomdError:
        return False
    return True


def parse_only(data: bytes) -> None:
    """Plain protobuf parse of the whole record: the benchmark baseline."""
    womd_proto.Example.FromString(data)


def decode_tf_example(
    data: bytes, place: RecordPlace, num_steps: int | None = WOMD_NUM_STEPS
) -> Scenario:
    """Decode one WOMD tf.Example record into a `Scenario`.

    Raises:
        NotWomdError: not a WOMD tf.Example.
        InvalidScenarioError: inconsistent shapes, no sdc, or what `check_scenario` rejects.
    """
    feats = _Features(parse_example(data, place).features.feature, place)
    slot_ids = feats.floats("state/id")
    num_slots = int(slot_ids.shape[0])
    if num_slots == 0:
        raise NotWomdError(place.path, "tf.Example has no agent slots", place.index, place.offset)
    steps_per_part = [_steps_of(feats, part, num_slots) for part in PARTS]
    # (A, T) per field: the parts are agent-major, concatenated along time.
    cols = {
        name: np.concatenate(
            [feats.floats(f"state/{part}/{name}").reshape(num_slots, -1) for part in PARTS], axis=1
        )
        for name in STATE_FLOATS
    }
    valid = (
        np.concatenate(
            [feats.ints(f"state/{part}/valid").reshape(num_slots, -1) for part in PARTS], axis=1
        )
        > 0
    )
    keep = ~((slot_ids == -1) & ~valid.any(axis=1))
    slot_index = np.flatnonzero(keep)
    new_index = np.cumsum(keep) - 1  # slot -> kept-track index
    ids = slot_ids[keep].astype(np.int64)
    tracks = Tracks(
        ids=ids,
        types=feats.floats("state/type")[keep].astype(np.int8),
        xyz_m=np.stack([cols["x"], cols["y"], cols["z"]], axis=-1)[keep].astype(np.float64),
        size_m=np.stack([cols["length"], cols["width"], cols["height"]], axis=-1)[keep],
        heading_rad=cols["bbox_yaw"][keep],
        velocity_mps=np.stack([cols["velocity_x"], cols["velocity_y"]], axis=-1)[keep],
        valid=valid[keep],
    )
    sdc_slots = np.flatnonzero(feats.ints("state/is_sdc") > 0)
    if sdc_slots.size != 1 or not keep[sdc_slots[0]]:
        raise place.invalid(
            f"expected one valid state/is_sdc slot, found slots {sdc_slots.tolist()}"
        )
    ttp_slots = np.flatnonzero((feats.ints("state/tracks_to_predict") > 0) & keep)
    ooi_slots = (
        np.flatnonzero((feats.ints("state/objects_of_interest") > 0) & keep)
        if feats.has("state/objects_of_interest")
        else np.zeros(0, dtype=np.int64)
    )
    extras: dict[str, object] = {"slot_index": slot_index}
    if feats.has("state/difficulty_level"):
        extras["difficulty"] = feats.ints("state/difficulty_level")[ttp_slots]
    scenario = Scenario(
        scenario_id=_scenario_id(feats),
        timestamps_s=_timestamps(feats, num_slots, steps_per_part),
        current_time_index=steps_per_part[0],
        sdc_index=int(new_index[sdc_slots[0]]),
        objects_of_interest=ids[new_index[ooi_slots]],
        tracks_to_predict=new_index[ttp_slots].astype(np.int64),
        tracks=tracks,
        map=_roadgraph(feats),
        traffic_lights=_traffic_lights(feats, steps_per_part),
        source=SourceFormat.TF_EXAMPLE,
        extras=extras,
    )
    check_scenario(scenario, place, num_steps)
    return scenario


def _steps_of(feats: _Features, part: str, num_slots: int) -> int:
    size = len(feats.features[f"state/{part}/x"].float_list.value)
    if size % num_slots:
        raise feats.place.invalid(
            f"state/{part}/x has {size} values, not a multiple of {num_slots} agent slots"
        )
    steps = size // num_slots
    for name in (*STATE_FLOATS, "valid"):
        key = f"state/{part}/{name}"
        feature = feats.features[key]
        kind = feature.WhichOneof("kind")
        got = len(getattr(feature, kind).value) if kind else 0
        if got != size:
            raise feats.place.invalid(f"{key} has {got} values, state/{part}/x has {size}")
    return steps


def _scenario_id(feats: _Features) -> str:
    values = feats._list("scenario/id", "bytes_list").value
    if len(values) != 1:
        raise feats.place.invalid(f"scenario/id holds {len(values)} values, expected 1")
    return bytes(values[0]).decode("utf-8", errors="replace")


def _timestamps(feats: _Features, num_slots: int, steps_per_part: list[int]) -> np.ndarray:
    parts = []
    for part, steps in zip(PARTS, steps_per_part, strict=True):
        key = f"state/{part}/timestamp_micros"
        micros = np.full(steps, -1, dtype=np.int64)
        if feats.has(key):
            micros = feats.ints(key).reshape(num_slots, steps).max(axis=0, initial=-1)
        tl_key = f"traffic_light_state/{part}/timestamp_micros"
        if (micros < 0).any() and feats.has(tl_key):
            tl_micros = feats.ints(tl_key)
            if tl_micros.shape == (steps,):
                micros = np.where(micros < 0, tl_micros, micros)
        parts.append(micros)
    micros = np.concatenate(parts)
    if (micros < 0).any():
        raise feats.place.invalid(
            f"no timestamp for steps {np.flatnonzero(micros < 0).tolist()} "
            "(no valid state/*/timestamp_micros nor traffic_light_state/*/timestamp_micros)"
        )
    return micros.astype(np.float64) * 1e-6


def _roadgraph(feats: _Features) -> MapFeatures:
    xyz = feats.floats("roadgraph_samples/xyz")
    valid = feats.ints("roadgraph_samples/valid")
    num = int(valid.shape[0])
    if xyz.shape[0] != 3 * num:
        raise feats.place.invalid(
            f"roadgraph_samples/xyz has {xyz.shape[0]} values for {num} samples (expected 3 each)"
        )
    sample_ids = feats.ints("roadgraph_samples/id")
    sample_types = feats.ints("roadgraph_samples/type")
    if sample_ids.shape[0] != num or sample_types.shape[0] != num:
        raise feats.place.invalid(
            f"roadgraph_samples id/type/valid lengths differ: "
            f"{sample_ids.shape[0]}/{sample_types.shape[0]}/{num}"
        )
    keep = valid > 0
    points = xyz.reshape(num, 3)[keep].astype(np.float64)
    run_ids = sample_ids[keep]
    starts = np.flatnonzero(np.r_[True, run_ids[1:] != run_ids[:-1]]) if run_ids.size else _NO_RUNS
    types = sample_types[keep][starts]
    types = np.where(np.isin(types, list(_KNOWN_MAP_CODES)), types, int(MapType.UNKNOWN))
    return MapFeatures(
        ids=run_ids[starts].astype(np.int64),
        types=types.astype(np.int8),
        point_offsets=np.r_[starts, run_ids.size].astype(np.int64),
        points_m=points,
    )


def _traffic_lights(feats: _Features, steps_per_part: list[int]) -> TrafficLights:
    steps = sum(steps_per_part)
    if not feats.has("traffic_light_state/current/state"):
        return TrafficLights(
            lane_ids=np.full((steps, 0), -1, np.int64),
            states=np.zeros((steps, 0), np.int8),
            stop_points_m=np.zeros((steps, 0, 3)),
            valid=np.zeros((steps, 0), bool),
        )
    slots = len(feats.features["traffic_light_state/current/state"].int64_list.value)
    slots //= max(steps_per_part[1], 1)

    def part_array(name: str, kind: str) -> np.ndarray:
        rows = []
        for part, part_steps in zip(PARTS, steps_per_part, strict=True):
            key = f"traffic_light_state/{part}/{name}"
            if not feats.has(key):  # a part without signals: every slot invalid
                rows.append(
                    np.full((part_steps, slots), -1, np.float32 if kind == "float" else np.int64)
                )
                continue
            values = feats.floats(key) if kind == "float" else feats.ints(key)
            if values.shape[0] != part_steps * slots:
                raise feats.place.invalid(
                    f"{key} has {values.shape[0]} values, expected {part_steps} x {slots}"
                )
            rows.append(values.reshape(part_steps, slots))
        return np.concatenate(rows, axis=0)

    valid = part_array("valid", "int") > 0
    lane_ids = np.where(valid, part_array("id", "int"), -1)
    states = np.where(valid, part_array("state", "int"), 0).astype(np.int8)
    stops = np.stack([part_array(n, "float") for n in ("x", "y", "z")], axis=-1)
    stops = np.where(valid[..., None], stops, 0.0).astype(np.float64)
    return TrafficLights(lane_ids=lane_ids, states=states, stop_points_m=stops, valid=valid)
