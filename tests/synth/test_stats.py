"""`rap synth stats` and `rap synth benchmark` argument checks."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from preprocess.shards.futures import read_futures
from rapcli.main import app
from synth.families import FAMILIES
from synth.generate import SynthConfig, run_generate
from synth.stats import run_stats


def test_stats_writes_table_and_figure(tmp_path: Path) -> None:
    run_generate(SynthConfig(scenes=2 * len(FAMILIES), seed=5), tmp_path, show_progress=False)
    report = run_stats(tmp_path)
    assert report.png_path.is_file() and report.png_path.stat().st_size > 10_000
    table = json.loads(report.json_path.read_text())["families"]
    assert set(table) == set(FAMILIES)
    for fam, t in table.items():
        assert t["scenes"] == 2
        assert sum(t["recorded_share"]) == pytest.approx(1.0)
        assert sum(t["speed_hist"]) == 2 and sum(t["travel_hist"]) <= 2
        assert (tmp_path / "stats" / f"synth-example-{fam}.png").is_file()


def test_stats_and_benchmark_errors(tmp_path: Path) -> None:
    runner = CliRunner()
    missing = runner.invoke(app, ["synth", "stats", str(tmp_path)])
    assert missing.exit_code == 2 and "scenes.parquet" in missing.output
    unknown = runner.invoke(app, ["synth", "benchmark", "synth-v9", "--out", str(tmp_path)])
    assert unknown.exit_code == 2 and "unknown benchmark" in unknown.output


def test_read_futures_rejects_other_files(tmp_path: Path) -> None:
    path = tmp_path / "other.parquet"
    pq.write_table(pa.table({"x": [1]}), path)
    with pytest.raises(ValueError, match="rap_futures_version"):
        read_futures(path)


def test_generation_probe_reports_both_encoders() -> None:
    from synth.benchmark import generation_probe

    # Times only; the encoders must agree byte for byte (the probe raises otherwise).
    probe = generation_probe(SynthConfig(scenes=3, seed=2, resample=2), scenes=5)
    assert probe["scenes"] == 3
    for key in ("simulate_ms_per_scene", "encode_ms_per_scene", "reference_encode_ms_per_scene"):
        assert probe[key] > 0.0
    assert probe["scenes_per_s_per_core"] > 0.0 and probe["reference_scenes_per_s_per_core"] > 0.0
    tf = generation_probe(SynthConfig(scenes=1, format="tf_example"), scenes=1)
    assert "reference_scenes_per_s_per_core" not in tf
    with pytest.raises(ValueError, match="scenes >= 1"):
        generation_probe(SynthConfig(scenes=1), scenes=0)
