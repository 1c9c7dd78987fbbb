"""The three real WOMD records (../shared/womd-samples): known answers, and cross-checks
against TensorFlow where it is installed. Skips when the records are absent."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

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
    assert s.scenario_id == "637f20cafde22ff8"
    assert s.tracks.ids.shape == (83,) and s.tracks.valid.shape == (83, 91)
    assert (s.current_time_index, s.sdc_index) == (10, 82)
    assert s.objects_of_interest.tolist() == []
    assert s.tracks_to_predict.tolist() == [72, 43, 42]
    assert np.asarray(s.extras["difficulty"]).tolist() == [1, 1, 2]
    assert s.tracks.ids[:5].tolist() == [1580, 1584, 1587, 1588, 1594]
    assert np.bincount(s.tracks.types, minlength=5).tolist() == [0, 70, 10, 3, 0]
    assert int(s.tracks.valid.sum()) == 4596
    # Timestamps are jittered, not exactly 0.1 s apart.
    assert s.timestamps_s[[0, 1, 10, 90]].tolist() == [0.0, 0.10002, 1.00001, 9.00004]
    # Track 0, step 0, exactly as stored (doubles for the centre, float32 for the rest).
    assert s.tracks.xyz_m[0, 0].tolist() == [-7792.00341796875, -6685.171875, -184.56889502760163]
    assert s.tracks.size_m[0, 0].tolist() == pytest.approx([4.77667904, 2.06968188, 1.53438318])
    assert float(s.tracks.heading_rad[0, 0]) == pytest.approx(-1.54528213)
    assert s.tracks.valid[0, 0]
    assert s.map.num_features == 301
    assert s.map.points_m.shape == (19636, 3)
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
    lights = s.traffic_lights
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
    assert s.scenario_id == "ee519cf571686d19"
    assert s.tracks.ids.shape == (257,) and s.sdc_index == 256
    assert s.objects_of_interest.tolist() == [625, 2694]
    assert np.flatnonzero(np.isin(s.tracks.ids, s.objects_of_interest)).tolist() == [18, 234]
    assert s.tracks_to_predict.tolist() == [18, 234, 229, 26]
    assert (s.current_time_index, s.timestamps_s.shape) == (10, (91,))
    assert np.bincount(s.tracks.types, minlength=5).tolist() == [0, 189, 68, 0, 0]
    assert int(s.tracks.valid.sum()) == 8568
    assert s.tracks.xyz_m[0, 0, :2].tolist() == [6395.57421875, 754.5877075195312]
    assert s.tracks.velocity_mps[0, 0].tolist() == [0.05859375, -1.1376953125]
    assert s.map.num_features == 215
    assert s.traffic_lights.valid.shape == (91, 0)  # no signals in this record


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
    assert s.scenario_id == "a3bb37c25ce56418"
    assert s.tracks.ids.shape == (128,)  # every one of the 128 slots holds an agent
    assert np.asarray(s.extras["slot_index"]).tolist() == list(range(128))
    assert np.flatnonzero(np.isin(s.tracks.ids, s.objects_of_interest)).tolist() == [0, 7]
    assert s.objects_of_interest.tolist() == [7, 333]
    assert s.tracks_to_predict.tolist() == list(range(8))
    assert s.sdc_index == 8
    assert s.current_time_index == 10
    assert s.timestamps_s[[0, 1, 10]].tolist() == pytest.approx([0.0, 0.099979, 0.99921])
    assert s.tracks.xyz_m[0, 0, :2].tolist() == [-344.7308044433594, -393.0722961425781]
    assert s.tracks.xyz_m[0, 10, :2].tolist() == [-348.28179931640625, -401.156005859375]
    assert s.map.points_m.shape == (20000, 3)  # N inferred from the record
    assert s.map.num_features == 254
    assert np.bincount(s.map.types, minlength=17).tolist() == [
        0, 0, 123, 8, 0, 0, 18, 48, 0, 0, 0, 11, 1, 0, 0, 39, 6,
    ]  # fmt: skip
    lights = s.traffic_lights
    assert lights.valid.shape == (91, 16)
    assert lights.lane_ids[10, :11].tolist() == [231, 236, 237, 346, 347, 348, 351, 352, 353,
                                                 354, 355]  # fmt: skip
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
speed work of issue 6 (262ef05) wrote them: the optimised pipeline must match bit for bit.
These are our own output, not an outside answer; regenerate as tests/preprocess/shard_digest.py
says, and only for a change meant to alter the output."""


def test_real_record_shards_are_bit_identical_to_the_pinned_output(
    womd_samples: Path, tmp_path: Path
) -> None:
    from tests.preprocess.shard_digest import shard_digests

    files = [womd_samples / f"{name}.tfrecord" for name in sorted(FILES)]
    assert shard_digests(files, tmp_path) == REAL_DIGESTS
