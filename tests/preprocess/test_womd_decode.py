"""WOMD decoders on scenarios built in code: round trips, fast path == generic path,
bad content -> NotWomdError / InvalidScenarioError naming file, record and offset."""

from __future__ import annotations

import dataclasses
import random
import struct
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pool
from google.protobuf.message import DecodeError

from preprocess.errors import CorruptRecordError, InvalidScenarioError, NotWomdError
from preprocess.womd import proto as womd_proto
from preprocess.womd.checks import RecordPlace
from preprocess.womd.map_types import map_type_of
from preprocess.womd.reader import decode_record, detect_format, iter_scenarios, parse_only
from preprocess.womd.scenario import MapType, Scenario, SourceFormat
from preprocess.womd.scenario_fast import decode_scenario_fast
from preprocess.womd.scenario_proto import decode_scenario_generic, encode_scenario_proto
from preprocess.womd.tf_example import encode_tf_example
from preprocess.womd.tfrecord import encode_record, write_records
from preprocess.womd.wire import WireLayoutError
from synth.fixtures import build_scenario, encode
from tests.preprocess.womd_asserts import assert_same_scenario

SPECS = [("left_turn", 1), ("free_flow", 2), ("pedestrian", 3)]
PLACE = RecordPlace("mem.tfrecord", 4, 1234)
WHERE = "mem.tfrecord: record 4 at byte 1234: "


@pytest.fixture(scope="module")
def scenarios() -> list[Scenario]:
    return [build_scenario(kind, seed) for kind, seed in SPECS]


def _decode(data: bytes, fmt: SourceFormat) -> Scenario:
    return decode_record(data, fmt, PLACE.path, PLACE.index, PLACE.offset)


# --- Scenario proto ------------------------------------------------------------------------


def test_scenario_proto_round_trip_is_exact(scenarios: list[Scenario]) -> None:
    for scenario in scenarios:
        data = encode_scenario_proto(scenario)
        assert encode_scenario_proto(scenario) == data  # deterministic bytes
        assert_same_scenario(_decode(data, SourceFormat.SCENARIO), scenario)


def test_fast_path_equals_generic_path(scenarios: list[Scenario]) -> None:
    for scenario in scenarios:
        data = encode_scenario_proto(scenario)
        assert_same_scenario(
            decode_scenario_fast(data, PLACE), decode_scenario_generic(data, PLACE)
        )


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _with_track0_states(data: bytes, edit) -> bytes:
    """Re-serialize a Scenario with track 0's state bodies passed through `edit(t, body)`."""
    msg = womd_proto.Scenario.FromString(data)
    tracks = list(msg.tracks)
    del msg.tracks[:]
    out = bytearray(msg.SerializeToString())  # tracks go last: any field order is valid
    for i, track in enumerate(tracks):
        if i == 0:
            body = b"\x08" + _varint(track.id) + b"\x10" + _varint(track.object_type)
            for t, state in enumerate(track.states):
                state_bytes = edit(t, state.SerializeToString())
                body += b"\x1a" + _varint(len(state_bytes)) + state_bytes
        else:
            body = track.SerializeToString()
        out += b"\x12" + _varint(len(body)) + body
    return bytes(out)


def _swap_x_y(t: int, body: bytes) -> bytes:
    # A valid state starts 0x11 <center_x> 0x19 <center_y>: write y first, same length.
    if t != 5 or body[0] != 0x11:
        return body
    return body[9:18] + body[0:9] + body[18:]


def _field_16(t: int, body: bytes) -> bytes:
    return body + b"\x80\x01\x07" if t == 7 else body  # unknown field 16: a two-byte key


@pytest.mark.parametrize("edit", [_swap_x_y, _field_16], ids=["same-length-other-order", "key>15"])
def test_irregular_layout_falls_back_to_generic(scenarios: list[Scenario], edit) -> None:
    scenario = scenarios[0]
    data = _with_track0_states(encode_scenario_proto(scenario), edit)
    with pytest.raises(WireLayoutError):
        decode_scenario_fast(data, PLACE)
    # Protobuf semantics: field order does not matter, unknown fields are ignored.
    assert_same_scenario(_decode(data, SourceFormat.SCENARIO), scenario)


