"""Fast Scenario-proto decoder: Python walks the wire bytes, numpy reads the states.

Python walks the bytes only down to the level of tracks and map features; every
ObjectState, MapPoint and traffic-signal state is read by numpy, as fixed-stride record
arrays (see `preprocess.womd.wire`).

It produces exactly the arrays of the generic decoder (`womd_scenario.decode_scenario_generic`,
tested on the real records, on fixtures with irregular layouts and on fuzzed records).
Anything it does not handle - a layout that differs between records of one length, a
repeated singular message, a field number above 15 inside a state, a field running past its
parent - raises `WireLayoutError`, and `womd_scenario.decode_scenario` then takes the
generic path for that record (as it does for records with bad content, so that the error
reported is always the generic path's). docs/formats.md describes the method and timings.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

import numpy as np

from preprocess.womd.checks import RecordPlace, object_type_codes, signal_state_codes
from preprocess.womd.map_types import map_type_of
from preprocess.womd.scenario import (
    MapFeatures,
    Scenario,
    SourceFormat,
    Tracks,
    TrafficLights,
)
from preprocess.womd.wire import (
    Columns,
    FieldSpec,
    WireLayoutError,
    compile_layout,
    decode_layout,
    gather_records,
    read_varint,
    scan_run,
    signed64,
    skip_field,
)

MAP_POINT: Final[dict[int, FieldSpec]] = {
    1: FieldSpec("x", "f8"),
    2: FieldSpec("y", "f8"),
    3: FieldSpec("z", "f8"),
}
OBJECT_STATE: Final[dict[int, FieldSpec]] = {
    2: FieldSpec("center_x", "f8"),
    3: FieldSpec("center_y", "f8"),
    4: FieldSpec("center_z", "f8"),
    5: FieldSpec("length", "f4"),
    6: FieldSpec("width", "f4"),
    7: FieldSpec("height", "f4"),
    8: FieldSpec("heading", "f4"),
    9: FieldSpec("velocity_x", "f4"),
    10: FieldSpec("velocity_y", "f4"),
    11: FieldSpec("valid", "varint"),
}
LANE_STATE: Final[dict[int, FieldSpec]] = {
    1: FieldSpec("lane", "varint"),
    2: FieldSpec("state", "varint"),
    3: FieldSpec("stop_point", "msg", MAP_POINT),
}
_STATE_COLUMNS: Final[tuple[str, ...]] = (
    "center_x", "center_y", "center_z", "length", "width", "height", "heading",
    "velocity_x", "velocity_y",
)  # fmt: skip

# MapFeature oneof key byte -> (kind, key byte of the points field, key byte of `type` or 0).
_FEATURE_KEYS: Final[dict[int, tuple[str, int, int]]] = {
    0x1A: ("lane", 0x42, 0x10),  # lane 3: polyline 8, type 2
    0x22: ("road_line", 0x12, 0x08),  # road_line 4: polyline 2, type 1
    0x2A: ("road_edge", 0x12, 0x08),  # road_edge 5: polyline 2, type 1
    0x3A: ("stop_sign", 0x12, 0),  # stop_sign 7: position 2
    0x42: ("crosswalk", 0x0A, 0),  # crosswalk 8: polygon 1
    0x4A: ("speed_bump", 0x0A, 0),  # speed_bump 9: polygon 1
    0x52: ("driveway", 0x0A, 0),  # driveway 10: polygon 1
}


def read_runs(
    data: bytes, runs: list[tuple[int, int, int, int]], schema: dict[int, FieldSpec]
) -> list[tuple[np.ndarray, Columns]]:
    """Decode runs of fixed-stride sub-messages; per stride: (destinations, columns).

    Args:
        data: the record.
        runs: (destination start, byte position of the first element's key, count, stride).
        schema: the sub-message's fields.
    """
    table = np.asarray(runs, dtype=np.int64).reshape(-1, 4)
    if table.shape[0] == 0:
        return []
    out = []
    view = memoryview(data)
    for stride in np.flatnonzero(np.bincount(table[:, 3])).tolist():
        rows = table[table[:, 3] == stride]
        counts = rows[:, 2]
        first = np.cumsum(counts) - counts
        k = np.arange(int(counts.sum()), dtype=np.int64) - np.repeat(first, counts)
        dest = np.repeat(rows[:, 0], counts) + k
        # Long runs (map polylines: ~65 points each) are cheaper to join as byte slices;
        # per-element gathers win for many short runs (see read_groups for the states).
        starts = rows[:, 1]
        stops = starts + counts * stride
        records = b"".join(map(view.__getitem__, map(slice, starts.tolist(), stops.tolist())))
        layout = compile_layout(records[:stride], schema)
        out.append((dest, decode_layout(records, layout)))
    return out


def read_groups(
    data: bytes,
    positions: np.ndarray,
    dest: np.ndarray,
    strides: np.ndarray,
    schema: dict[int, FieldSpec],
) -> list[tuple[np.ndarray, Columns]]:
    """Decode sub-messages at byte `positions` (key byte) of `strides` bytes, per stride.

    Returns:
        Per distinct stride: (destination indices, decoded columns), destinations in the
        order of `positions`.
    """
    out = []
    unique = np.flatnonzero(np.bincount(strides)).tolist()  # np.unique sorts: 10x slower
    for stride in unique:
        pick = slice(None) if len(unique) == 1 else strides == stride
        records = gather_records(data, positions[pick], stride)
        layout = compile_layout(records[:stride].tobytes(), schema)
        out.append((dest[pick], decode_layout(records, layout)))
    return out


@dataclass
class _TopLevel:
    """Where the top-level Scenario fields lie (byte ranges) and the scalar values."""

    timestamps: list[np.ndarray] = field(default_factory=list)
    tracks: list[tuple[int, int]] = field(default_factory=list)
    dynamic: list[tuple[int, int]] = field(default_factory=list)
    features: list[tuple[int, int]] = field(default_factory=list)
    predictions: list[tuple[int, int]] = field(default_factory=list)
    objects_of_interest: list[int] = field(default_factory=list)
    scenario_id: str = ""
    sdc_index: int = 0
    current_time_index: int = 0


def decode_scenario_fast(data: bytes, place: RecordPlace) -> Scenario:
    """Decode a Scenario-proto record from its wire bytes (no check_scenario here).

    Raises:
        WireLayoutError: the bytes are not in the layout this decoder handles.
        IndexError: the bytes are truncated or not a protobuf message.
        InvalidScenarioError: a track's state count differs from the timestamp count.
    """
    top = _walk_top(data)
    if not top.tracks:
        raise WireLayoutError("no tracks")  # the generic path names the NotWomdError
    timestamps = np.concatenate(top.timestamps) if top.timestamps else np.zeros(0)
    steps = int(timestamps.shape[0])
    predictions = [_read_prediction(data, s, e) for s, e in top.predictions]
    return Scenario(
        scenario_id=top.scenario_id,
        timestamps_s=timestamps,
        current_time_index=top.current_time_index,
        sdc_index=top.sdc_index,
        objects_of_interest=np.asarray(top.objects_of_interest, dtype=np.int64),
        tracks_to_predict=np.asarray([p[0] for p in predictions], dtype=np.int64),
        tracks=_read_tracks(data, top.tracks, steps, place),
        map=_read_map(data, top.features),
        traffic_lights=_read_signals(data, top.dynamic, steps, place),
        source=SourceFormat.SCENARIO,
        extras={"difficulty": np.asarray([p[1] for p in predictions], dtype=np.int64)},
    )


def _walk_top(data: bytes) -> _TopLevel:
    top = _TopLevel()
    pos, end = 0, len(data)
    while pos < end:
        key = data[pos]
        if key >= 0x80:
            key, pos = read_varint(data, pos)
        else:
            pos += 1
        if key in (0x42, 0x12, 0x3A, 0x5A):  # map_features, tracks, dynamic states, ttp
            length, pos = read_varint(data, pos)
            span = (pos, pos + length)
            pos += length
            if key == 0x42:
                top.features.append(span)
            elif key == 0x12:
                top.tracks.append(span)
            elif key == 0x3A:
                top.dynamic.append(span)
            else:
                top.predictions.append(span)
        elif key == 0x09:  # timestamps_seconds, unpacked doubles: one strided read
            count, _ = _scan_fixed(data, pos - 1, end, 9)
            top.timestamps.append(_strided(data, pos, count, 9, "<f8"))
            pos += count * 9 - 1
        elif key == 0x0A:  # timestamps_seconds, packed
            length, pos = read_varint(data, pos)
            top.timestamps.append(np.frombuffer(data, "<f8", length // 8, pos).copy())
            pos += length
        elif key == 0x2A:
            length, pos = read_varint(data, pos)
            top.scenario_id = data[pos : pos + length].decode("utf-8")
            pos += length
        elif key == 0x30:
            value, pos = read_varint(data, pos)
            top.sdc_index = signed64(value)
        elif key == 0x50:
            value, pos = read_varint(data, pos)
            top.current_time_index = signed64(value)
        elif key == 0x20:
            value, pos = read_varint(data, pos)
            top.objects_of_interest.append(signed64(value))
        elif key == 0x22:  # objects_of_interest, packed
            length, pos = read_varint(data, pos)
            stop = pos + length
            while pos < stop:
                value, pos = read_varint(data, pos)
                top.objects_of_interest.append(signed64(value))
        else:
            if key < 0x08:  # field number 0: not protobuf (the generic path says so)
                raise WireLayoutError("field number 0")
            pos = skip_field(data, pos, key & 7)
    if pos != end:
        raise WireLayoutError("last field runs past the end of the record")
    return top


def _scan_fixed(data: bytes, start: int, end: int, stride: int) -> tuple[int, int]:
    """Run of one-byte-key fixed-width fields (key at `start`); return (count, stride)."""
    limit = start + ((end - start) // stride) * stride
    keys = data[start:limit:stride]
    return len(keys) - len(keys.lstrip(keys[:1])), stride


def _strided(data: bytes, offset: int, count: int, stride: int, fmt: str) -> np.ndarray:
    return np.ndarray((count,), dtype=fmt, buffer=data, offset=offset, strides=(stride,)).copy()


def _read_prediction(data: bytes, pos: int, end: int) -> tuple[int, int]:
    track_index = difficulty = 0
    while pos < end:
        key = data[pos]
        pos += 1
        if key == 0x08:
            value, pos = read_varint(data, pos)
            track_index = signed64(value)
        elif key == 0x10:
            value, pos = read_varint(data, pos)
            difficulty = signed64(value)
        else:
            if key < 0x08 or key >= 0x80:
                raise WireLayoutError("irregular RequiredPrediction")
            pos = skip_field(data, pos, key & 7)
    if pos != end:
        raise WireLayoutError("field runs past the end of its RequiredPrediction")
    return track_index, difficulty


def _read_tracks(
    data: bytes, spans: list[tuple[int, int]], steps: int, place: RecordPlace
) -> Tracks:
    num = len(spans)
    span_array = np.asarray(spans, dtype=np.int64).reshape(num, 2)
    headers = _track_headers_vectorised(data, span_array[:, 0])
    ids, types, first = headers if headers is not None else _track_headers(data, spans)
    starts, lengths = _state_starts(data, first, span_array[:, 1], steps)
    groups = read_groups(
        data,
        starts.ravel(),
        np.arange(num * steps, dtype=np.int64),
        lengths.ravel().astype(np.int64) + 2,
        OBJECT_STATE,
    )
    total = num * steps
    xyz = _gather_into(np.zeros((total, 3)), groups, ("center_x", "center_y", "center_z"))
    # Separate contiguous outputs: views into one (A*T, 6) block would save a scatter but make
    # every later reduction over them ~8x slower (a length-3 inner loop with a 24-byte stride).
    size = _gather_into(np.zeros((total, 3), np.float32), groups, _STATE_COLUMNS[3:6])
    heading = _gather_into(np.zeros(total, np.float32), groups, ("heading",))
    velocity = _gather_into(np.zeros((total, 2), np.float32), groups, _STATE_COLUMNS[7:9])
    valid = _gather_into(np.zeros(total, np.int64), groups, ("valid",))
    return Tracks(
        ids=ids,
        types=object_type_codes(types, ids, place),
        xyz_m=xyz.reshape(num, steps, 3),
        size_m=size.reshape(num, steps, 3),
        heading_rad=heading.reshape(num, steps),
        velocity_mps=velocity.reshape(num, steps, 2),
        valid=(valid != 0).reshape(num, steps),
    )


def _track_headers_vectorised(
    data: bytes, starts: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(ids, types, first state positions) of every track, if all have the canonical header.

    Canonical: `0x08 <id varint of 1-4 bytes> 0x10 <one-byte type> 0x1a...` (fields in
    number order, as every serializer writes them). Read for all tracks at once with numpy;
    None when any track differs (the Python loop `_track_headers` then reads them).
    """
    buf = np.frombuffer(data, dtype=np.uint8)
    if starts.size == 0 or int(starts.max()) + 7 > buf.shape[0]:
        return None
    head = buf[starts[:, None] + np.arange(7)].astype(np.int64)  # (A, 7)
    more = head[:, 1:5] >= 0x80  # varint continuation bits of the id's bytes
    id_len = 1 + np.cumprod(more, axis=1).sum(axis=1)  # 1..5 bytes
    if not ((head[:, 0] == 0x08) & (id_len <= 4)).all():
        return None
    rows = np.arange(starts.size)
    type_key = head[rows, 1 + id_len]
    type_value = head[rows, 2 + id_len]
    if not ((type_key == 0x10) & (type_value < 0x80)).all():
        return None
    first = starts + 3 + id_len
    if not (buf[first] == 0x1A).all():
        return None
    shifts = np.arange(0, 28, 7, dtype=np.int64)
    chunks = np.where(np.arange(4) < id_len[:, None], head[:, 1:5] & 0x7F, 0)
    ids = (chunks << shifts).sum(axis=1)
    return ids, type_value, first


def _track_headers(
    data: bytes, spans: list[tuple[int, int]]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ids, types, first state positions) of every track, field by field in Python."""
    num = len(spans)
    ids = np.zeros(num, dtype=np.int64)
    types = np.zeros(num, dtype=np.int64)
    first = np.zeros(num, dtype=np.int64)  # where each track's states start
    for i, (pos, end) in enumerate(spans):
        track_id = object_type = 0
        while pos < end:
            key = data[pos]
            if key == 0x1A:  # the states come last (fields are written in number order)
                break
            if key == 0x08:
                value, pos = read_varint(data, pos + 1)
                track_id = signed64(value)
            elif key == 0x10:
                value, pos = read_varint(data, pos + 1)
                object_type = signed64(value)
            else:
                if key >= 0x80 or key < 0x08:  # field number 0 is invalid protobuf
                    raise WireLayoutError("track field number above 15")
                pos = skip_field(data, pos + 1, key & 7)
        if pos > end:
            raise WireLayoutError("field runs past the end of its track")
        ids[i] = track_id
        types[i] = object_type
        first[i] = pos
    return ids, types, first


def _state_starts(
    data: bytes, first: np.ndarray, ends: np.ndarray, steps: int
) -> tuple[np.ndarray, np.ndarray]:
    """Find where every ObjectState of every track starts, and its encoded length.

    Follows every track's chain of states in lockstep, one numpy step per time step (each
    state's length byte says where the next one starts): 91 small vector operations instead
    of a Python loop per state or per run.

    Args:
        data: the record.
        first: (A,) byte position of each track's first state key.
        ends: (A,) end of each track.
        steps: T, the states each track must hold.

    Returns:
        (A, T) byte positions of the states' key bytes, (A, T) their body lengths.

    Raises:
        WireLayoutError: a track whose states are not T one-byte-length states ending its
            bytes (the generic path then reports what is wrong).
    """
    buf = np.frombuffer(data, dtype=np.uint8)
    starts = np.empty((first.shape[0], steps), dtype=np.int64)
    pos = first.copy()
    for t in range(steps):
        starts[:, t] = pos
        pos += buf[pos + 1]
        pos += 2
    if not np.array_equal(pos, ends):
        raise WireLayoutError("tracks whose states do not end them after T steps")
    lengths = buf[starts + 1]
    if (lengths >= 0x80).any() or not (buf[starts] == 0x1A).all():
        raise WireLayoutError("ObjectStates not in one-byte-length layout")
    return starts, lengths


def _gather_into(
    out: np.ndarray, groups: list[tuple[np.ndarray, Columns]], names: tuple[str, ...]
) -> np.ndarray:
    """Write the decoded columns `names` into `out` (total,) or (total, len(names)) rows.

    A field absent from a group's layout stays as `out` holds it (zeros: the proto2
    default). A group covering every row (destinations 0..total-1, e.g. all MapPoints of a
    record) is copied without any scatter.
    """
    total = out.shape[0]
    for dest, columns in groups:
        everything = dest.shape[0] == total  # destinations increase: this is 0..total-1
        if out.ndim == 1:
            if names[0] in columns.values:
                column = columns.values[names[0]]
                if everything:
                    out[:] = column
                else:
                    out[dest] = column
            continue
        block = columns.block(names)
        if block is None:
            present = [(j, columns.values[n]) for j, n in enumerate(names) if n in columns.values]
            if len(present) < len(names):  # e.g. invalid states: only center_z is set
                for j, column in present:
                    out[dest, j] = column
                continue
            block = np.empty((dest.shape[0], len(names)), dtype=out.dtype)
            for j, column in present:
                block[:, j] = column
        if everything:
            out[:] = block
        else:
            _scatter_rows(out, dest, block)
    return out


def _scatter_rows(out: np.ndarray, dest: np.ndarray, block: np.ndarray) -> None:
    """`out[dest] = block` for (total, W) `out` and (N, W) `block` of the same dtype.

    Each row is moved as one opaque `W * itemsize`-byte item (a void view of both arrays):
    numpy's row scatter of a 2-D array loops over the W values of every row, about 3x slower
    for the 3 coordinates of 8 568 states (360 -> 130 us). Per-column fancy scatters cost
    more still. Same bytes either way.
    """
    block = np.ascontiguousarray(block, dtype=out.dtype)
    if not out.flags.c_contiguous or out.ndim != 2:
        out[dest] = block
        return
    row = np.dtype((np.void, out.shape[1] * out.itemsize))
    out.view(row).reshape(out.shape[0])[dest] = block.view(row).reshape(block.shape[0])


def _read_map(data: bytes, spans: list[tuple[int, int]]) -> MapFeatures:
    """All map features: ids, MapType codes, point offsets and points.

    The loops are written out (no helper calls per field): a call costs about as much as the
    work of a field, and a record has ~300 features with ~6 fields each.
    """
    type_codes = _map_type_table()
    num = len(spans)
    # Python lists, converted once at the end: numpy item assignment costs ~0.1 us a call.
    ids = [0] * num
    types = [0] * num
    counts = [0] * (num + 1)
    runs: list[tuple[int, int, int, int]] = []
    total = 0
    for f, (pos, end) in enumerate(spans):
        feature_id = 0
        member = body = body_end = 0
        while pos < end:
            key = data[pos]
            pos += 1
            if key == 0x08:
                b0 = data[pos]
                if b0 < 0x80:
                    feature_id, pos = b0, pos + 1
                else:
                    value, pos = read_varint(data, pos)
                    feature_id = value - (1 << 64) if value >= 1 << 63 else value
            elif key in _FEATURE_KEYS:
                if member:
                    raise WireLayoutError("map feature with more than one oneof member")
                member = key
                length = data[pos]
                if length < 0x80:
                    pos += 1
                else:
                    length, pos = read_varint(data, pos)
                body, body_end = pos, pos + length
                pos = body_end
            else:
                if key >= 0x80 or key < 0x08:  # field number 0 is invalid protobuf
                    raise WireLayoutError("map feature field number above 15")
                pos = skip_field(data, pos, key & 7)
        if pos != end:  # the last field ran past the feature: corrupt (generic path says so)
            raise WireLayoutError("field runs past the end of its map feature")
        ids[f] = feature_id
        if not member:
            continue
        _, points_key, type_key = _FEATURE_KEYS[member]
        subtype = points = 0
        pos = body
        while pos < body_end:
            key = data[pos]
            if key == points_key:  # a run of equal-length MapPoints (scan_run, inlined)
                if member == 0x3A and points:
                    raise WireLayoutError("stop sign with a repeated position")
                length = data[pos + 1]
                if length >= 0x80:
                    raise WireLayoutError("MapPoint of 128 bytes or more")
                stride = length + 2
                limit = pos + ((body_end - pos) // stride) * stride
                keys = data[pos:limit:stride]
                lengths = data[pos + 1 : limit : stride]
                count = min(
                    len(keys) - len(keys.lstrip(keys[:1])),
                    len(lengths) - len(lengths.lstrip(lengths[:1])),
                )
                if count == 0 or (member == 0x3A and count != 1):
                    raise WireLayoutError("irregular points field")
                runs.append((total + points, pos, count, stride))
                points += count
                pos += count * stride
            elif key == type_key and key:
                b0 = data[pos + 1]
                if b0 < 0x80:
                    subtype, pos = b0, pos + 2
                else:
                    value, pos = read_varint(data, pos + 1)
                    subtype = value - (1 << 64) if value >= 1 << 63 else value
            elif 0x08 <= key < 0x80:
                wire_type = key & 7
                pos += 1
                if wire_type == 2:  # lane neighbours, boundaries, entry/exit lanes
                    length = data[pos]
                    if length < 0x80:
                        pos += length + 1
                    else:
                        length, pos = read_varint(data, pos)
                        pos += length
                    # Packed entry/exit lanes must end on a whole varint, or protobuf
                    # rejects the record; the skipped sub-messages are not checked.
                    if member == 0x1A and key in (0x4A, 0x52) and length and data[pos - 1] >= 0x80:
                        raise WireLayoutError("truncated packed varint")
                else:
                    pos = skip_field(data, pos, wire_type)
            else:
                raise WireLayoutError("map feature field number above 15")
        if pos != body_end:
            raise WireLayoutError("field runs past the end of its map feature member")
        if member == 0x3A and points == 0:
            points = 1  # an unset position reads as the point (0, 0, 0), as in protobuf
        types[f] = type_codes.get((member, subtype), 0)
        counts[f + 1] = points
        total += points
    groups = read_runs(data, runs, MAP_POINT)
    points_m = _gather_into(np.zeros((total, 3)), groups, ("x", "y", "z"))
    return MapFeatures(
        ids=np.asarray(ids, dtype=np.int64),
        types=np.asarray(types, dtype=np.int8),
        point_offsets=np.cumsum(counts, dtype=np.int64),
        points_m=points_m,
    )


_TYPE_TABLE: dict[tuple[int, int], int] = {}


def _map_type_table() -> dict[tuple[int, int], int]:
    """(oneof key byte, subtype) -> MapType code, from the one mapping in `map_types`."""
    if not _TYPE_TABLE:
        for key, (kind, _, type_key) in _FEATURE_KEYS.items():
            for subtype in range(16) if type_key else (0,):
                _TYPE_TABLE[(key, subtype)] = int(map_type_of(kind, subtype))
    return _TYPE_TABLE


def _read_signals(
    data: bytes, spans: list[tuple[int, int]], steps: int, place: RecordPlace
) -> TrafficLights:
    if len(spans) not in (0, steps):
        raise place.invalid(f"{len(spans)} dynamic_map_states, the scenario has {steps} timestamps")
    per_step: list[list[tuple[int, int, int, int]]] = []  # (slot, src, count, stride)
    slots = 0
    for pos, end in spans:
        runs_here = []
        slot = 0
        while pos < end:
            key = data[pos]
            if key == 0x0A:
                count, stride = scan_run(data, pos, end)
                runs_here.append((slot, pos, count, stride))
                slot += count
                pos += count * stride
            else:
                if key >= 0x80 or key < 0x08:  # field number 0 is invalid protobuf
                    raise WireLayoutError("dynamic map state field number above 15")
                pos = skip_field(data, pos + 1, key & 7)
        if pos != end:
            raise WireLayoutError("field runs past the end of its dynamic map state")
        per_step.append(runs_here)
        slots = max(slots, slot)
    runs = [
        (t * slots + slot, src, count, stride)
        for t, runs_here in enumerate(per_step)
        for slot, src, count, stride in runs_here
    ]
    groups = read_runs(data, runs, LANE_STATE)
    total = steps * slots
    valid = np.zeros(total, dtype=bool)
    for dest, _ in groups:
        valid[dest] = True
    # Padding slots: lane -1, state UNKNOWN, stop point 0, not valid (as the generic path).
    lane_ids = _gather_into(np.zeros(total, np.int64), groups, ("lane",))
    states = _gather_into(np.zeros(total, np.int64), groups, ("state",))
    stops = _gather_into(np.zeros((total, 3)), groups, ("x", "y", "z"))
    return TrafficLights(
        lane_ids=np.where(valid, lane_ids, -1).reshape(steps, slots),
        states=signal_state_codes(states.reshape(steps, slots), valid.reshape(steps, slots), place),
        stop_points_m=stops.reshape(steps, slots, 3),
        valid=valid.reshape(steps, slots),
    )


__all__ = ["decode_scenario_fast"]
