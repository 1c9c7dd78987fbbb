"""The preprocessing commands through `rapcli.main.app` (CliRunner)."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from preprocess.womd.tfrecord import write_records
from rapcli.main import app
from tests.preprocess.scene_builders import make_scenario, scenario_to_proto_bytes

runner = CliRunner()


@pytest.fixture
def inputs(tmp_path: Path) -> Path:
    folder = tmp_path / "in"
    write_records(
        folder / "a.tfrecord", [scenario_to_proto_bytes(make_scenario(seed=s)) for s in (0, 1)]
    )
    write_records(folder / "b.tfrecord", [scenario_to_proto_bytes(make_scenario(seed=2))])
    return folder


def test_commands_are_registered() -> None:
    for args, name in (
        (["--help"], "preprocess"),
        (["--help"], "inspect"),
        (["plot", "--help"], "scene"),
        (["bench", "--help"], "preprocess"),
    ):
        result = runner.invoke(app, args)
        assert result.exit_code == 0 and name in result.output


def test_preprocess_inspect_plot(inputs: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = runner.invoke(app, ["preprocess", str(inputs), "--out", str(out), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.glob("*.parquet")) == [
        "a.tfrecord.parquet",
        "b.tfrecord.parquet",
    ]
    assert "3 records, 3 samples" in " ".join(result.output.split())
    result = runner.invoke(app, ["inspect", str(out), "--index", "2"])
    assert result.exit_code == 0, result.output
    assert "synthetic-2" in result.output and "agent_states" in result.output
    png = tmp_path / "scene.png"
    result = runner.invoke(
        app, ["plot", "scene", str(out / "a.tfrecord.parquet"), "--index", "1", "--out", str(png)]
    )
    assert result.exit_code == 0, result.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    result = runner.invoke(app, ["plot", "scene", str(out), "--index", "7", "--out", str(png)])
    assert result.exit_code == 2 and "sample index 7 out of range (3 samples)" in result.output


def test_preprocess_failure_exit_code_and_message(inputs: Path, tmp_path: Path) -> None:
    (inputs / "c.tfrecord").write_bytes(b"")
    result = runner.invoke(
        app, ["preprocess", str(inputs), "--out", str(tmp_path / "out"), "--no-progress"]
    )
    assert result.exit_code == 1
    assert "empty file (0 bytes)" in " ".join(result.output.split())


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--shard", "4/2"], "need 0 <= i < n"),
        (["--shard", "x"], "must look like i/n"),
        (["--pairs", "bogus"], "bogus"),
        (["--format", "csv"], "'csv' is not one of 'auto', 'scenario', 'tf_example'"),
    ],
    ids=["shard-range", "shard-syntax", "pairs", "format"],
)
def test_preprocess_bad_arguments(
    inputs: Path, tmp_path: Path, args: list[str], message: str
) -> None:
    result = runner.invoke(app, ["preprocess", str(inputs), "--out", str(tmp_path / "o"), *args])
    assert result.exit_code == 2 and message in result.output


def test_bench_preprocess_prints_ratio(inputs: Path) -> None:
    result = runner.invoke(
        app,
        ["bench", "preprocess", str(inputs / "b.tfrecord"), "--repeats", "1", "--replicate", "2"],
    )
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert "parse-only" in text and "end-to-end" in text and "ratio" in text


def test_inspect_rejects_wrong_schema_version(inputs: Path, tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    from preprocess.shards.schema import META_SCHEMA_VERSION

    out = tmp_path / "out"
    assert (
        runner.invoke(
            app, ["preprocess", str(inputs), "--out", str(out), "--no-progress"]
        ).exit_code
        == 0
    )
    table = pq.read_table(out / "a.tfrecord.parquet")
    # Version 1: the shards of before the rap.tensor storage (fixed-size lists).
    meta = {**table.schema.metadata, META_SCHEMA_VERSION: b"1"}
    pq.write_table(table.replace_schema_metadata(meta), out / "a.tfrecord.parquet")
    result = runner.invoke(app, ["inspect", str(out)])
    assert result.exit_code == 2
    assert "shard schema version 1, this reader expects 2" in " ".join(result.output.split())


def test_inspect_verify_names_a_corrupt_shard(inputs: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert runner.invoke(app, ["preprocess", str(inputs), "--out", str(out),
                               "--no-progress"]).exit_code == 0  # fmt: skip
    ok = runner.invoke(app, ["inspect", str(out), "--verify"])
    assert ok.exit_code == 0, ok.output
    assert "verify: 2 of 2 shards match their manifest checksum" in " ".join(ok.output.split())
    shard = out / "b.tfrecord.parquet"
    raw = bytearray(shard.read_bytes())
    raw[len(raw) // 3] ^= 0x5A
    shard.write_bytes(bytes(raw))
    bad = runner.invoke(app, ["inspect", str(out), "--verify"], env={"COLUMNS": "400"})
    assert bad.exit_code == 1, bad.output
    text = " ".join(bad.output.split())
    assert "verify: 1 of 2 shards" in text and f"error {shard}: " in text
    plain = runner.invoke(app, ["inspect", str(out)], env={"COLUMNS": "400"})  # CRC names it
    assert plain.exit_code == 2 and str(shard) in " ".join(plain.output.split())


def test_tables_fit_80_columns_with_long_shard_names(tmp_path: Path) -> None:
    # WOMD-style names (32 characters) must stay on one line each in an 80-column terminal.
    from rich.console import Console

    from preprocess.pipeline import render_summary, run_preprocess
    from preprocess.summary import inspect_shards, render_inspect

    names = [f"training.tfrecord-{i:05d}-of-01000" for i in (7, 42, 999)]
    for name in names:
        write_records(tmp_path / "in" / name, [scenario_to_proto_bytes(make_scenario(seed=1))])
    summary = run_preprocess([tmp_path / "in"], tmp_path / "out", show_progress=False)
    report = inspect_shards(tmp_path / "out")
    for render, obj in ((render_summary, summary), (render_inspect, report)):
        console = Console(width=80, record=True)
        render(obj, console)  # type: ignore[operator]
        lines = console.export_text().splitlines()
        assert max(len(line) for line in lines) <= 80
        for i in (7, 42, 999):  # each shard's row names it, on one line (no folding)
            assert any(f"{i:05d}-of-01000" in line for line in lines), lines