def test_third_state_length_stays_on_the_fast_path(scenarios: list[Scenario]) -> None:
    msg = womd_proto.Scenario.FromString(encode_scenario_proto(scenarios[0]))
    msg.tracks[0].states[3].ClearField("velocity_x")  # 54-byte state beside 59 and 11
    msg.tracks[2].states[0].ClearField("center_z")
    data = msg.SerializeToString()
    fast = decode_scenario_fast(data, PLACE)
    assert_same_scenario(fast, decode_scenario_generic(data, PLACE))
    assert fast.tracks.velocity_mps[0, 3, 0] == 0.0 and fast.tracks.xyz_m[2, 0, 2] == 0.0


@pytest.mark.parametrize(
    ("kind", "subtype", "expected"),
    [
        ("lane", 0, MapType.UNKNOWN),
        ("lane", 1, MapType.LANE_FREEWAY),
        ("lane", 3, MapType.LANE_BIKE),
        ("road_line", 0, MapType.UNKNOWN),
        ("road_line", 1, MapType.ROAD_LINE_BROKEN_SINGLE_WHITE),
        ("road_line", 8, MapType.ROAD_LINE_PASSING_DOUBLE_YELLOW),
        ("road_edge", 0, MapType.UNKNOWN),
        ("road_edge", 2, MapType.ROAD_EDGE_MEDIAN),
        ("stop_sign", 0, MapType.STOP_SIGN),
        ("crosswalk", 0, MapType.CROSSWALK),
        ("speed_bump", 0, MapType.SPEED_BUMP),
        ("driveway", 0, MapType.DRIVEWAY),
        ("", 0, MapType.UNKNOWN),
        ("lane", 9, MapType.UNKNOWN),
    ],
)
def test_map_type_mapping(kind: str, subtype: int, expected: MapType) -> None:
    assert map_type_of(kind, subtype) == expected


def test_map_types_decode_from_proto_subtypes() -> None:
    msg = womd_proto.Scenario(scenario_id="m", timestamps_seconds=[0.0])
    msg.tracks.add(id=1).states.add(center_x=1.0, valid=True)
    msg.map_features.add(id=10).lane.type = 0
    msg.map_features.add(id=11).road_line.type = 4
    msg.map_features.add(id=12).road_edge.type = 1
    msg.map_features.add(id=13).stop_sign.position.x = 5.0
    msg.map_features.add(id=14)  # no oneof member at all
    data = msg.SerializeToString()
    for decoded in (decode_scenario_fast(data, PLACE), decode_scenario_generic(data, PLACE, None)):
        assert decoded.map.types.tolist() == [0, 9, 15, 17, 0]
        assert decoded.map.point_offsets.tolist() == [0, 0, 0, 0, 1, 1]
        assert decoded.map.points_m.tolist() == [[5.0, 0.0, 0.0]]


# --- tf.Example ----------------------------------------------------------------------------


def test_tf_example_infers_slots_and_drops_padding(scenarios: list[Scenario]) -> None:
    scenario = scenarios[0]  # 10 tracks
    data = encode_tf_example(scenario, agent_slots=13, roadgraph_samples=1500, signal_slots=5)
    decoded = _decode(data, SourceFormat.TF_EXAMPLE)
    assert decoded.tracks.ids.tolist() == scenario.tracks.ids.tolist()
    assert np.asarray(decoded.extras["slot_index"]).tolist() == list(range(10))
    assert decoded.map.num_features == scenario.map.num_features  # 1500 - 1173 padded samples
    assert decoded.traffic_lights.valid.shape == (91, 5)
    assert decoded.current_time_index == 10 and decoded.timestamps_s.shape == (91,)


