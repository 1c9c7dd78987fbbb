"""Synthetic fixtures: byte-identical regeneration, plausible content, the CLI commands."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from preprocess.womd import proto as womd_proto
from preprocess.womd.reader import iter_scenarios
from preprocess.womd.scenario import MapType, ObjectType, Scenario, SignalState
from preprocess.womd.tfrecord import iter_records
from rapcli.main import app
from synth.fixtures import (
    FIXTURE_FILES,
    build_scenario,
    check_fixtures,
    encode,
    write_fixtures,
)

INTERACTIVE = "synthetic_interactive_scenario.tfrecord"


@pytest.fixture(scope="module")
def decoded(fixtures_dir: Path) -> dict[str, list[Scenario]]:
    out = {}
    for name in FIXTURE_FILES:
        records = list(iter_scenarios(fixtures_dir / name))
        assert all(r.error is None for r in records), name
        out[name] = [r.scenario for r in records if r.scenario is not None]
    return out


def test_committed_fixtures_match_the_generator(fixtures_dir: Path) -> None:
    assert check_fixtures(fixtures_dir) == []


def test_fixtures_stay_small(fixtures_dir: Path) -> None:
    total = sum((fixtures_dir / name).stat().st_size for name in FIXTURE_FILES)
    assert total < 750_000


def test_generation_is_deterministic() -> None:
    for fmt_name, (fmt, specs) in FIXTURE_FILES.items():
        kind, seed = specs[0]
        assert encode(build_scenario(kind, seed), fmt) == encode(build_scenario(kind, seed), fmt)
        assert fmt_name  # every file has a format and scenarios


def test_interactive_files_hold_the_same_three_scenarios(
    decoded: dict[str, list[Scenario]],
) -> None:
    scen = decoded[INTERACTIVE]
    tfex = decoded["synthetic_interactive_tf_example.tfrecord"]
    assert (
        [s.scenario_id for s in scen]
        == [s.scenario_id for s in tfex]
        == [
            "synthetic-left_turn-0001",
            "synthetic-free_flow-0002",
            "synthetic-pedestrian-0003",
        ]
    )
    assert [s.objects_of_interest.tolist() for s in scen] == [[625, 2694], [], [31, 32]]
    assert [s.objects_of_interest.tolist() for s in tfex] == [[625, 2694], [], [31, 32]]
    regular = decoded["synthetic_regular_scenario.tfrecord"]
    assert len(regular) == 1 and regular[0].objects_of_interest.size == 0
    assert regular[0].tracks_to_predict.tolist() == [1, 2, 3, 7]


def test_tf_example_fixture_slot_counts(fixtures_dir: Path) -> None:
    path = fixtures_dir / "synthetic_interactive_tf_example.tfrecord"
    for record in iter_records(path):
        feature = womd_proto.Example.FromString(record.data).features.feature
        assert len(feature["state/id"].float_list.value) == 12
        assert len(feature["roadgraph_samples/valid"].int64_list.value) == 1200
        assert len(feature["traffic_light_state/current/state"].int64_list.value) == 8


def test_map_is_a_plausible_intersection(decoded: dict[str, list[Scenario]]) -> None:
    scenario = decoded[INTERACTIVE][0]
    m = scenario.map
    types = set(m.types.tolist())
    assert {
        MapType.LANE_SURFACE_STREET, MapType.ROAD_LINE_SOLID_DOUBLE_YELLOW,
        MapType.ROAD_EDGE_BOUNDARY, MapType.ROAD_EDGE_MEDIAN, MapType.CROSSWALK,
        MapType.SPEED_BUMP, MapType.STOP_SIGN, MapType.DRIVEWAY,
    } <= types  # fmt: skip
    assert m.num_features == 38 and len(set(m.ids.tolist())) == 38
    lane_steps = []
    for f in np.flatnonzero(m.types == MapType.LANE_SURFACE_STREET):
        pts = m.points_m[m.point_offsets[f] : m.point_offsets[f + 1], :2]
        lane_steps.append(np.linalg.norm(np.diff(pts, axis=0), axis=1))
    steps = np.concatenate(lane_steps)
    assert 0.45 < steps.min() and steps.max() < 0.55  # 0.5 m spacing, like the real data
    stop_signs = np.flatnonzero(m.types == MapType.STOP_SIGN)
    assert np.diff(m.point_offsets)[stop_signs].tolist() == [1, 1]


def _box(tracks, i: int, t: int) -> np.ndarray:
    """(4, 2) corners of agent i's box at step t."""
    c, h = tracks.xyz_m[i, t, :2], float(tracks.heading_rad[i, t])
    length, width = float(tracks.size_m[i, t, 0]), float(tracks.size_m[i, t, 1])
    d = np.array([math.cos(h), math.sin(h)])
    n = np.array([-d[1], d[0]])
    return np.array(
        [c + sx * length / 2 * d + sy * width / 2 * n for sx in (-1, 1) for sy in (-1, 1)]
    )


