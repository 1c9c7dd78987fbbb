"""Absurd values (docs/preprocess.md, "Bad values"): rejected naming file, record and track
or map feature, never stored as inf, and in bounded memory whatever one map point says."""

from __future__ import annotations

import dataclasses
import tracemalloc
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from preprocess.build.polylines import MAX_RESAMPLED_POINTS, MapTooLongError, resample_polylines
from preprocess.build.samples import BadScenarioError, build_samples
from preprocess.config import OnError, PreprocessConfig
from preprocess.errors import InvalidScenarioError
from preprocess.pipeline import process_file
from preprocess.womd.checks import MAX_ABS_VALUE
from preprocess.womd.reader import decode_record
from preprocess.womd.scenario import Scenario, SourceFormat
from preprocess.womd.tfrecord import encode_record
from synth.fixtures import build_scenario, encode

WHERE = "mem.tfrecord: record 4 at byte 1234: "
MEMORY_LIMIT_BYTES = 64 << 20
"""Peak Python/numpy allocation allowed while a bad record is read and rejected (real WOMD
records need ~20 MB; the unbounded code asked for gigabytes)."""
LANE = 3
"""Feature index of a lane (id 111) in the fixture scene; track 2 (id 77) is valid at step 40."""


@pytest.fixture(scope="module")
def scene() -> Scenario:
    return build_scenario("left_turn", 1)


@contextmanager
def peak_memory() -> Iterator[list[int]]:
    """Peak bytes allocated inside the block (numpy reports its buffers to tracemalloc)."""
    peak = [0]
    tracemalloc.start()
    try:
        yield peak
    finally:
        peak[0] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()


def _state(value: float) -> Callable[[Scenario], Scenario]:
    def change(scenario: Scenario) -> Scenario:
        xyz = scenario.tracks.xyz_m.copy()
        xyz[2, 40, 0] = value
        tracks = dataclasses.replace(scenario.tracks, xyz_m=xyz)
        return dataclasses.replace(scenario, tracks=tracks)

    return change


def _map_point(value: float, point: int = 2) -> Callable[[Scenario], Scenario]:
    def change(scenario: Scenario) -> Scenario:
        points = scenario.map.points_m.copy()
        points[int(scenario.map.point_offsets[LANE]) + point, 1] = value
        return dataclasses.replace(scenario, map=dataclasses.replace(scenario.map, points_m=points))

    return change


def _timestamp(value: float) -> Callable[[Scenario], Scenario]:
    def change(scenario: Scenario) -> Scenario:
        times = scenario.timestamps_s.copy()
        times[5] = value
        return dataclasses.replace(scenario, timestamps_s=times)

    return change


def _decode(data: bytes, fmt: SourceFormat) -> Scenario:
    return decode_record(data, fmt, "mem.tfrecord", 4, 1234)


STATE = "in valid state of track id 77 (track 2) at step 40"
MAP = "in map feature id 111 (feature 3, point 2)"


@pytest.mark.parametrize(
    ("change", "fmt", "reason"),
    [
        # A double that is finite but overflows float32: the Scenario proto stores it as is...
        (_state(1e39), SourceFormat.SCENARIO, f"value 1e+39 of center_x {STATE}: beyond +-1e+07"),
        # ...the tf.Example holds float32, where it already is inf.
        (_state(1e39), SourceFormat.TF_EXAMPLE, f"non-finite value {STATE}"),
        (_state(2e7), SourceFormat.SCENARIO, f"value 2e+07 of center_x {STATE}: beyond +-1e+07"),
        (_state(-2e7), SourceFormat.TF_EXAMPLE, f"value -2e+07 of center_x {STATE}: beyond"),
        (_map_point(1e39), SourceFormat.SCENARIO, f"coordinate 1e+39 {MAP}: beyond +-1e+07 m"),
        (_map_point(1e9), SourceFormat.SCENARIO, f"coordinate 1e+09 {MAP}: beyond +-1e+07 m"),
        (_map_point(1e9), SourceFormat.TF_EXAMPLE, f"coordinate 1e+09 {MAP}: beyond +-1e+07 m"),
        (_timestamp(1e39), SourceFormat.SCENARIO, "timestamp 1e+39 s of step 5 is beyond"),
    ],
    ids=[
        "f32-overflow-state-scenario", "f32-overflow-state-tf-example", "absurd-state-scenario",
        "absurd-state-tf-example", "f32-overflow-map-scenario", "billion-m-map-scenario",
        "billion-m-map-tf-example", "f32-overflow-timestamp-scenario",
    ],
)  # fmt: skip
def test_absurd_values_are_rejected_by_the_decoders(
    scene: Scenario, change: Callable[[Scenario], Scenario], fmt: SourceFormat, reason: str
) -> None:
    with np.errstate(over="ignore"):  # the tf.Example encoder rounds 1e39 to float32 inf
        data = encode(change(scene), fmt)
    with peak_memory() as peak, pytest.raises(InvalidScenarioError) as info:
        _decode(data, fmt)
    assert str(info.value).startswith(WHERE + reason)
    assert peak[0] < MEMORY_LIMIT_BYTES