def test_tf_example_keeps_slot_order_and_maps_indices() -> None:
    scenario = build_scenario("left_turn", 1)
    # Shuffle the tracks so sdc / tracks_to_predict are not the first slots.
    order = np.array([3, 0, 9, 1, 2, 4, 5, 6, 7, 8])
    tracks = dataclasses.replace(
        scenario.tracks,
        **{
            f.name: getattr(scenario.tracks, f.name)[order]
            for f in dataclasses.fields(scenario.tracks)
        },  # fmt: skip
    )
    inverse = np.argsort(order)
    shuffled = dataclasses.replace(
        scenario,
        tracks=tracks,
        sdc_index=int(inverse[scenario.sdc_index]),
        tracks_to_predict=inverse[scenario.tracks_to_predict],
        extras={},
    )
    decoded = _decode(encode_tf_example(shuffled, agent_slots=12), SourceFormat.TF_EXAMPLE)
    assert decoded.sdc_index == shuffled.sdc_index == 4
    assert decoded.tracks_to_predict.tolist() == sorted(shuffled.tracks_to_predict.tolist())
    assert decoded.objects_of_interest.tolist() == [625, 2694]  # slot order: slots 1 and 3
    assert decoded.tracks.ids[decoded.sdc_index] == 77


def test_both_formats_agree_on_shared_fields(scenarios: list[Scenario]) -> None:
    for scenario in scenarios:
        a = _decode(encode(scenario, SourceFormat.SCENARIO), SourceFormat.SCENARIO)
        b = _decode(encode(scenario, SourceFormat.TF_EXAMPLE), SourceFormat.TF_EXAMPLE)
        assert (a.scenario_id, a.current_time_index, a.sdc_index) == (
            b.scenario_id, b.current_time_index, b.sdc_index,
        )  # fmt: skip
        np.testing.assert_allclose(a.timestamps_s, b.timestamps_s, atol=1e-9)
        assert sorted(a.objects_of_interest.tolist()) == sorted(b.objects_of_interest.tolist())
        assert sorted(a.tracks_to_predict.tolist()) == b.tracks_to_predict.tolist()
        np.testing.assert_array_equal(a.tracks.ids, b.tracks.ids)
        np.testing.assert_array_equal(a.tracks.types, b.tracks.types)
        np.testing.assert_array_equal(a.tracks.valid, b.tracks.valid)
        v = a.tracks.valid
        # tf.Example stores float32: compare with the float32 rounding of the world values.
        np.testing.assert_array_equal(
            a.tracks.xyz_m[v].astype(np.float32), b.tracks.xyz_m[v].astype(np.float32)
        )
        for name in ("size_m", "heading_rad", "velocity_mps"):
            np.testing.assert_array_equal(getattr(a.tracks, name)[v], getattr(b.tracks, name)[v])
        np.testing.assert_array_equal(a.map.ids, b.map.ids)
        np.testing.assert_array_equal(a.map.types, b.map.types)
        np.testing.assert_array_equal(a.map.point_offsets, b.map.point_offsets)
        np.testing.assert_array_equal(a.map.points_m.astype(np.float32), b.map.points_m)
        la, lb = a.traffic_lights, b.traffic_lights
        np.testing.assert_array_equal(lb.valid[:, : la.valid.shape[1]], la.valid)
        assert not lb.valid[:, la.valid.shape[1] :].any()
        np.testing.assert_array_equal(lb.lane_ids[lb.valid], la.lane_ids[la.valid])
        np.testing.assert_array_equal(lb.states[lb.valid], la.states[la.valid])
        np.testing.assert_allclose(
            lb.stop_points_m[lb.valid], la.stop_points_m[la.valid], atol=1e-3
        )


# --- bad content ---------------------------------------------------------------------------


def _random_example() -> bytes:
    example = womd_proto.Example()
    example.features.feature["image/encoded"].bytes_list.value.append(b"\x89PNG")
    example.features.feature["label"].int64_list.value.extend([3, 1, 4])
    return example.SerializeToString()


