"""`rap synth generate`: determinism, the byte-identical fast encoder, both formats, round trips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from preprocess.config import PairMode, PreprocessConfig
from preprocess.data.loader import load_samples
from preprocess.pipeline import run_preprocess
from preprocess.shards.futures import read_futures
from preprocess.womd.scenario import SourceFormat
from preprocess.womd.scenario_proto import encode_scenario_proto
from preprocess.womd.tfrecord import iter_records
from rapcli.main import app
from synth.build import encode, generate_scene, generate_scenes
from synth.families import FAMILIES
from synth.fast_encode import encode_scenario_fast
from synth.fixtures import build_scenario
from synth.generate import SynthConfig, read_labels, run_generate

FAMS = tuple(FAMILIES)


def _records(directory: Path) -> list[bytes]:
    return [r.data for p in sorted(directory.glob("*.tfrecord-*")) for r in iter_records(p)]


def test_any_file_and_worker_split_writes_the_same_scenes(tmp_path: Path) -> None:
    one = run_generate(SynthConfig(scenes=12, seed=3), tmp_path / "a", show_progress=False)
    three = run_generate(SynthConfig(scenes=12, seed=3, files=3), tmp_path / "b", workers=2,
                         show_progress=False)  # fmt: skip
    assert len(one.files) == 1 and len(three.files) == 3
    assert [p.name for p in three.files] == [f"synth.tfrecord-0000{i}-of-00003" for i in range(3)]
    assert _records(tmp_path / "a") == _records(tmp_path / "b")
    where = ("file", "record_index")  # the only label columns that depend on the split

    def labels(d: Path) -> list[dict]:
        return [{k: v for k, v in r.items() if k not in where} for r in read_labels(d)]

    assert labels(tmp_path / "a") == labels(tmp_path / "b")
    rows = read_labels(tmp_path / "b")
    assert [r["file"] for r in rows[:5]] == [three.files[0].name] * 4 + [three.files[1].name]
    assert [r["record_index"] for r in rows[:5]] == [0, 1, 2, 3, 0]
    assert (tmp_path / "a" / "synth_config.json").is_file()


def test_a_scene_depends_only_on_seed_and_index() -> None:
    batch = generate_scenes(0, [5, 6, 7], FAMS)
    alone = generate_scene(0, 6, FAMS)
    assert encode(alone.scenario, SourceFormat.SCENARIO) == encode(
        batch[1].scenario, SourceFormat.SCENARIO
    )
    other_seed = generate_scene(1, 6, FAMS)
    assert other_seed.scenario.scenario_id != alone.scenario.scenario_id
    assert not np.array_equal(other_seed.scenario.tracks.xyz_m, alone.scenario.tracks.xyz_m)


def test_a_scene_does_not_depend_on_its_batch_companions() -> None:
    # Two scenes of every family in one batch: each family's controller steps both at once
    # (ControllerGroup), and their re-simulations share one state; alone, a scene is the same.
    batch = generate_scenes(4, list(range(2 * len(FAMS))), FAMS, resamples=3)
    for i in (0, 3, 6, 9):
        alone = generate_scene(4, i, FAMS, resamples=3)
        assert encode(alone.scenario, SourceFormat.SCENARIO) == encode(
            batch[i].scenario, SourceFormat.SCENARIO
        ), i
        assert alone.futures is not None and batch[i].futures is not None
        np.testing.assert_array_equal(alone.futures.futures_xy_m, batch[i].futures.futures_xy_m)
        np.testing.assert_array_equal(alone.futures.decisions, batch[i].futures.decisions)


def test_fast_encoder_writes_the_reference_encoders_bytes() -> None:
    scenes = [g.scenario for g in generate_scenes(0, list(range(len(FAMS))), FAMS)]
    scenes += [build_scenario(kind, 1) for kind in ("left_turn", "pedestrian", "free_flow")]
    for s in scenes:
        assert encode_scenario_fast(s) == encode_scenario_proto(s), s.scenario_id


@pytest.fixture(scope="module")
def both_formats(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("formats")
    out = {}
    for fmt in SourceFormat:
        d = root / fmt.value
        run_generate(SynthConfig(scenes=len(FAMS), seed=0, format=fmt), d, show_progress=False)
        out[fmt.value] = d
    return out


def test_both_formats_preprocess_to_the_same_arrays(
    both_formats: dict[str, Path], tmp_path: Path
) -> None:
    batches = {}
    for name, d in both_formats.items():
        summary = run_preprocess([d], tmp_path / name, show_progress=False)
        assert summary.exit_code == 0
        batches[name] = load_samples(tmp_path / name)
    a, b = batches["scenario"], batches["tf_example"]
    assert a.scenario_id == b.scenario_id and len(a) == len(FAMS)
    for field in ("agent_track_ids", "agent_types", "agent_flags", "agent_valid", "map_valid",
                  "map_types", "map_feature_ids", "map_tl_state"):  # fmt: skip
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    for field in ("agent_states", "map_points", "frame_origin_xy_m", "frame_yaw_rad"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), atol=1e-6, err_msg=field)


@pytest.mark.parametrize("pairs", [PairMode.INTERACTIVE, PairMode.SDC], ids=["interactive", "sdc"])
def test_preprocess_round_trip_sample_counts(tmp_path: Path, pairs: PairMode) -> None:
    n = 2 * len(FAMS)
    run_generate(SynthConfig(scenes=n, seed=2, files=2), tmp_path / "raw", show_progress=False)
    scenes = generate_scenes(2, list(range(n)), FAMS)
    expected = (
        n
        if pairs is PairMode.INTERACTIVE
        else sum(
            len(g.scenario.tracks_to_predict) - 1
            for g in scenes  # the sdc (ego) is skipped
        )
    )
    summary = run_preprocess([tmp_path / "raw"], tmp_path / "shards", PreprocessConfig(pairs=pairs),
                             show_progress=False)  # fmt: skip
    assert summary.exit_code == 0
    batch = load_samples(tmp_path / "shards")
    assert len(batch) == expected
    if pairs is PairMode.INTERACTIVE:
        labels = {r["scenario_id"]: r for r in read_labels(tmp_path / "raw")}
        for sid, ids in zip(batch.scenario_id, batch.agent_track_ids, strict=True):
            assert ids[0] == labels[sid]["predicted_track_id"]  # the decision maker is row 0
            assert ids[1] == labels[sid]["ego_track_id"]


def test_futures_file_joins_the_scenes(tmp_path: Path) -> None:
    k = 6
    run_generate(SynthConfig(scenes=len(FAMS), seed=4, resample=k), tmp_path, show_progress=False)
    futures = read_futures(tmp_path / "futures.parquet")
    labels = read_labels(tmp_path)
    assert set(futures) == {(r["scenario_id"], r["predicted_track_id"]) for r in labels}
    for r in labels:
        f = futures[(r["scenario_id"], r["predicted_track_id"])]
        assert f.futures_xy_m.shape == (k, 80, 2) and f.decisions.shape == (k,)
        assert f.outcomes == tuple(r["outcomes"])
        np.testing.assert_allclose(f.outcome_probs.sum(), 1.0)
        assert set(f.decisions.tolist()) <= set(range(len(f.outcomes)))
    # The recorded scenes do not depend on whether futures were re-simulated.
    run_generate(SynthConfig(scenes=len(FAMS), seed=4), tmp_path / "plain", show_progress=False)
    assert _records(tmp_path) == _records(tmp_path / "plain")


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ValueError, match="SynthConfig.scenes"):
        SynthConfig(scenes=0)
    with pytest.raises(ValueError, match="SynthConfig.files"):
        SynthConfig(scenes=2, files=3)
    with pytest.raises(ValueError, match="unknown"):
        SynthConfig(scenes=2, families=("roundabout",))
    from rapio.errors import FieldError

    for kwargs, field in [({"scenes": 0}, "scenes"), ({"scenes": 2, "files": 3}, "files"),
                          ({"scenes": 2, "resample": 10**6}, "resample"),
                          ({"scenes": 2, "prefix": "a/b"}, "prefix")]:
        with pytest.raises(FieldError) as info:
            SynthConfig(**kwargs)  # type: ignore[arg-type]
        assert (info.value.owner, info.value.field) == ("SynthConfig", field)


def test_cli_generate_and_bad_option(tmp_path: Path) -> None:
    runner = CliRunner()
    ok = runner.invoke(app, ["synth", "generate", "--out", str(tmp_path), "--scenes", "2",
                             "--families", "cut_in", "--no-progress"])  # fmt: skip
    assert ok.exit_code == 0, ok.output
    assert "wrote 2 scenes" in ok.output
    assert {r["family"] for r in read_labels(tmp_path)} == {"cut_in"}
    bad = runner.invoke(app, ["synth", "generate", "--out", str(tmp_path), "--scenes", "0"])
    assert bad.exit_code == 2
    assert "error: --scenes: SynthConfig.scenes must be a positive integer" in bad.output
    assert "Traceback" not in bad.output
