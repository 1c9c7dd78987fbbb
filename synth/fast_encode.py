"""A numpy Scenario-proto writer, byte-identical to `encode_scenario_proto`, 20-40x faster.

`preprocess.womd.scenario_proto.encode_scenario_proto` fills protobuf messages attribute by
attribute (about 70 ms for a generated scene of 15 tracks and 2000 map points); the
generator has to write tens of thousands of scenes, so this module lays the same wire bytes
out with numpy instead: every ObjectState and MapPoint has a fixed layout, so whole columns
of them are written at once. The output is tested to equal the reference encoder's byte for
byte (tests/synth/test_generate.py), so readers see no difference at all.

Wire facts (proto2, docs/sources.md section 2; deterministic serialisation orders fields by
number): a MapPoint with x, y, z set is 27 bytes (three tagged doubles); a valid ObjectState
carries all ten fields (59 bytes), an invalid one only its non-zero fields and `valid: false`.
"""

from __future__ import annotations

import numpy as np

from preprocess.womd.scenario import MapType, Scenario
from preprocess.womd.scenario_proto import _MAP_TYPE_TO_FEATURE  # the one map-type table

# Field tags (field number << 3 | wire type).
_KIND_FIELD = {
    "lane": 3,
    "road_line": 4,
    "road_edge": 5,
    "stop_sign": 7,
    "crosswalk": 8,
    "speed_bump": 9,
    "driveway": 10,
}
_POINTS_FIELD = {
    "lane": 8,
    "road_line": 2,
    "road_edge": 2,
    "crosswalk": 1,
    "speed_bump": 1,
    "driveway": 1,
}


_SMALL = tuple(bytes((v,)) for v in range(128))


def _varint(value: int) -> bytes:
    if 0 <= value < 128:
        return _SMALL[value]
    if value < 0:
        value += 1 << 64
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _tag(field: int, wire: int) -> bytes:
    return _varint(field << 3 | wire)


def _len_field(field: int, payload: bytes) -> bytes:
    return _tag(field, 2) + _varint(len(payload)) + payload


def _points(points: np.ndarray, field: int) -> bytes:
    """Repeated MapPoint field: each point as tag, length 27, x, y, z."""
    n = points.shape[0]
    row = np.zeros((n, 29), dtype=np.uint8)
    row[:, 0] = field << 3 | 2
    row[:, 1] = 27
    xyz = np.ascontiguousarray(points, dtype="<f8").view(np.uint8).reshape(n, 3, 8)
    for k in range(3):
        row[:, 2 + 9 * k] = (k + 1) << 3 | 1
        row[:, 3 + 9 * k : 11 + 9 * k] = xyz[:, k]
    return row.tobytes()


def _point(xyz: np.ndarray) -> bytes:
    return _points(np.asarray(xyz, dtype=np.float64)[None], 1)[2:]  # the bare message


# ObjectState columns: (field, wire type, byte width, dtype).
_STATE_COLUMNS = [(2, 1, 8, "<f8"), (3, 1, 8, "<f8"), (4, 1, 8, "<f8")] + [
    (f, 5, 4, "<f4") for f in range(5, 11)
]


def _states(values: np.ndarray, valid: np.ndarray) -> list[bytes]:
    """Serialize the repeated `states` field of every track: values (N, T, 9) float64, valid (N, T).

    Each state is tag 0x1a, its length (under 128 bytes: one varint byte), its fields; all
    tracks are laid out in one array and cut per track at the end.
    """
    num, steps = values.shape[:2]
    if num == 0:
        return []
    pieces = [np.empty((num, steps, 2), dtype=np.uint8)]
    keep = [np.ones((num, steps, 2), dtype=bool)]
    for col, (field, wire, width, dtype) in enumerate(_STATE_COLUMNS):
        block = np.empty((num, steps, 1 + width), dtype=np.uint8)
        block[..., 0] = field << 3 | wire
        block[..., 1:] = (
            np.ascontiguousarray(values[..., col].astype(dtype))
            .view(np.uint8)
            .reshape(num, steps, width)
        )
        pieces.append(block)
        present = valid | (values[..., col] != 0.0)
        keep.append(np.broadcast_to(present[..., None], (num, steps, 1 + width)))
    flag = np.empty((num, steps, 2), dtype=np.uint8)
    flag[..., 0] = 11 << 3
    flag[..., 1] = valid
    pieces.append(flag)
    keep.append(np.ones((num, steps, 2), dtype=bool))
    data = np.concatenate(pieces, axis=2)
    mask = np.concatenate(keep, axis=2)
    data[..., 0] = 3 << 3 | 2
    data[..., 1] = mask.sum(axis=2) - 2
    flat = data[mask].tobytes()
    ends = np.cumsum(mask.reshape(num, -1).sum(axis=1)).tolist()
    return [flat[lo:hi] for lo, hi in zip([0] + ends[:-1], ends, strict=True)]