@pytest.mark.parametrize(
    ("make", "fmt", "reason"),
    [
        (lambda: random.Random(7).randbytes(4000), SourceFormat.SCENARIO, "not a WOMD Scenario"),
        (lambda: random.Random(7).randbytes(4000), SourceFormat.TF_EXAMPLE, "tf.Example"),
        (_random_example, SourceFormat.TF_EXAMPLE, "lacks"),
        (_random_example, SourceFormat.SCENARIO, "not a WOMD Scenario"),
        (
            lambda: womd_proto.Scenario(scenario_id="x").SerializeToString(),
            SourceFormat.SCENARIO,
            "no tracks",
        ),  # fmt: skip
        (lambda: womd_proto.Example().SerializeToString(), SourceFormat.TF_EXAMPLE, "no features"),
    ],
    ids=[
        "bytes-as-scenario",
        "bytes-as-example",
        "foreign-example",
        "example-as-scenario",
        "scenario-without-tracks",
        "empty-example",
    ],  # fmt: skip
)
def test_not_womd(make, fmt: SourceFormat, reason: str) -> None:
    with pytest.raises(NotWomdError) as info:
        _decode(make(), fmt)
    assert str(info.value).startswith(WHERE)
    assert reason in str(info.value)


def _nan_state(scenario: Scenario) -> Scenario:
    xyz = scenario.tracks.xyz_m.copy()
    xyz[2, 40, 1] = np.nan
    return dataclasses.replace(scenario, tracks=dataclasses.replace(scenario.tracks, xyz_m=xyz))


def _inf_map_point(scenario: Scenario) -> Scenario:
    points = scenario.map.points_m.copy()
    points[int(scenario.map.point_offsets[3]) + 2, 0] = np.inf
    return dataclasses.replace(scenario, map=dataclasses.replace(scenario.map, points_m=points))


@pytest.mark.parametrize("fmt", list(SourceFormat))
@pytest.mark.parametrize(
    ("corrupt", "reason"),
    [
        (_nan_state, "non-finite value in valid state of track id 77 (track 2) at step 40"),
        (_inf_map_point, "non-finite coordinate in map feature id 111 (feature 3, point 2)"),
    ],
    ids=["nan-state", "inf-map-point"],
)
def test_non_finite_values(scenarios: list[Scenario], fmt: SourceFormat, corrupt, reason) -> None:
    data = encode(corrupt(scenarios[0]), fmt)
    with pytest.raises(InvalidScenarioError) as info:
        _decode(data, fmt)
    assert str(info.value) == WHERE + reason


def test_nan_in_an_invalid_state_is_fine(scenarios: list[Scenario]) -> None:
    scenario = scenarios[0]
    track, step = 1, 80  # track 1 (id 2694) is invalid from step 62
    assert not scenario.tracks.valid[track, step]
    xyz = scenario.tracks.xyz_m.copy()
    xyz[track, step] = np.nan
    bad = dataclasses.replace(scenario, tracks=dataclasses.replace(scenario.tracks, xyz_m=xyz))
    decoded = _decode(encode_scenario_proto(bad), SourceFormat.SCENARIO)
    assert np.isnan(decoded.tracks.xyz_m[track, step]).all()


def _truncate_steps(scenario: Scenario, steps: int) -> Scenario:
    t = scenario.tracks
    lights = scenario.traffic_lights
    return dataclasses.replace(
        scenario,
        timestamps_s=scenario.timestamps_s[:steps],
        tracks=dataclasses.replace(
            t,
            xyz_m=t.xyz_m[:, :steps],
            size_m=t.size_m[:, :steps],
            heading_rad=t.heading_rad[:, :steps],
            velocity_mps=t.velocity_mps[:, :steps],
            valid=t.valid[:, :steps],
        ),  # fmt: skip
        traffic_lights=dataclasses.replace(
            lights,
            lane_ids=lights.lane_ids[:steps],
            states=lights.states[:steps],
            stop_points_m=lights.stop_points_m[:steps],
            valid=lights.valid[:steps],
        ),  # fmt: skip
    )


