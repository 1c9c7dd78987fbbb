"""The three real WOMD records (../shared/womd-samples): known answers, and cross-checks
against TensorFlow where it is installed. Skips when the records are absent.

Where each pinned number comes from (none from our decoder):
- [README]: the records' own README (../shared/womd-samples/README.md), written from the
  published test data, not from this project's code.
- [protobuf]: Google's protobuf runtime parsing the record (`womd_proto.Scenario.FromString`,
  the C/upb parser; the field numbers are those of waymo.open_dataset's scenario.proto), read
  attribute by attribute. `test_scenario_pins_match_protobuf_parse` re-derives every such
  number from the parsed message, so they are checked on every run, not trusted.
- [tensorflow]: TensorFlow's own tf.train.Example parse, re-derived in
  `test_tf_example_pins_match_tensorflow` (skipped without TensorFlow; the same numbers
  also come out of the protobuf runtime there).
- [ours]: a fact of our representation (a mapping or grouping rule of docs/formats.md), not
  of the record; checked against the raw fields it comes from where noted.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from preprocess.womd import proto as womd_proto
from preprocess.womd.checks import RecordPlace
from preprocess.womd.reader import detect_format, iter_scenarios
from preprocess.womd.scenario import MapType, Scenario, SourceFormat
from preprocess.womd.scenario_fast import decode_scenario_fast
from preprocess.womd.scenario_proto import decode_scenario_generic, encode_scenario_proto
from preprocess.womd.tfrecord import iter_records
from preprocess.womd.wire import read_varint, skip_field
from tests.preprocess.womd_asserts import assert_same_scenario

FILES = ("scenario_regular", "scenario_interactive", "tf_example_interactive")
_CACHE: dict[str, Scenario] = {}

# Pinned numbers that the README does not give, with the independent parse they come from
# (re-derived from it by the tests named in the module docstring).
REGULAR_PINS: dict[str, object] = {  # [protobuf]
    "first_ids": [1580, 1584, 1587, 1588, 1594],  # tracks[0:5].id
    "type_counts": [0, 70, 10, 3, 0],  # tracks[*].object_type
    "valid_states": 4596,  # tracks[*].states[*].valid
    "timestamps": [0.0, 0.10002, 1.00001, 9.00004],  # timestamps_seconds[0, 1, 10, 90]
    "xyz_0_0": [-7792.00341796875, -6685.171875, -184.56889502760163],  # states[0].center_*
    "map_points": 19636,  # polyline / polygon points, one per stop sign
}
INTERACTIVE_PINS: dict[str, object] = {  # [protobuf]
    "type_counts": [0, 189, 68, 0, 0],
    "valid_states": 8568,
    "xy_0_0": [6395.57421875, 754.5877075195312],
    "velocity_0_0": [0.05859375, -1.1376953125],
}
TF_PINS: dict[str, object] = {  # [tensorflow]
    "ooi_ids": [7, 333],  # state/id at the state/objects_of_interest slots
    "timestamps": [0.0, 0.099979, 0.99921],  # max of state/*/timestamp_micros per step, in s
    "xy_0_0": [-344.7308044433594, -393.0722961425781],  # state/past/x, y of slot 0, step 0
    "xy_0_10": [-348.28179931640625, -401.156005859375],  # state/current/x, y of slot 0
    "map_features": 254,  # runs of equal roadgraph_samples/id among the valid samples
    "map_type_counts": [0, 0, 123, 8, 0, 0, 18, 48, 0, 0, 0, 11, 1, 0, 0, 39, 6],
    "lane_ids_current": [231, 236, 237, 346, 347, 348, 351, 352, 353, 354, 355],
}


def _scenario(samples: Path, name: str) -> Scenario:
    if name not in _CACHE:
        records = list(iter_scenarios(samples / f"{name}.tfrecord"))
        assert len(records) == 1 and records[0].error is None
        assert records[0].scenario is not None
        _CACHE[name] = records[0].scenario
    return _CACHE[name]


def test_formats_are_detected(womd_samples: Path) -> None:
    assert [detect_format(womd_samples / f"{n}.tfrecord") for n in FILES] == [
        SourceFormat.SCENARIO,
        SourceFormat.SCENARIO,
        SourceFormat.TF_EXAMPLE,
    ]


def test_regular_scenario_known_answers(womd_samples: Path) -> None:
    s = _scenario(womd_samples, "scenario_regular")
    assert s.scenario_id == "637f20cafde22ff8"  # [README]
    assert s.tracks.ids.shape == (83,) and s.tracks.valid.shape == (83, 91)  # [README]
    assert (s.current_time_index, s.sdc_index) == (10, 82)  # [README]
    assert s.objects_of_interest.tolist() == []  # [README]
    assert s.tracks_to_predict.tolist() == [72, 43, 42]  # [README]
    assert np.asarray(s.extras["difficulty"]).tolist() == [1, 1, 2]  # [README]
    assert s.tracks.ids[:5].tolist() == REGULAR_PINS["first_ids"]  # [protobuf]
    assert np.bincount(s.tracks.types, minlength=5).tolist() == REGULAR_PINS["type_counts"]
    assert int(s.tracks.valid.sum()) == REGULAR_PINS["valid_states"]  # [protobuf]
    # Timestamps are jittered, not exactly 0.1 s apart ([README] for 0 and 0.10002).
    assert s.timestamps_s[[0, 1, 10, 90]].tolist() == REGULAR_PINS["timestamps"]
    # Track 0, step 0, exactly as stored (doubles for the centre, float32 for the rest).
    assert s.tracks.xyz_m[0, 0].tolist() == REGULAR_PINS["xyz_0_0"]  # [protobuf]
    assert s.tracks.size_m[0, 0].tolist() == pytest.approx([4.77667904, 2.06968188, 1.53438318])
    assert float(s.tracks.heading_rad[0, 0]) == pytest.approx(-1.54528213)  # [protobuf]
    assert s.tracks.valid[0, 0]
    assert s.map.num_features == 301  # [README]
    assert s.map.points_m.shape == (REGULAR_PINS["map_points"], 3)  # [protobuf]
    # [ours]: our MapType of each feature (docs/formats.md); the kinds are [README] (see
    # test_regular_map_counts_by_proto_kind), the lane/line/edge subtypes [protobuf].
    assert dict(Counter(MapType(t).name for t in s.map.types.tolist())) == {
        "LANE_SURFACE_STREET": 198,
        "LANE_BIKE": 1,
        "ROAD_LINE_BROKEN_SINGLE_WHITE": 24,
        "ROAD_LINE_SOLID_SINGLE_WHITE": 18,
        "ROAD_LINE_SOLID_SINGLE_YELLOW": 17,
        "ROAD_EDGE_BOUNDARY": 15,
        "ROAD_EDGE_MEDIAN": 13,
        "STOP_SIGN": 8,
        "CROSSWALK": 4,
        "SPEED_BUMP": 3,
    }
    lights = s.traffic_lights  # [protobuf], all of it: dynamic_map_states[t].lane_states
    assert lights.valid.shape == (91, 12) and int(lights.valid.sum()) == 1092
    assert lights.lane_ids[0].tolist() == [
        431,
        432,
        443,
        445,
        446,
        447,
        448,
        449,
        450,
        455,
        456,
        457,
    ]
    assert lights.states[0].tolist() == [0, 0, 4, 4, 0, 0, 4, 4, 0, 1, 1, 0]
    assert lights.stop_points_m[0, 0].tolist() == [
        -7811.1817935320987, -6717.7573872755256, -185.15017390612329,
    ]  # fmt: skip


def test_regular_map_counts_by_proto_kind(womd_samples: Path) -> None:
    data = next(iter_records(womd_samples / "scenario_regular.tfrecord")).data
    msg = womd_proto.Scenario.FromString(data)
    kinds = Counter(f.WhichOneof("feature_data") for f in msg.map_features)
    assert kinds == {"lane": 199, "road_line": 59, "road_edge": 28, "stop_sign": 8,
                     "crosswalk": 4, "speed_bump": 3}  # fmt: skip
    assert len(msg.dynamic_map_states) == 91


def test_interactive_scenario_known_answers(womd_samples: Path) -> None:
    s = _scenario(womd_samples, "scenario_interactive")
    assert s.scenario_id == "ee519cf571686d19"  # [README]
    assert s.tracks.ids.shape == (257,) and s.sdc_index == 256  # [README]
    assert s.objects_of_interest.tolist() == [625, 2694]  # [README]
    assert np.flatnonzero(np.isin(s.tracks.ids, s.objects_of_interest)).tolist() == [18, 234]
    assert s.tracks_to_predict.tolist() == [18, 234, 229, 26]  # [README]
    assert (s.current_time_index, s.timestamps_s.shape) == (10, (91,))  # [protobuf]
    assert np.bincount(s.tracks.types, minlength=5).tolist() == INTERACTIVE_PINS["type_counts"]
    assert int(s.tracks.valid.sum()) == INTERACTIVE_PINS["valid_states"]  # [protobuf]
    assert s.tracks.xyz_m[0, 0, :2].tolist() == INTERACTIVE_PINS["xy_0_0"]  # [protobuf]
    assert s.tracks.velocity_mps[0, 0].tolist() == INTERACTIVE_PINS["velocity_0_0"]
    assert s.map.num_features == 215  # [README]
    assert s.traffic_lights.valid.shape == (91, 0)  # [protobuf]: no lane_states at all


def test_interactive_record_carries_unknown_field_3(womd_samples: Path) -> None:
    data = next(iter_records(womd_samples / "scenario_interactive.tfrecord")).data
    fields: list[int] = []
    pos = 0
    while pos < len(data) and len(fields) < 400:  # top-level keys until field 3 shows up
        key = data[pos]
        fields.append(key >> 3)
        if key >> 3 == 3:
            break
        pos = skip_field(data, read_varint(data, pos)[1], key & 7)
    assert 3 in fields  # ...and both decoders above tolerated it


def test_tf_example_known_answers(womd_samples: Path) -> None:
    s = _scenario(womd_samples, "tf_example_interactive")
    assert s.scenario_id == "a3bb37c25ce56418"  # [README]
    assert s.tracks.ids.shape == (128,)  # [README] 128 slots, [tensorflow] all hold an agent
    assert np.asarray(s.extras["slot_index"]).tolist() == list(range(128))
    assert np.flatnonzero(np.isin(s.tracks.ids, s.objects_of_interest)).tolist() == [0, 7]
    assert s.objects_of_interest.tolist() == TF_PINS["ooi_ids"]  # [tensorflow] state/id
    assert s.tracks_to_predict.tolist() == list(range(8))  # [README]
    assert s.sdc_index == 8  # [README]
    assert s.current_time_index == 10  # [tensorflow]: 10 past steps
    assert s.timestamps_s[[0, 1, 10]].tolist() == pytest.approx(TF_PINS["timestamps"])
    assert s.tracks.xyz_m[0, 0, :2].tolist() == TF_PINS["xy_0_0"]  # [tensorflow]
    assert s.tracks.xyz_m[0, 10, :2].tolist() == TF_PINS["xy_0_10"]  # [tensorflow]
    assert s.map.points_m.shape == (20000, 3)  # [README] 20000 roadgraph samples
    # [ours]: features are runs of equal roadgraph_samples/id (docs/formats.md), their type
    # the run's first roadgraph_samples/type; both re-derived from TensorFlow's parse.
    assert s.map.num_features == TF_PINS["map_features"]
    assert np.bincount(s.map.types, minlength=17).tolist() == TF_PINS["map_type_counts"]
    lights = s.traffic_lights
    assert lights.valid.shape == (91, 16)  # [README] 16 traffic-light slots
    assert lights.lane_ids[10, :11].tolist() == TF_PINS["lane_ids_current"]  # [tensorflow]
    assert not lights.valid[10, 11:].any() and (lights.lane_ids[10, 11:] == -1).all()


@pytest.mark.parametrize("name", ["scenario_regular", "scenario_interactive"])
def test_fast_path_equals_generic_path_on_real_records(womd_samples: Path, name: str) -> None:
    data = next(iter_records(womd_samples / f"{name}.tfrecord")).data
    place = RecordPlace(name, 0, 0)
    generic = decode_scenario_generic(data, place)
    assert_same_scenario(decode_scenario_fast(data, place), generic)
    # And the encoder writes the real scenario back losslessly (for the fields we keep).
    assert_same_scenario(decode_scenario_generic(encode_scenario_proto(generic), place), generic)


# --- TensorFlow cross-checks (skipped where TensorFlow is not installed) --------------------


def _tf():  # the tensorflow module, or a skip
    return pytest.importorskip("tensorflow", reason="TensorFlow not installed")


def test_tfrecord_bytes_match_tensorflow(womd_samples: Path) -> None:
    tf = _tf()
    for name in FILES:
        path = womd_samples / f"{name}.tfrecord"
        ours = [r.data for r in iter_records(path)]
        theirs = [bytes(t.numpy()) for t in tf.data.TFRecordDataset(str(path))]
        assert ours == theirs, name


def test_tf_example_values_match_tensorflow(womd_samples: Path) -> None:
    tf = _tf()
    data = next(iter_records(womd_samples / "tf_example_interactive.tfrecord")).data
    feature = tf.train.Example.FromString(data).features.feature

    def floats(key: str) -> np.ndarray:
        return np.asarray(feature[key].float_list.value, dtype=np.float32)

    s = _scenario(womd_samples, "tf_example_interactive")
    for ours, key in [
        (s.tracks.xyz_m[..., 0], "x"),
        (s.tracks.xyz_m[..., 1], "y"),
        (s.tracks.heading_rad, "bbox_yaw"),
        (s.tracks.velocity_mps[..., 0], "velocity_x"),
        (s.tracks.size_m[..., 1], "width"),
    ]:
        theirs = np.concatenate(
            [floats(f"state/{p}/{key}").reshape(128, -1) for p in ("past", "current", "future")],
            axis=1,
        )
        np.testing.assert_array_equal(ours.astype(np.float32), theirs, err_msg=key)
    np.testing.assert_array_equal(
        s.map.points_m.astype(np.float32), floats("roadgraph_samples/xyz").reshape(-1, 3)
    )
    assert s.scenario_id == feature["scenario/id"].bytes_list.value[0].decode()


# --- Golden output on the real records ------------------------------------------------------

REAL_DIGESTS = {
    ("interactive", "scenario_interactive.tfrecord"): (1, "06c4eeb26e66c24a"),
    ("interactive", "scenario_regular.tfrecord"): (0, "f73a708af798dd4b"),
    ("interactive", "tf_example_interactive.tfrecord"): (1, "9c156832dc83a69c"),
    ("sdc", "scenario_interactive.tfrecord"): (4, "e6e6dc962f62febe"),
    ("sdc", "scenario_regular.tfrecord"): (3, "14c837cdcc437daa"),
    ("sdc", "tf_example_interactive.tfrecord"): (8, "ef209d587091e664"),
}
"""(samples, digest of the shard's arrays) per pair mode and file, as the code before the
preprocessing speed work (262ef05) wrote them: the optimised pipeline must match bit for bit.
These are our own output, not an outside answer; regenerate as tests/preprocess/shard_digest.py
says, and only for a change meant to alter the output."""


def test_real_record_shards_are_bit_identical_to_the_pinned_output(
    womd_samples: Path, tmp_path: Path
) -> None:
    from tests.preprocess.shard_digest import shard_digests

    files = [womd_samples / f"{name}.tfrecord" for name in sorted(FILES)]
    assert shard_digests(files, tmp_path) == REAL_DIGESTS


# --- Where the pinned numbers come from: re-derived from independent parses ---------------


def _message(samples: Path, name: str) -> Any:  # a parsed womd_proto.Scenario
    data = next(iter_records(samples / f"{name}.tfrecord")).data
    return womd_proto.Scenario.FromString(data)


def _map_point_count(msg: Any) -> int:
    total = 0
    for feature in msg.map_features:
        kind = feature.WhichOneof("feature_data")
        member = getattr(feature, kind)
        if kind == "stop_sign":
            total += 1
        else:
            total += len(member.polygon if hasattr(member, "polygon") else member.polyline)
    return total


def test_scenario_pins_match_protobuf_parse(womd_samples: Path) -> None:
    """The [protobuf] numbers, read from Google's protobuf parse of the records."""
    msg = _message(womd_samples, "scenario_regular")
    state = msg.tracks[0].states[0]
    types = Counter(t.object_type for t in msg.tracks)
    assert {
        "first_ids": [t.id for t in msg.tracks[:5]],
        "type_counts": [types.get(k, 0) for k in range(5)],
        "valid_states": sum(s.valid for t in msg.tracks for s in t.states),
        "timestamps": [msg.timestamps_seconds[i] for i in (0, 1, 10, 90)],
        "xyz_0_0": [state.center_x, state.center_y, state.center_z],
        "map_points": _map_point_count(msg),
    } == REGULAR_PINS
    assert [state.length, state.width, state.height] == pytest.approx(
        [4.77667904, 2.06968188, 1.53438318]
    )
    assert state.heading == pytest.approx(-1.54528213)
    first = msg.dynamic_map_states[0].lane_states
    assert len(first) == 12 and [ls.lane for ls in first][:3] == [431, 432, 443]
    assert [ls.state for ls in first] == [0, 0, 4, 4, 0, 0, 4, 4, 0, 1, 1, 0]
    assert sum(len(d.lane_states) for d in msg.dynamic_map_states) == 1092
    stop = first[0].stop_point
    assert [stop.x, stop.y, stop.z] == [-7811.1817935320987, -6717.7573872755256,
                                        -185.15017390612329]  # fmt: skip

    msg = _message(womd_samples, "scenario_interactive")
    state = msg.tracks[0].states[0]
    types = Counter(t.object_type for t in msg.tracks)
    assert {
        "type_counts": [types.get(k, 0) for k in range(5)],
        "valid_states": sum(s.valid for t in msg.tracks for s in t.states),
        "xy_0_0": [state.center_x, state.center_y],
        "velocity_0_0": [state.velocity_x, state.velocity_y],
    } == INTERACTIVE_PINS
    assert (msg.current_time_index, len(msg.timestamps_seconds)) == (10, 91)
    assert sum(len(d.lane_states) for d in msg.dynamic_map_states) == 0


def test_tf_example_pins_match_tensorflow(womd_samples: Path) -> None:
    """The [tensorflow] numbers, read from TensorFlow's parse of the tf.Example."""
    tf = _tf()
    data = next(iter_records(womd_samples / "tf_example_interactive.tfrecord")).data
    feature = tf.train.Example.FromString(data).features.feature

    def ints(key: str) -> np.ndarray:
        return np.asarray(feature[key].int64_list.value, dtype=np.int64)

    def floats(key: str) -> np.ndarray:
        return np.asarray(feature[key].float_list.value, dtype=np.float32)

    ids = floats("state/id")
    micros = np.concatenate(
        [ints(f"state/{p}/timestamp_micros").reshape(128, -1) for p in ("past", "current")],
        axis=1,
    ).max(axis=0)
    valid = ints("roadgraph_samples/valid") > 0
    run_ids = ints("roadgraph_samples/id")[valid]
    starts = np.flatnonzero(np.r_[True, run_ids[1:] != run_ids[:-1]])
    run_types = ints("roadgraph_samples/type")[valid][starts]
    lanes = ints("traffic_light_state/current/id")
    assert {
        "ooi_ids": ids[ints("state/objects_of_interest") > 0].astype(int).tolist(),
        "timestamps": pytest.approx((micros[[0, 1, 10]] * 1e-6).tolist()),
        "xy_0_0": [float(floats("state/past/x")[0]), float(floats("state/past/y")[0])],
        "xy_0_10": [float(floats("state/current/x")[0]), float(floats("state/current/y")[0])],
        "map_features": int(starts.size),
        "map_type_counts": np.bincount(run_types, minlength=17).tolist(),
        "lane_ids_current": lanes[ints("traffic_light_state/current/valid") > 0].tolist(),
    } == TF_PINS
    assert (len(floats("state/past/x")) // 128, int((ids != -1).sum())) == (10, 128)
