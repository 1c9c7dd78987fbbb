"""Scenario-proto records <-> `Scenario`: decoders and the encoder.

`decode_scenario` takes the fast wire-level decoder (`preprocess.womd.scenario_fast`, about
3 ms for a real record) and falls back to the generic decoder, which reads the parsed
protobuf message attribute by attribute (20-30 ms), when a record's byte layout is not the
regular one the fast decoder handles. The generic decoder is also the reference the fast one
is tested against.

The map-type mapping lives in `preprocess.womd.map_types`, shared with the fast decoder.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

import numpy as np
from google.protobuf.message import DecodeError

from preprocess.errors import InvalidScenarioError, NotWomdError
from preprocess.womd import proto as womd_proto
from preprocess.womd.checks import (
    RecordPlace,
    check_scenario,
    object_type_codes,
    signal_state_codes,
)
from preprocess.womd.map_types import (
    FEATURE_KINDS,
    LANE_TYPE_TO_MAP,
    ROAD_EDGE_TYPE_TO_MAP,
    ROAD_LINE_TYPE_TO_MAP,
    map_type_of,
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
from preprocess.womd.scenario_fast import decode_scenario_fast
from preprocess.womd.wire import WireLayoutError


def parse_scenario_message(data: bytes, place: RecordPlace) -> Any:
    """Parse `data` as a Scenario proto.

    Raises:
        NotWomdError: the bytes are not a protobuf message, or have no tracks.
    """
    try:
        msg = womd_proto.Scenario.FromString(data)
    except DecodeError as exc:
        raise NotWomdError(
            place.path, f"not a WOMD Scenario proto ({exc})", place.index, place.offset
        ) from exc
    if len(msg.tracks) == 0:
        raise NotWomdError(
            place.path, "not a WOMD Scenario: the record has no tracks", place.index, place.offset
        )
    return msg


def decode_scenario_generic(
    data: bytes, place: RecordPlace, num_steps: int | None = WOMD_NUM_STEPS
) -> Scenario:
    """Decode one Scenario-proto record through the protobuf message (the reference path).

    Raises:
        NotWomdError: not a Scenario proto, or one without tracks.
        InvalidScenarioError: see `preprocess.womd.checks.check_scenario`.
    """
    msg = parse_scenario_message(data, place)
    steps = len(msg.timestamps_seconds)
    tracks = _tracks_generic(msg, steps, place)
    scenario = Scenario(
        scenario_id=msg.scenario_id,
        timestamps_s=np.asarray(msg.timestamps_seconds, dtype=np.float64),
        current_time_index=int(msg.current_time_index),
        sdc_index=int(msg.sdc_track_index),
        objects_of_interest=np.asarray(msg.objects_of_interest, dtype=np.int64),
        tracks_to_predict=np.asarray([p.track_index for p in msg.tracks_to_predict], np.int64),
        tracks=tracks,
        map=_map_generic(msg),
        traffic_lights=traffic_lights_from_messages(msg.dynamic_map_states, steps, place),
        source=SourceFormat.SCENARIO,
        extras={"difficulty": np.asarray([p.difficulty for p in msg.tracks_to_predict], np.int64)},
    )
    check_scenario(scenario, place, num_steps)
    return scenario


def decode_scenario(
    data: bytes, place: RecordPlace, num_steps: int | None = WOMD_NUM_STEPS
) -> Scenario:
    """Decode one Scenario-proto record (the entry point the reader calls).

    Raises:
        NotWomdError: not a Scenario proto, or one without tracks.
        InvalidScenarioError: see `preprocess.womd.checks.check_scenario`.
    """
    try:
        scenario = decode_scenario_fast(data, place)
    except (WireLayoutError, IndexError, ValueError, InvalidScenarioError):
        # Not the regular layout, not a Scenario at all, or bad content: the protobuf path
        # decodes it or names what is wrong with it, exactly as it would alone (a record
        # can be both corrupt and inconsistent; the generic path's verdict is the one given).
        return decode_scenario_generic(data, place, num_steps)
    check_scenario(scenario, place, num_steps)
    return scenario


def _tracks_generic(msg: Any, steps: int, place: RecordPlace) -> Tracks:
    num = len(msg.tracks)
    ids = np.asarray([t.id for t in msg.tracks], dtype=np.int64)
    cols = np.zeros((num, steps, 9), dtype=np.float64)
    valid = np.zeros((num, steps), dtype=bool)
    for i, track in enumerate(msg.tracks):
        states = track.states
        if len(states) != steps:
            raise place.invalid(
                f"track id {track.id} (track {i}) has {len(states)} states, "
                f"the scenario has {steps} timestamps"
            )
        cols[i] = [
            (s.center_x, s.center_y, s.center_z, s.length, s.width, s.height, s.heading,
             s.velocity_x, s.velocity_y)
            for s in states
        ]  # fmt: skip
        valid[i] = [s.valid for s in states]
    return Tracks(
        ids=ids,
        types=object_type_codes(np.asarray([t.object_type for t in msg.tracks]), ids, place),
        xyz_m=cols[..., 0:3].copy(),
        size_m=cols[..., 3:6].astype(np.float32),
        heading_rad=cols[..., 6].astype(np.float32),
        velocity_mps=cols[..., 7:9].astype(np.float32),
        valid=valid,
    )


def _map_generic(msg: Any) -> MapFeatures:
    ids, types, counts, points = [], [], [0], []
    for feature in msg.map_features:
        kind = feature.WhichOneof("feature_data") or ""
        ids.append(feature.id)
        if kind == "":
            types.append(MapType.UNKNOWN)
            counts.append(0)
            continue
        sub = getattr(feature, kind)
        types.append(map_type_of(kind, getattr(sub, "type", 0)))
        if kind == "stop_sign":
            pts = [(sub.position.x, sub.position.y, sub.position.z)]
        else:
            pts = [(p.x, p.y, p.z) for p in getattr(sub, FEATURE_KINDS[kind][0])]
        points.extend(pts)
        counts.append(len(pts))
    return MapFeatures(
        ids=np.asarray(ids, dtype=np.int64),
        types=np.asarray(types, dtype=np.int8),
        point_offsets=np.cumsum(counts, dtype=np.int64),
        points_m=np.asarray(points, dtype=np.float64).reshape(-1, 3),
    )


def traffic_lights_from_messages(
    dynamic_map_states: Any, steps: int, place: RecordPlace
) -> TrafficLights:
    """(T, S) traffic-light arrays from the DynamicMapState messages, S = most signals a step.

    Slots past a step's signals are padded: lane -1, state UNKNOWN, stop point 0, not valid.
    A record without dynamic_map_states gives S = 0.
    """
    if len(dynamic_map_states) not in (0, steps):
        raise place.invalid(
            f"{len(dynamic_map_states)} dynamic_map_states, the scenario has {steps} timestamps"
        )
    slots = max((len(d.lane_states) for d in dynamic_map_states), default=0)
    lane_ids = np.full((steps, slots), -1, dtype=np.int64)
    states = np.zeros((steps, slots), dtype=np.int64)
    stops = np.zeros((steps, slots, 3), dtype=np.float64)
    valid = np.zeros((steps, slots), dtype=bool)
    for t, dyn in enumerate(dynamic_map_states):
        for s, lane_state in enumerate(dyn.lane_states):
            point = lane_state.stop_point
            lane_ids[t, s] = lane_state.lane
            states[t, s] = lane_state.state
            stops[t, s] = (point.x, point.y, point.z)
            valid[t, s] = True
    return TrafficLights(
        lane_ids=lane_ids,
        states=signal_state_codes(states, valid, place),
        stop_points_m=stops,
        valid=valid,
    )


def is_scenario_record(data: bytes) -> bool:
    """Whether `data` parses as a Scenario proto with at least one track (format detection)."""
    try:
        msg = womd_proto.Scenario.FromString(data)
    except DecodeError:
        return False
    return len(msg.tracks) > 0


def parse_only(data: bytes) -> None:
    """Plain protobuf parse of the whole record: the benchmark baseline."""
    womd_proto.Scenario.FromString(data)


def default_place(path: str | Path = "<bytes>") -> RecordPlace:
    """Make a place for bytes that come from no file (tests, encoders)."""
    return RecordPlace(path, None, None)


__all__ = [
    "LANE_TYPE_TO_MAP",
    "ROAD_EDGE_TYPE_TO_MAP",
    "ROAD_LINE_TYPE_TO_MAP",
    "WOMD_NUM_STEPS",
    "decode_scenario",
    "decode_scenario_generic",
    "default_place",
    "is_scenario_record",
    "map_type_of",
    "parse_only",
    "parse_scenario_message",
    "traffic_lights_from_messages",
]


_MAP_TYPE_TO_FEATURE: Final[dict[MapType, tuple[str, int]]] = {
    **{code: ("lane", sub) for sub, code in LANE_TYPE_TO_MAP.items() if code != MapType.UNKNOWN},
    **{code: ("road_line", sub) for sub, code in ROAD_LINE_TYPE_TO_MAP.items() if sub},
    **{code: ("road_edge", sub) for sub, code in ROAD_EDGE_TYPE_TO_MAP.items() if sub},
    MapType.UNKNOWN: ("lane", 0),  # decodes back to UNKNOWN (see the module docstring)
    MapType.STOP_SIGN: ("stop_sign", 0),
    MapType.CROSSWALK: ("crosswalk", 0),
    MapType.SPEED_BUMP: ("speed_bump", 0),
    MapType.DRIVEWAY: ("driveway", 0),
}


def encode_scenario_proto(scenario: Scenario) -> bytes:
    """Serialize a `Scenario` as a WOMD Scenario proto (deterministic bytes).

    Valid states carry every field; invalid states carry only their non-zero fields and
    `valid: false`, as WOMD writes them (11 bytes: center_z and valid), so records of both
    state lengths exercise the decoders. Decoding the bytes gives back `scenario` exactly
    (all dtypes in `Scenario` are wide enough), except that traffic-light slots beyond the
    most signals of any step are dropped. `extras["difficulty"]`, when present, gives the
    tracks_to_predict difficulties.

    Raises:
        ValueError: a stop sign without exactly one point, or an unknown map type.
    """
    msg = womd_proto.Scenario()
    msg.scenario_id = scenario.scenario_id
    msg.timestamps_seconds.extend(scenario.timestamps_s.tolist())
    msg.current_time_index = scenario.current_time_index
    msg.sdc_track_index = scenario.sdc_index
    msg.objects_of_interest.extend(scenario.objects_of_interest.tolist())
    difficulty = scenario.extras.get("difficulty")
    difficulties = (
        np.asarray(difficulty).tolist()
        if difficulty is not None
        else [0] * len(scenario.tracks_to_predict)
    )
    for index, level in zip(scenario.tracks_to_predict.tolist(), difficulties, strict=True):
        msg.tracks_to_predict.add(track_index=index, difficulty=level)
    _encode_tracks(scenario.tracks, msg)
    _encode_map(scenario.map, msg)
    lights = scenario.traffic_lights
    for t in range(lights.valid.shape[0]):
        dyn = msg.dynamic_map_states.add()
        for s in np.flatnonzero(lights.valid[t]).tolist():
            x, y, z = lights.stop_points_m[t, s].tolist()
            dyn.lane_states.add(
                lane=int(lights.lane_ids[t, s]),
                state=int(lights.states[t, s]),
                stop_point=womd_proto.MapPoint(x=x, y=y, z=z),
            )
    return bytes(msg.SerializeToString(deterministic=True))


def _encode_tracks(tracks: Tracks, msg: Any) -> None:
    names = (
        "center_x", "center_y", "center_z", "length", "width", "height", "heading",
        "velocity_x", "velocity_y",
    )  # fmt: skip
    values = np.concatenate(
        [
            tracks.xyz_m,
            tracks.size_m.astype(np.float64),
            tracks.heading_rad[..., None].astype(np.float64),
            tracks.velocity_mps.astype(np.float64),
        ],
        axis=-1,
    ).tolist()
    for i in range(tracks.ids.shape[0]):
        track = msg.tracks.add(id=int(tracks.ids[i]), object_type=int(tracks.types[i]))
        for t, row in enumerate(values[i]):
            state = track.states.add()
            if tracks.valid[i, t]:
                for name, value in zip(names, row, strict=True):
                    setattr(state, name, value)
                state.valid = True
            else:
                for name, value in zip(names, row, strict=True):
                    if value != 0.0:
                        setattr(state, name, value)
                state.valid = False


def _encode_map(features: MapFeatures, msg: Any) -> None:
    offsets = features.point_offsets.tolist()
    points = features.points_m.tolist()
    for f in range(features.num_features):
        code = MapType(int(features.types[f]))
        if code not in _MAP_TYPE_TO_FEATURE:
            raise ValueError(f"map feature {f}: no Scenario-proto encoding for {code!r}")
        kind, subtype = _MAP_TYPE_TO_FEATURE[code]
        feature = msg.map_features.add(id=int(features.ids[f]))
        sub = getattr(feature, kind)
        own = points[offsets[f] : offsets[f + 1]]
        if kind == "stop_sign":
            if len(own) != 1:
                raise ValueError(f"map feature {f}: a stop sign has one point, not {len(own)}")
            sub.position.x, sub.position.y, sub.position.z = own[0]
            continue
        if kind in ("lane", "road_line", "road_edge"):
            sub.type = subtype
        field_name = FEATURE_KINDS[kind][0]
        repeated = getattr(sub, field_name)
        for x, y, z in own:
            repeated.add(x=x, y=y, z=z)
        if not own:
            sub.SetInParent()  # an empty member must still say which kind it is