@pytest.mark.parametrize("fmt", list(SourceFormat))
def test_wrong_number_of_steps(scenarios: list[Scenario], fmt: SourceFormat) -> None:
    data = encode(_truncate_steps(scenarios[0], 90), fmt)
    with pytest.raises(InvalidScenarioError) as info:
        _decode(data, fmt)
    assert str(info.value) == WHERE + "scenario has 90 steps, WOMD scenarios have 91"


def test_track_with_missing_states() -> None:
    msg = womd_proto.Scenario.FromString(encode_scenario_proto(build_scenario("free_flow", 2)))
    del msg.tracks[3].states[-1]
    with pytest.raises(InvalidScenarioError) as info:
        _decode(msg.SerializeToString(), SourceFormat.SCENARIO)
    assert str(info.value) == WHERE + (
        "track id 4004 (track 3) has 90 states, the scenario has 91 timestamps"
    )


# --- reader API ----------------------------------------------------------------------------


def test_iter_scenarios_yields_bad_records_and_raises_on_broken_framing(
    tmp_path: Path, scenarios: list[Scenario]
) -> None:
    good = encode_scenario_proto(scenarios[1])
    bad = encode_scenario_proto(_nan_state(scenarios[0]))
    path = tmp_path / "mixed.tfrecord"
    framed = encode_record(good) + encode_record(bad) + encode_record(good)
    path.write_bytes(framed + encode_record(good)[:20])
    records = []
    with pytest.raises(CorruptRecordError) as info:
        for record in iter_scenarios(path):
            records.append(record)
    assert [r.index for r in records] == [0, 1, 2]
    assert [r.offset for r in records] == [0, len(good) + 16, len(good) + len(bad) + 32]
    assert records[0].scenario is not None and records[0].error is None
    assert records[1].scenario is None and isinstance(records[1].error, InvalidScenarioError)
    assert str(records[1].error).startswith(f"{path}: record 1 at byte {len(good) + 16}: ")
    assert records[2].scenario is not None
    assert (info.value.record_index, info.value.byte_offset) == (3, len(framed))


def test_detect_format(tmp_path: Path, scenarios: list[Scenario]) -> None:
    for fmt in SourceFormat:
        path = tmp_path / f"{fmt.value}.tfrecord"
        write_records(path, [encode(scenarios[0], fmt)])
        assert detect_format(path) == fmt
    noise = tmp_path / "noise.tfrecord"
    write_records(noise, [random.Random(3).randbytes(500)])
    with pytest.raises(NotWomdError, match=r"noise.tfrecord: record 0 at byte 0: first record"):
        detect_format(noise)
    foreign = tmp_path / "foreign.tfrecord"
    write_records(foreign, [_random_example()])
    with pytest.raises(NotWomdError):
        detect_format(foreign)
    empty = tmp_path / "empty.tfrecord"
    empty.write_bytes(b"")
    with pytest.raises(CorruptRecordError, match="empty file"):
        detect_format(empty)


def test_parse_only_parses_both_formats(scenarios: list[Scenario]) -> None:
    for fmt in SourceFormat:
        parse_only(encode(scenarios[0], fmt), fmt)  # raises on bytes it cannot parse
    with pytest.raises(DecodeError):
        parse_only(b"\x0a\xff\xff", SourceFormat.TF_EXAMPLE)


def test_message_classes_live_in_a_private_pool() -> None:
    assert womd_proto.Scenario.DESCRIPTOR.full_name == "rap.womd.Scenario"
    assert womd_proto.Example.DESCRIPTOR.full_name == "rap.tfexample.Example"
    with pytest.raises(KeyError):
        descriptor_pool.Default().FindMessageTypeByName("rap.womd.Scenario")


