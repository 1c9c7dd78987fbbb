"""WOMD tf.Example records <-> `Scenario`.

Layout (docs/formats.md): A agent slots (128 in WOMD) with `state/{past,current,future}/*`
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

import math
from collections.abc import Mapping
from typing import Any, Final

import numpy as np
from google.protobuf.message import DecodeError

from preprocess.errors import NotWomdError
from preprocess.womd import proto as womd_proto
from preprocess.womd.checks import (
    RecordPlace,
    check_scenario,
    object_type_codes,
    signal_state_codes,
)
from preprocess.womd.scenario import (
    WOMD_NUM_STEPS,
    MapFeatures,
    MapType,
    Scenario,
    SourceFormat,
    Tracks,
    TrafficLights,
)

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
_KNOWN_CODE_TABLE: Final[np.ndarray] = np.isin(np.arange(64), [int(m) for m in MapType])
"""code -> whether it is a MapType (codes outside the table are unknown)."""
_NO_RUNS: Final[np.ndarray] = np.zeros(0, dtype=np.int64)


class _Features:
    """Typed access to the feature map of one parsed Example."""

    def __init__(self, features: Mapping[str, Any], place: RecordPlace) -> None:
        self.features = features
        self.place = place

    def floats(self, key: str, size: int | None = None) -> np.ndarray:
        return self._sized(key, np.asarray(self._list(key, "float_list").value, np.float32), size)

    def ints(self, key: str, size: int | None = None) -> np.ndarray:
        return self._sized(key, np.asarray(self._list(key, "int64_list").value, np.int64), size)

    def _sized(self, key: str, values: np.ndarray, size: int | None) -> np.ndarray:
        if size is not None and values.shape[0] != size:
            raise self.place.invalid(f"{key} has {values.shape[0]} values, expected {size}")
        return values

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
    pick = slice(None) if keep.all() else keep  # no copies when every slot is an agent
    tracks = Tracks(
        ids=ids,
        types=_object_types(feats.floats("state/type", num_slots)[pick], ids, place),
        xyz_m=np.stack(
            [cols["x"][pick], cols["y"][pick], cols["z"][pick]], axis=-1, dtype=np.float64
        ),
        size_m=np.stack([cols[n][pick] for n in ("length", "width", "height")], axis=-1),
        heading_rad=cols["bbox_yaw"][pick],
        velocity_mps=np.stack([cols["velocity_x"][pick], cols["velocity_y"][pick]], axis=-1),
        valid=valid[pick],
    )
    sdc_slots = np.flatnonzero(feats.ints("state/is_sdc", num_slots) > 0)
    if sdc_slots.size != 1 or not keep[sdc_slots[0]]:
        raise place.invalid(
            f"expected one valid state/is_sdc slot, found slots {sdc_slots.tolist()}"
        )
    ttp_slots = np.flatnonzero((feats.ints("state/tracks_to_predict", num_slots) > 0) & keep)
    ooi_slots = (
        np.flatnonzero((feats.ints("state/objects_of_interest", num_slots) > 0) & keep)
        if feats.has("state/objects_of_interest")
        else np.zeros(0, dtype=np.int64)
    )
    extras: dict[str, object] = {"slot_index": slot_index}
    if feats.has("state/difficulty_level"):
        extras["difficulty"] = feats.ints("state/difficulty_level", num_slots)[ttp_slots]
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


def _object_types(values: np.ndarray, ids: np.ndarray, place: RecordPlace) -> np.ndarray:
    """Convert the float `state/type` values to (A,) int8 ObjectType codes."""
    whole = np.isfinite(values) & (values == np.round(values))
    if not whole.all():
        i = int(np.flatnonzero(~whole)[0])
        raise place.invalid(f"track id {int(ids[i])} (track {i}) has state/type {values[i]}")
    return object_type_codes(values.astype(np.int64), ids, place)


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
            per_slot = feats.ints(key, num_slots * steps).reshape(num_slots, steps)
            micros = per_slot.max(axis=0, initial=-1)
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
    if keep.all():  # the real record: 20000 valid samples, no masking copies needed
        points, run_ids, run_types = (
            xyz.reshape(num, 3).astype(np.float64),
            sample_ids,
            sample_types,
        )
    else:
        points = xyz.reshape(num, 3)[keep].astype(np.float64)
        run_ids, run_types = sample_ids[keep], sample_types[keep]
    if run_ids.size:
        change = np.empty(run_ids.size, dtype=bool)
        change[0] = True
        np.not_equal(run_ids[1:], run_ids[:-1], out=change[1:])
        starts = np.flatnonzero(change)
    else:
        starts = _NO_RUNS
    types = run_types[starts]
    known = (types >= 0) & (types < _KNOWN_CODE_TABLE.size)
    known[known] = _KNOWN_CODE_TABLE[types[known]]
    return MapFeatures(
        ids=run_ids[starts],
        types=np.where(known, types, int(MapType.UNKNOWN)).astype(np.int8),
        point_offsets=np.append(starts, run_ids.size).astype(np.int64),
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
    states = signal_state_codes(part_array("state", "int"), valid, feats.place)
    stops = np.stack([part_array(n, "float") for n in ("x", "y", "z")], axis=-1)
    stops = np.where(valid[..., None], stops, 0.0).astype(np.float64)
    return TrafficLights(lane_ids=lane_ids, states=states, stop_points_m=stops, valid=valid)


def encode_tf_example(
    scenario: Scenario,
    agent_slots: int = 128,
    roadgraph_samples: int | None = None,
    signal_slots: int = 16,
) -> bytes:
    """Serialize a `Scenario` as a WOMD tf.Example (deterministic bytes).

    Args:
        scenario: the scenario (tracks, map, signals in world coordinates).
        agent_slots: A, agent slots (128 in WOMD); tracks fill the first slots in order.
        roadgraph_samples: N, roadgraph sample slots (20000 in WOMD), or None for exactly
            the map's points.
        signal_slots: S, traffic-light slots per step (16 in WOMD).

    Coordinates become float32; invalid entries and padding hold -1, as in WOMD. A map
    feature without points leaves no sample; `roadgraph_samples/dir` is the unit vector to a
    feature's next point (0 at its last point).

    Raises:
        ValueError: more tracks, map points or signals per step than slots.
    """
    tracks = scenario.tracks
    num, steps = tracks.valid.shape
    if num > agent_slots:
        raise ValueError(f"agent_slots={agent_slots} < {num} tracks")
    feats: dict[str, tuple[str, list[Any]]] = {}
    cti = scenario.current_time_index
    bounds = {"past": (0, cti), "current": (cti, cti + 1), "future": (cti + 1, steps)}
    valid = np.zeros((agent_slots, steps), dtype=bool)
    valid[:num] = tracks.valid
    speed, vel_yaw = _speed_and_yaw(tracks.velocity_mps)
    per_step = {
        "x": tracks.xyz_m[..., 0], "y": tracks.xyz_m[..., 1], "z": tracks.xyz_m[..., 2],
        "length": tracks.size_m[..., 0], "width": tracks.size_m[..., 1],
        "height": tracks.size_m[..., 2], "bbox_yaw": tracks.heading_rad,
        "velocity_x": tracks.velocity_mps[..., 0], "velocity_y": tracks.velocity_mps[..., 1],
        "vel_yaw": vel_yaw, "speed": speed,
    }  # fmt: skip
    micros = np.round(scenario.timestamps_s * 1e6).astype(np.int64)
    for part, (lo, hi) in bounds.items():
        for name, per_track in per_step.items():
            slots = np.full((agent_slots, steps), -1.0, dtype=np.float32)
            slots[:num] = per_track
            slots[~valid] = -1.0
            feats[f"state/{part}/{name}"] = ("float", slots[:, lo:hi].ravel().tolist())
        feats[f"state/{part}/valid"] = ("int", valid[:, lo:hi].astype(np.int64).ravel().tolist())
        stamps = np.where(valid, micros[None, :], -1)[:, lo:hi]
        feats[f"state/{part}/timestamp_micros"] = ("int", stamps.ravel().tolist())
    feats.update(_slot_columns(scenario, agent_slots))
    feats["scenario/id"] = ("bytes", [scenario.scenario_id.encode("utf-8")])
    feats.update(_roadgraph_features(scenario.map, roadgraph_samples))
    feats.update(_signal_features(scenario, bounds, micros, signal_slots))
    example = womd_proto.Example()
    fmap = example.features.feature
    for key, (kind, values) in feats.items():
        if kind == "float":
            fmap[key].float_list.value.extend(values)
        elif kind == "int":
            fmap[key].int64_list.value.extend(values)
        elif kind == "bytes":
            fmap[key].bytes_list.value.extend(values)
        else:
            raise ValueError(f"unknown feature kind {kind!r}")
    return bytes(example.SerializeToString(deterministic=True))


def _speed_and_yaw(velocity_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Compute (A, T) speed and velocity yaw, the same bits on every machine.

    numpy may dispatch transcendental functions to SIMD code that differs in the last bit
    between CPUs, which would make `rap fixtures check` fail elsewhere; the square root is
    exact IEEE arithmetic, atan2 comes from libm and is rounded to 1e-6 rad.
    """
    v = velocity_mps.astype(np.float64)
    speed = np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1])
    yaw = [
        round(math.atan2(y, x), 6)
        for x, y in zip(v[..., 0].ravel(), v[..., 1].ravel(), strict=True)
    ]
    return speed, np.asarray(yaw, dtype=np.float64).reshape(v.shape[:-1])