def test_values_at_the_bound_are_kept(scene: Scenario) -> None:
    near = _map_point(MAX_ABS_VALUE * 0.5)(_state(-MAX_ABS_VALUE)(scene))
    decoded = _decode(encode(near, SourceFormat.SCENARIO), SourceFormat.SCENARIO)
    assert decoded.tracks.xyz_m[2, 40, 0] == -MAX_ABS_VALUE


def test_build_rejects_what_a_scenario_built_in_code_holds(scene: Scenario) -> None:
    config = PreprocessConfig(pairs="interactive")
    with pytest.raises(BadScenarioError, match=r"center_x = 1e\+39 of track id 77 \(index 2\)"):
        build_samples(_state(1e39)(scene), config)
    with pytest.raises(BadScenarioError, match=r"map feature id 111 point 2 is at 1e\+09 m"):
        build_samples(_map_point(1e9)(scene), config)


def test_resampling_is_bounded_before_it_allocates() -> None:
    # A polyline of 9000 km: within the coordinate bound, but 9 million points at 1 m.
    points = np.array([[0.0, 0.0], [0.5, 0.0], [9e6, 0.0], [1.0, 1.0], [2.0, 1.0]])
    offsets = np.array([0, 3, 5])
    with peak_memory() as peak, pytest.raises(MapTooLongError) as info:
        resample_polylines(points, offsets, np.array([False, False]), 1.0)
    assert peak[0] < 1 << 20
    assert (info.value.feature, info.value.length_m) == (0, 9e6)
    assert info.value.points > MAX_RESAMPLED_POINTS
    # Under the budget the same call resamples as before (None: no budget at all).
    out, off = resample_polylines(points[3:], np.array([0, 2]), np.array([False]), 1.0, None)
    assert off.tolist() == [0, 2] and out.tolist() == [[1.0, 1.0], [2.0, 1.0]]


@pytest.mark.parametrize("fmt", list(SourceFormat))
def test_far_lane_point_fails_or_skips_only_its_record(
    scene: Scenario, tmp_path: Path, fmt: SourceFormat
) -> None:
    """A lane point 9000 km away passes the coordinate bound; the map budget rejects it."""
    good = encode(scene, fmt)
    bad = encode(_map_point(9e6)(scene), fmt)
    path = tmp_path / "in.tfrecord"
    path.write_bytes(encode_record(good) + encode_record(bad) + encode_record(good))
    offset = len(encode_record(good))
    skip = PreprocessConfig(pairs="interactive", on_error=OnError.SKIP)
    with peak_memory() as peak:
        report = process_file(path, tmp_path / "skip", skip)
    assert peak[0] < MEMORY_LIMIT_BYTES
    assert (report.status, report.records, report.scenarios, report.bad_records) == (
        "written", 3, 2, 1,
    )  # fmt: skip
    assert report.samples == 2 and report.skips == {"bad_record": 1}
    (message,) = report.errors
    assert message.startswith(f"skipped: {path}: record 1 at byte {offset}: map too long")
    assert "map feature id 111 (feature 3)" in message
    fail = process_file(path, tmp_path / "fail", PreprocessConfig(pairs="interactive"))
    assert fail.status == "failed" and not list((tmp_path / "fail").glob("*.parquet"))
    assert fail.errors[0].startswith(f"{path}: record 1 at byte {offset}: map too long")
