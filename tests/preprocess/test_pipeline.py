"""run_preprocess end to end: known answers on the real records, round trip, re-runs, --shard,
--workers, and the same scenario in both formats."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from preprocess.build.samples import build_samples
from preprocess.config import PairMode, PreprocessConfig
from preprocess.data.loader import load_samples
from preprocess.pipeline import expand_inputs, run_preprocess, shard_files
from preprocess.shards.schema import SCHEMA_VERSION, read_shard_metadata
from preprocess.womd.tfrecord import write_records
from tests.preprocess.scene_builders import make_scenario, scenario_to_proto_bytes


def _write_inputs(folder: Path, count: int, per_file: int = 2) -> list[Path]:
    paths = []
    for f in range(count):
        records = [scenario_to_proto_bytes(make_scenario(seed=10 * f + r)) for r in range(per_file)]
        path = folder / f"part.tfrecord-{f:05d}-of-{count:05d}"
        write_records(path, records)
        paths.append(path)
    return paths


@pytest.fixture
def inputs(tmp_path: Path) -> list[Path]:
    return _write_inputs(tmp_path / "in", 3)


def _table(path: Path) -> dict:
    return pq.read_table(path).to_pydict()


def test_real_records_known_answers(womd_samples: Path, tmp_path: Path) -> None:
    # Where each pinned number comes from (none from our own decoder):
    # - the records' README (../shared/womd-samples/README.md, written from the published
    #   files): scenario ids, objects_of_interest = track ids 625 and 2694 (interactive), an
    #   empty objects_of_interest, tracks_to_predict indices 72, 43, 42 and sdc index 82
    #   (regular), objects_of_interest at slots 0 and 7 (tf.Example);
    # - TensorFlow's own parser (tf.train.Example.FromString, 2026-12-16): `state/id` of
    #   slots 0 and 7 is 7.0 and 333.0.
    # The sample counts follow from those and the selection rules in docs/preprocess.md.
    files = sorted(womd_samples.glob("*.tfrecord"))
    inter = run_preprocess(files, tmp_path / "i", PreprocessConfig(), show_progress=False)
    assert inter.exit_code == 0
    by_name = {r.shard.split(".")[0]: r for r in inter.reports}
    assert {k: v.samples for k, v in by_name.items()} == {
        "scenario_interactive": 1,
        "scenario_regular": 0,
        "tf_example_interactive": 1,
    }
    assert by_name["scenario_regular"].skips == {"objects_of_interest_not_two": 1}
    s = load_samples(tmp_path / "i" / "scenario_interactive.tfrecord.parquet")
    assert set(s.agent_track_ids[0, :2].tolist()) == {625, 2694}
    assert s.scenario_id == ["ee519cf571686d19"]
    t = load_samples(tmp_path / "i" / "tf_example_interactive.tfrecord.parquet")
    assert sorted(t.agent_track_ids[0, :2].tolist()) == [7, 333]  # state/id of slots 0 and 7
    sdc = run_preprocess(
        [womd_samples / "scenario_regular.tfrecord"],
        tmp_path / "s",
        PreprocessConfig(pairs=PairMode.SDC),
        show_progress=False,
    )
    assert sdc.reports[0].samples == 3
    r = load_samples(tmp_path / "s")
    # tracks_to_predict indices 72, 43, 42; sdc index 82 is the ego of all three.
    idx = pq.read_table(tmp_path / "s" / "scenario_regular.tfrecord.parquet").column(
        "agent_track_index"
    )
    rows = np.stack([np.asarray(v) for v in idx.to_pylist()])
    assert rows[:, 0].tolist() == [72, 43, 42] and (rows[:, 1] == 82).all()
    assert len(r) == 3


def test_round_trip_write_read_equals_built_samples(inputs: list[Path], tmp_path: Path) -> None:
    cfg = PreprocessConfig(row_group_size=1)  # several row groups per shard
    summary = run_preprocess([inputs[0]], tmp_path / "out", cfg, show_progress=False)
    assert summary.exit_code == 0 and summary.reports[0].row_groups == 2
    loaded = load_samples(tmp_path / "out")
    built = [build_samples(make_scenario(seed=s), cfg)[0] for s in (0, 1)]
    for name in (
        "agent_states",
        "agent_valid",
        "agent_track_ids",
        "map_points",
        "map_tl_state",
        "map_types",
    ):
        expected = np.concatenate([getattr(b, name) for b in built])
        np.testing.assert_array_equal(
            getattr(loaded, name), expected.astype(getattr(loaded, name).dtype)
        )
    np.testing.assert_array_equal(
        loaded.frame_origin_xy_m, np.concatenate([b.frame_origin_xy_m for b in built])
    )
    assert loaded.scenario_id == ["synthetic-0", "synthetic-1"]
    assert loaded.record_index.tolist() == [0, 1]
    meta = read_shard_metadata(tmp_path / "out" / f"{inputs[0].name}.parquet")
    assert meta.schema_version == SCHEMA_VERSION and meta.config_hash == cfg.hash
    assert meta.config == json.loads(cfg.to_json())
    assert meta.stats is not None and meta.stats["samples"] == 2


def test_rerun_skips_complete_shards_and_redoes_stale_ones(
    inputs: list[Path], tmp_path: Path
) -> None:
    out = tmp_path / "out"
    first = run_preprocess(inputs, out, show_progress=False)
    assert [r.status for r in first.reports] == ["written"] * 3
    shard0 = out / f"{inputs[0].name}.parquet"
    mtimes = {p.name: p.stat().st_mtime_ns for p in out.glob("*.parquet")}
    again = run_preprocess(inputs, out, show_progress=False)
    assert [r.status for r in again.reports] == ["kept"] * 3
    assert [r.samples for r in again.reports] == [r.samples for r in first.reports]
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.parquet")} == mtimes
    # A stale shard (not Parquet) and another config's shard are redone, not trusted.
    shard0.write_bytes(b"not parquet")
    third = run_preprocess(inputs, out, show_progress=False)
    assert [r.status for r in third.reports] == ["written", "kept", "kept"]
    other = run_preprocess(
        inputs[:1], out, PreprocessConfig(max_map_chunks=16), show_progress=False
    )
    assert other.reports[0].status == "written"
    assert read_shard_metadata(shard0).config_hash == PreprocessConfig(max_map_chunks=16).hash
    forced = run_preprocess(inputs[1:2], out, overwrite=True, show_progress=False)
    assert forced.reports[0].status == "written"
    # An input replaced since (another size) is redone too.
    write_records(inputs[2], [scenario_to_proto_bytes(make_scenario(seed=99))])
    replaced = run_preprocess(inputs[2:], out, show_progress=False)
    assert replaced.reports[0].status == "written" and replaced.reports[0].records == 1
    assert not list(out.glob(".*.tmp")), "temporary files left behind"


def test_shard_partition_covers_every_file_once(tmp_path: Path) -> None:
    inputs = _write_inputs(tmp_path / "in", 5, per_file=1)
    files = expand_inputs([tmp_path / "in"])
    assert files == sorted(p.resolve() for p in inputs)
    parts = [shard_files(files, i, 3) for i in range(3)]
    assert sorted(sum(parts, [])) == files and sum(len(p) for p in parts) == 5
    out = tmp_path / "out"
    for i in range(3):  # as three hosts would, into one directory
        run_preprocess([str(tmp_path / "in" / "*")], out, shard=(i, 3), show_progress=False)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["files"] == 5 and manifest["files_by_status"] == {"written": 5}
    assert sorted(p["input"] for p in manifest["parts"]) == [str(f) for f in files]
    assert manifest["totals"]["samples"] == 5
    with pytest.raises(ValueError, match="--shard 3/3"):
        shard_files(files, 3, 3)


def test_workers_two_gives_same_shards_as_one(inputs: list[Path], tmp_path: Path) -> None:
    one = run_preprocess(inputs, tmp_path / "w1", workers=1, show_progress=False)
    two = run_preprocess(inputs, tmp_path / "w2", workers=2, show_progress=False)
    assert one.exit_code == two.exit_code == 0
    assert [r.samples for r in one.reports] == [r.samples for r in two.reports]
    for path in inputs:
        name = f"{path.name}.parquet"
        assert _table(tmp_path / "w1" / name) == _table(tmp_path / "w2" / name)


def test_missing_input_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no-such-file"):
        run_preprocess([tmp_path / "no-such-file"], tmp_path / "out", show_progress=False)


def test_same_scenario_in_both_formats(tmp_path: Path) -> None:
    """Scenario proto and tf.Example of the same scenes give the same sample arrays."""
    from preprocess.womd.scenario_proto import encode_scenario_proto
    from preprocess.womd.tf_example import encode_tf_example

    scenes = [make_scenario(seed=s) for s in range(3)]
    write_records(
        tmp_path / "in" / "a_scenario.tfrecord", [encode_scenario_proto(s) for s in scenes]
    )
    write_records(tmp_path / "in" / "b_tf_example.tfrecord", [encode_tf_example(s) for s in scenes])
    summary = run_preprocess([tmp_path / "in"], tmp_path / "out", show_progress=False)
    assert summary.exit_code == 0 and [r.format for r in summary.reports] == [
        "scenario",
        "tf_example",
    ]
    a = load_samples(tmp_path / "out" / "a_scenario.tfrecord.parquet")
    b = load_samples(tmp_path / "out" / "b_tf_example.tfrecord.parquet")
    assert len(a) == len(b) == 3 and a.scenario_id == b.scenario_id
    for name in ("agent_track_ids", "agent_types", "agent_flags", "agent_valid", "map_types",
                 "map_feature_ids", "map_valid", "map_tl_state"):  # fmt: skip
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    # tf.Example stores float32 world coordinates (~1e-4 m at 3 km from the origin).
    np.testing.assert_allclose(a.agent_states, b.agent_states, atol=1e-3)
    np.testing.assert_allclose(a.map_points, b.map_points, atol=1e-3)
    np.testing.assert_allclose(a.frame_origin_xy_m, b.frame_origin_xy_m, atol=1e-3)


def test_same_fixture_scenarios_in_both_formats(fixtures_dir: Path, tmp_path: Path) -> None:
    scen = fixtures_dir / "synthetic_interactive_scenario.tfrecord"
    tfex = fixtures_dir / "synthetic_interactive_tf_example.tfrecord"
    assert scen.is_file() and tfex.is_file(), "committed fixtures missing: rap fixtures generate"
    summary = run_preprocess([scen, tfex], tmp_path / "out", show_progress=False)
    assert summary.exit_code == 0
    a = load_samples(tmp_path / "out" / f"{scen.name}.parquet")
    b = load_samples(tmp_path / "out" / f"{tfex.name}.parquet")
    # 2 scenarios with two objects_of_interest, 1 without; skips must agree across formats
    # (synthetic-pedestrian-0003's pedestrian enters at step 21: invalid at the current step).
    assert summary.reports[0].skips == summary.reports[1].skips
    assert sum(summary.reports[0].skips.values()) + len(a) == 3
    assert len(a) == len(b) >= 1
    assert a.scenario_id == b.scenario_id
    np.testing.assert_array_equal(a.agent_track_ids, b.agent_track_ids)
    np.testing.assert_array_equal(a.agent_valid, b.agent_valid)
    np.testing.assert_allclose(a.agent_states, b.agent_states, atol=1e-3)
    np.testing.assert_allclose(a.frame_origin_xy_m, b.frame_origin_xy_m, atol=1e-3)
    np.testing.assert_array_equal(a.map_types, b.map_types)
    np.testing.assert_array_equal(a.map_tl_state, b.map_tl_state)


def test_same_input_names_would_clash(tmp_path: Path) -> None:
    a = _write_inputs(tmp_path / "a", 1, per_file=1)[0]
    b = tmp_path / "b" / a.name
    b.parent.mkdir()
    b.write_bytes(a.read_bytes())
    with pytest.raises(ValueError, match="would write the same shard"):
        run_preprocess([a, b], tmp_path / "out", show_progress=False)


def test_output_inside_input_dir_is_not_read_back(inputs: list[Path]) -> None:
    folder = inputs[0].parent
    first = run_preprocess([folder], folder, show_progress=False)
    again = run_preprocess([folder], folder, show_progress=False)
    assert len(first.reports) == len(again.reports) == 3
    assert [r.status for r in again.reports] == ["kept"] * 3


def test_ctrl_c_in_a_one_process_run_keeps_finished_files(
    inputs: list[Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Ctrl-C while the second file is half written (KeyboardInterrupt from its 2nd scenario).
    import preprocess.pipeline as pipeline
    from preprocess.pipeline import PreprocessInterrupted

    real = pipeline.build_samples

    def interrupted(scenario, config):  # type: ignore[no-untyped-def]
        if scenario.scenario_id == "synthetic-11":
            raise KeyboardInterrupt
        return real(scenario, config)

    monkeypatch.setattr(pipeline, "build_samples", interrupted)
    out = tmp_path / "out"
    with pytest.raises(PreprocessInterrupted) as info:
        run_preprocess(inputs, out, show_progress=False)
    exc = info.value
    assert exc.exit_code == 130 and exc.signal_name == "SIGINT"
    assert str(exc).startswith("interrupted by SIGINT: 1 of 3 files finished")
    assert [r.shard for r in exc.summary.reports] == [f"{inputs[0].name}.parquet"]
    assert exc.summary.pending == [str(p.resolve()) for p in inputs[1:]]
    assert sorted(p.name for p in out.glob("*.parquet")) == [f"{inputs[0].name}.parquet"]
    assert not list(out.glob(".*.tmp")) and not list(out.glob("_manifest/.*.tmp"))
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["files_by_status"] == {"written": 1}