def encode_scenario_fast(scenario: Scenario) -> bytes:
    """Serialize `scenario` exactly as `encode_scenario_proto` does (same bytes), faster.

    Raises:
        ValueError: a map type without a Scenario-proto encoding, or a stop sign without
            exactly one point.
    """
    out = bytearray()
    stamps = np.asarray(scenario.timestamps_s, dtype="<f8")
    rows = np.empty((stamps.shape[0], 9), dtype=np.uint8)
    rows[:, 0] = 0x09
    rows[:, 1:] = stamps.view(np.uint8).reshape(-1, 8)
    out += rows.tobytes()
    tracks = scenario.tracks
    values = np.concatenate(
        [
            tracks.xyz_m,
            tracks.size_m.astype(np.float64),
            tracks.heading_rad[..., None].astype(np.float64),
            tracks.velocity_mps.astype(np.float64),
        ],
        axis=-1,
    )
    states = _states(values, tracks.valid)
    for track_id, kind, track_states in zip(
        tracks.ids.tolist(), tracks.types.tolist(), states, strict=True
    ):
        body = _tag(1, 0) + _varint(int(track_id)) + _tag(2, 0) + _varint(int(kind))
        out += _len_field(2, body + track_states)
    for track_id in scenario.objects_of_interest.tolist():
        out += _tag(4, 0) + _varint(int(track_id))
    out += _len_field(5, scenario.scenario_id.encode("utf-8"))
    out += _tag(6, 0) + _varint(int(scenario.sdc_index))
    lights = scenario.traffic_lights
    seen: dict[tuple[int, int, bytes], bytes] = {}  # signals repeat from step to step
    steps = lights.valid.shape[0]
    # Signals rarely change from step to step: a step equal to the one before repeats its bytes.
    same = np.zeros(steps, dtype=bool)
    if steps > 1:
        same[1:] = (
            (lights.valid[1:] == lights.valid[:-1]).all(axis=1)
            & (lights.lane_ids[1:] == lights.lane_ids[:-1]).all(axis=1)
            & (lights.states[1:] == lights.states[:-1]).all(axis=1)
            & (lights.stop_points_m[1:] == lights.stop_points_m[:-1]).all(axis=(1, 2))
        )
    previous = b""
    for t in range(steps):
        if same[t]:
            out += previous
            continue
        dyn = bytearray()
        for s in np.flatnonzero(lights.valid[t]).tolist():
            key = (
                int(lights.lane_ids[t, s]),
                int(lights.states[t, s]),
                lights.stop_points_m[t, s].tobytes(),
            )
            lane = seen.get(key)
            if lane is None:
                lane = _tag(1, 0) + _varint(key[0]) + _tag(2, 0) + _varint(key[1])
                lane += _len_field(3, _point(lights.stop_points_m[t, s]))
                lane = seen[key] = _len_field(1, lane)
            dyn += lane
        previous = _len_field(7, bytes(dyn))
        out += previous
    out += _map(scenario)
    out += _tag(10, 0) + _varint(int(scenario.current_time_index))
    difficulty = scenario.extras.get("difficulty")
    levels = (
        np.asarray(difficulty).tolist()
        if difficulty is not None
        else [0] * len(scenario.tracks_to_predict)
    )
    for index, level in zip(scenario.tracks_to_predict.tolist(), levels, strict=True):
        req = _tag(1, 0) + _varint(int(index)) + _tag(2, 0) + _varint(int(level))
        out += _len_field(11, req)
    return bytes(out)


def _map(scenario: Scenario) -> bytes:
    features = scenario.map
    offsets = features.point_offsets
    out = bytearray()
    for f in range(features.num_features):
        code = MapType(int(features.types[f]))
        if code not in _MAP_TYPE_TO_FEATURE:
            raise ValueError(f"map feature {f}: no Scenario-proto encoding for {code!r}")
        kind, subtype = _MAP_TYPE_TO_FEATURE[code]
        own = features.points_m[offsets[f] : offsets[f + 1]]
        if kind == "stop_sign":
            if own.shape[0] != 1:
                raise ValueError(f"map feature {f}: a stop sign has one point, not {own.shape[0]}")
            sub = _len_field(2, _point(own[0]))
        else:
            sub = b""
            if kind in ("lane", "road_line", "road_edge"):
                sub += _tag(1 if kind != "lane" else 2, 0) + _varint(subtype)
            sub += _points(own, _POINTS_FIELD[kind]) if own.shape[0] else b""
        body = _tag(1, 0) + _varint(int(features.ids[f])) + _len_field(_KIND_FIELD[kind], sub)
        out += _len_field(8, body)
    return bytes(out)