def _slot_columns(scenario: Scenario, agent_slots: int) -> dict[str, tuple[str, list[Any]]]:
    tracks = scenario.tracks
    num = tracks.ids.shape[0]

    def flags(indices: np.ndarray) -> list[int]:
        out = np.zeros(agent_slots, dtype=np.int64)
        out[indices] = 1
        return out.tolist()

    ids = np.full(agent_slots, -1.0, dtype=np.float32)
    ids[:num] = tracks.ids
    types = np.full(agent_slots, -1.0, dtype=np.float32)
    types[:num] = tracks.types
    difficulty = np.zeros(agent_slots, dtype=np.int64)
    levels = scenario.extras.get("difficulty")
    if levels is not None:
        difficulty[scenario.tracks_to_predict] = np.asarray(levels, dtype=np.int64)
    return {
        "state/id": ("float", ids.tolist()),
        "state/type": ("float", types.tolist()),
        "state/is_sdc": ("int", flags(np.asarray([scenario.sdc_index]))),
        "state/tracks_to_predict": ("int", flags(scenario.tracks_to_predict)),
        "state/objects_of_interest": (
            "int",
            flags(np.flatnonzero(np.isin(tracks.ids, scenario.objects_of_interest))),
        ),
        "state/difficulty_level": ("int", difficulty.tolist()),
    }