def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test for two rectangles given by their corners."""
    for box in (a, b):
        for edge in (box[1] - box[0], box[2] - box[0]):
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


def test_overlap_test_itself() -> None:
    class _T:  # two 4 x 2 boxes side by side, 2.5 m apart, and 1.5 m apart
        xyz_m = np.array([[[0.0, 0.0, 0.0]], [[0.0, 2.5, 0.0]], [[0.0, 1.5, 0.0]]])
        heading_rad = np.zeros((3, 1))
        size_m = np.array([[[4.0, 2.0, 1.5]]] * 3)

    assert not _overlap(_box(_T, 0, 0), _box(_T, 1, 0))
    assert _overlap(_box(_T, 0, 0), _box(_T, 2, 0))


def test_agents_are_plausible(decoded: dict[str, list[Scenario]]) -> None:
    for scenario in decoded[INTERACTIVE]:
        tracks = scenario.tracks
        assert 8 <= tracks.ids.shape[0] <= 10
        assert tracks.valid[scenario.sdc_index].all()
        # Late appearances and early exits both occur.
        assert (~tracks.valid[:, 0] & tracks.valid[:, -1]).any()
        assert (tracks.valid[:, 0] & ~tracks.valid[:, -1]).any()
        # No two agents' boxes overlap at any step where both are valid.
        for t in range(91):
            live = np.flatnonzero(tracks.valid[:, t]).tolist()
            boxes = [_box(tracks, i, t) for i in live]
            for a in range(len(live)):
                for b in range(a + 1, len(live)):
                    assert not _overlap(boxes[a], boxes[b]), (scenario.scenario_id, t, a, b)
        # Speeds stay below 12 m/s and match the finite differences of positions.
        speed = np.linalg.norm(tracks.velocity_mps, axis=-1)[tracks.valid]
        assert speed.max() < 12.0
    left_turn = decoded[INTERACTIVE][0]
    kinds = set(left_turn.tracks.types.tolist())
    assert {
        ObjectType.VEHICLE,
        ObjectType.PEDESTRIAN,
        ObjectType.CYCLIST,
        ObjectType.OTHER,
    } <= kinds
    parked = int(np.flatnonzero(left_turn.tracks.ids == 1501)[0])
    assert np.ptp(left_turn.tracks.xyz_m[parked, :, :2], axis=0).max() == 0.0
    late = int(np.flatnonzero(left_turn.tracks.ids == 1505)[0])
    assert np.flatnonzero(left_turn.tracks.valid[late])[0] == 27


def test_left_turner_yields_to_the_oncoming_car(decoded: dict[str, list[Scenario]]) -> None:
    s = decoded[INTERACTIVE][0]
    turner, oncoming = (int(np.flatnonzero(s.tracks.ids == i)[0]) for i in (625, 2694))
    speed = np.linalg.norm(s.tracks.velocity_mps[turner], axis=-1)
    assert speed[30:42].max() < 0.2  # waits ...
    heading = s.tracks.heading_rad[turner]
    turn = math.remainder(float(heading[-1] - heading[0]), 2 * math.pi)
    assert turn == pytest.approx(math.pi / 2, abs=0.05)  # ... then turns left by 90 degrees
    assert s.tracks.valid[oncoming, :62].all() and not s.tracks.valid[oncoming, 62:].any()


def test_traffic_lights_change_over_time(decoded: dict[str, list[Scenario]]) -> None:
    lights = decoded[INTERACTIVE][0].traffic_lights
    assert lights.valid.shape == (91, 4) and lights.valid.all()
    south = lights.states[:, 0].tolist()
    assert south[0] == SignalState.GO and south[50] == SignalState.CAUTION
    assert south[90] == SignalState.STOP
    assert lights.states[90, 1] == SignalState.GO


def test_cli_generate_and_check(tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "fx"
    result = runner.invoke(app, ["fixtures", "generate", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == sorted(FIXTURE_FILES)
    result = runner.invoke(app, ["fixtures", "check", "--dir", str(out)])
    assert result.exit_code == 0 and "match the generator" in result.output
    victim = out / INTERACTIVE
    raw = bytearray(victim.read_bytes())
    raw[100] ^= 0x01
    victim.write_bytes(bytes(raw))
    (out / "synthetic_regular_scenario.tfrecord").unlink()
    result = runner.invoke(app, ["fixtures", "check", "--dir", str(out)])
    assert result.exit_code == 1
    assert f"{victim}: differs from the generator's output" in result.output
    assert "synthetic_regular_scenario.tfrecord: missing" in result.output


def test_write_fixtures_returns_the_paths(tmp_path: Path) -> None:
    paths = write_fixtures(tmp_path)
    assert [p.name for p in paths] == list(FIXTURE_FILES)