def test_packed_float_bytes_are_little_endian_float32(scenarios: list[Scenario]) -> None:
    # The first packed FloatList value of a tf.Example equals struct's reading of its bytes.
    data = encode(scenarios[0], SourceFormat.TF_EXAMPLE)
    example = womd_proto.Example.FromString(data)
    xs = example.features.feature["roadgraph_samples/xyz"].float_list.value
    packed = struct.pack(f"<{len(xs)}f", *xs)
    assert packed in data


# --- fuzzing: random byte changes ----------------------------------------------------------


def _mutations(base: bytes, seed: int, trials: int) -> Iterator[bytes]:
    rng = random.Random(seed)
    for _ in range(trials):
        data = bytearray(base)
        for _ in range(rng.choice([1, 1, 2, 5])):
            data[rng.randrange(len(data))] = rng.randrange(256)
        yield bytes(data)


def _outcome(fn, data: bytes) -> tuple[Scenario | None, Exception | None]:
    try:
        return fn(data, PLACE), None
    except (NotWomdError, InvalidScenarioError) as exc:
        return None, exc


@pytest.mark.parametrize("seed", [0, 1])
def test_fuzzed_scenarios_decode_as_the_generic_path_says(seed: int) -> None:
    # Whatever the damage, the fast decoder (with its fallback) gives the generic decoder's
    # arrays or the generic decoder's error, never a crash or other numbers.
    from preprocess.womd.scenario_proto import decode_scenario

    base = encode_scenario_proto(build_scenario("left_turn", 1))
    outcomes = {"same": 0, "error": 0}
    for data in _mutations(base, seed, 150):
        fast, fast_error = _outcome(decode_scenario, data)
        generic, generic_error = _outcome(decode_scenario_generic, data)
        if generic_error is not None or fast_error is not None:
            assert repr(fast_error) == repr(generic_error)
            outcomes["error"] += 1
        else:
            assert fast is not None and generic is not None
            assert_same_scenario(fast, generic)
            outcomes["same"] += 1
    assert outcomes["same"] > 50 and outcomes["error"] > 20  # both kinds were exercised


def test_fuzzed_tf_examples_decode_or_raise_input_errors() -> None:
    base = encode(build_scenario("pedestrian", 3), SourceFormat.TF_EXAMPLE)
    errors = 0
    for data in _mutations(base, 2, 150):
        try:
            _decode(data, SourceFormat.TF_EXAMPLE)
        except (NotWomdError, InvalidScenarioError):
            errors += 1
    assert 0 < errors < 150


def test_unknown_object_type_and_signal_state_codes(scenarios: list[Scenario]) -> None:
    msg = womd_proto.Scenario.FromString(encode_scenario_proto(scenarios[0]))
    msg.tracks[4].object_type = 9
    with pytest.raises(InvalidScenarioError) as info:
        _decode(msg.SerializeToString(), SourceFormat.SCENARIO)
    assert str(info.value) == WHERE + (
        "track id 1502 (track 4) has object_type 9, not an ObjectType code (0-4)"
    )
    msg = womd_proto.Scenario.FromString(encode_scenario_proto(scenarios[0]))
    msg.dynamic_map_states[12].lane_states[2].state = 300
    with pytest.raises(InvalidScenarioError) as info:
        _decode(msg.SerializeToString(), SourceFormat.SCENARIO)
    assert str(info.value) == WHERE + (
        "traffic-light state 300 at step 12, slot 2 is not a SignalState code (0-8)"
    )
    example = womd_proto.Example.FromString(encode(scenarios[0], SourceFormat.TF_EXAMPLE))
    example.features.feature["state/type"].float_list.value[4] = 2.5
    with pytest.raises(InvalidScenarioError, match=r"track id 1502 \(track 4\) has state/type 2.5"):
        _decode(example.SerializeToString(), SourceFormat.TF_EXAMPLE)