def _roadgraph_features(
    features: MapFeatures, samples: int | None
) -> dict[str, tuple[str, list[Any]]]:
    points = features.points_m.astype(np.float32)
    count = int(points.shape[0])
    samples = count if samples is None else samples
    if count > samples:
        raise ValueError(f"roadgraph_samples={samples} < {count} map points")
    owner = np.repeat(np.arange(features.num_features), np.diff(features.point_offsets))
    direction = np.zeros_like(points)
    if count > 1:
        same = owner[1:] == owner[:-1]
        step = points[1:] - points[:-1]
        norm = np.linalg.norm(step, axis=1, keepdims=True)
        with np.errstate(invalid="ignore"):  # a NaN point (a bad-input test) stays NaN
            unit = np.divide(step, norm, out=np.zeros_like(step), where=norm > 0)
        direction[:-1][same] = unit[same]

    def padded(values: np.ndarray, fill: float, dtype: type) -> np.ndarray:
        out: np.ndarray = np.full((samples, *values.shape[1:]), fill, dtype=dtype)
        out[:count] = values
        return out

    return {
        "roadgraph_samples/xyz": ("float", padded(points, -1.0, np.float32).ravel().tolist()),
        "roadgraph_samples/dir": ("float", padded(direction, -1.0, np.float32).ravel().tolist()),
        "roadgraph_samples/id": ("int", padded(features.ids[owner], -1, np.int64).tolist()),
        "roadgraph_samples/type": ("int", padded(features.types[owner], -1, np.int64).tolist()),
        "roadgraph_samples/valid": ("int", padded(np.ones(count), 0, np.int64).tolist()),
    }


def _signal_features(
    scenario: Scenario, bounds: dict[str, tuple[int, int]], micros: np.ndarray, slots: int
) -> dict[str, tuple[str, list[Any]]]:
    lights = scenario.traffic_lights
    steps = lights.valid.shape[0]
    shape = (steps, slots)
    lane = np.full(shape, -1, dtype=np.int64)
    state = np.full(shape, -1, dtype=np.int64)
    valid = np.zeros(shape, dtype=np.int64)
    xyz = np.full((*shape, 3), -1.0, dtype=np.float32)
    for t in range(steps):
        used = np.flatnonzero(lights.valid[t])
        if used.size > slots:
            raise ValueError(f"signal_slots={slots} < {used.size} signals at step {t}")
        k = used.size
        lane[t, :k] = lights.lane_ids[t, used]
        state[t, :k] = lights.states[t, used]
        valid[t, :k] = 1
        xyz[t, :k] = lights.stop_points_m[t, used]
    out: dict[str, tuple[str, list[Any]]] = {}
    for part, (lo, hi) in bounds.items():
        prefix = f"traffic_light_state/{part}"
        out[f"{prefix}/id"] = ("int", lane[lo:hi].ravel().tolist())
        out[f"{prefix}/state"] = ("int", state[lo:hi].ravel().tolist())
        out[f"{prefix}/valid"] = ("int", valid[lo:hi].ravel().tolist())
        for axis, name in enumerate("xyz"):
            out[f"{prefix}/{name}"] = ("float", xyz[lo:hi, :, axis].ravel().tolist())
        out[f"{prefix}/timestamp_micros"] = ("int", micros[lo:hi].tolist())
    return out
