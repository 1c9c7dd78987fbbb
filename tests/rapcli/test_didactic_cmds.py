"""CLI smoke test: the tiny preset through `rap train cvae`, `rap train biaser`, `rap eval`."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rapcli.main import app

runner = CliRunner()


def _tiny_preset(tmp_path: Path) -> str:
    """The tiny preset, smaller still, as a JSON file (data cached under tmp_path)."""
    from models.didactic.presets import PRESETS_DIR

    raw = json.loads((PRESETS_DIR / "didactic-tiny.json").read_text())
    raw["data"] = {"train_size": 400, "val_size": 100, "cache_dir": str(tmp_path / "data")}
    raw["cvae"]["epochs"] = 2
    raw["biaser"].update({"epochs": 2, "k1": 32, "k2": 4})
    raw["eval"].update({"reference_samples": 64})
    path = tmp_path / "smoke.json"
    path.write_text(json.dumps(raw))
    return str(path)


def test_command_list() -> None:
    result = runner.invoke(app, ["train", "--help"])
    assert result.exit_code == 0
    assert "cvae" in result.output and "biaser" in result.output
    for command in ("eval", "didactic"):
        assert runner.invoke(app, [command, "--help"]).exit_code == 0
    plot = runner.invoke(app, ["plot", "--help"]).output
    for name in ("travel-histogram", "risk-vs-samples", "latent"):
        assert name in plot


def test_tiny_pipeline_through_the_cli(tmp_path: Path) -> None:
    preset = _tiny_preset(tmp_path)
    cvae, biaser, out = tmp_path / "cvae", tmp_path / "biaser", tmp_path / "eval"

    result = runner.invoke(app, ["train", "cvae", "--preset", preset, "--out", str(cvae),
                                 "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "best epoch" in result.output
    expected = ["best.pt", "config.json", "last.pt", "metrics.csv", "metrics.jsonl"]
    assert sorted(p.name for p in cvae.iterdir()) == expected

    again = runner.invoke(app, ["train", "cvae", "--preset", preset, "--out", str(cvae),
                                "--no-progress"])
    assert again.exit_code == 2 and "already exists" in again.output

    result = runner.invoke(app, ["train", "biaser", "--preset", preset, "--cvae", str(cvae),
                                 "--out", str(biaser), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in biaser.iterdir()) == sorted([*expected, "k1_costs.pt"])

    result = runner.invoke(app, ["eval", "--preset", preset, "--cvae", str(cvae), "--biaser",
                                 str(biaser), "--sigma", "0", "0.5", "0.95", "--out", str(out),
                                 "--no-progress"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == [
        "config.json", "table3.csv", "table3.json", "table3.md"]
    table = json.loads((out / "table3.json").read_text())
    assert [r["sigma"] for r in table["rows"]] == [None, 0.0, 0.5, 0.95]
    assert table["rows"][0]["model"] == "unbiased CVAE"
    assert table["rows"][0]["risk_error_mean"] is None
    assert all(r["n_scenes"] == 100 for r in table["rows"])
    md = (out / "table3.md").read_text().splitlines()
    assert md[0] == ("| model | sigma | minFDE(16) | FDE(1) | risk error(4) | "
                     "risk abs error(4) |")
    assert len(md) == 2 + 4
    assert "Table 3" in result.output

    png = tmp_path / "latent.png"
    result = runner.invoke(app, ["plot", "latent", "--preset", preset, "--cvae", str(cvae),
                                 "--biaser", str(biaser), "--out", str(png)])
    assert result.exit_code == 0, result.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    numbers = json.loads(png.with_suffix(".json").read_text())
    assert sorted(numbers["biased"]) == ["0", "0.3", "0.5", "0.8", "0.95", "1"]
    # sigma-gated residual biaser: at sigma 0 the biased Gaussian is the prior itself
    assert numbers["biased"]["0"]["mu"] == pytest.approx(numbers["prior_mu"])
    assert [p.name for p in tmp_path.glob(".*.tmp")] == []


@pytest.mark.parametrize(("command", "bad", "option"), [
    ("eval", ["--sigma", "1.5"], "--sigma"),
    ("eval", ["--preset", "nope"], "--preset"),
    ("eval", ["--val-size", "0"], "--val-size"),
    ("eval", ["--reference-samples", "0"], "--reference-samples"),
    ("eval", ["--data", "shards"], "--data"),
    ("eval", ["--futures", "f.parquet"], "--futures"),
    ("train-cvae", ["--epochs", "0"], "--epochs"),
    ("train-cvae", ["--data", "shards"], "--data"),
    ("train-biaser", ["--epochs", "-1"], "--epochs"),
    ("train-biaser", ["--val-data", "shards"], "--val-data"),
    ("train-biaser", ["--condition-on-ego-plan"], "--condition-on-ego-plan"),
], ids=lambda v: v if isinstance(v, str) else "_".join(v))
def test_bad_arguments_are_one_line_naming_the_option(tmp_path: Path, command: str,
                                                      bad: list[str], option: str) -> None:
    out = tmp_path / "o"
    args = {"eval": ["eval", "--preset", "didactic-tiny", "--cvae", str(tmp_path), "--biaser",
                     str(tmp_path)],
            "train-cvae": ["train", "cvae", "--preset", "didactic-tiny"],
            "train-biaser": ["train", "biaser", "--preset", "didactic-tiny", "--cvae",
                             str(tmp_path)]}[command]
    result = runner.invoke(app, [*args, "--out", str(out), *bad])
    assert result.exit_code == 2, result.output
    assert option in result.output
    assert "Traceback" not in result.output
    assert not out.exists()  # refused before anything was written


def test_didactic_pipeline_command_can_be_repeated(tmp_path: Path) -> None:
    preset, out = _tiny_preset(tmp_path), tmp_path / "run"
    first = runner.invoke(app, ["didactic", "--preset", preset, "--out", str(out),
                                "--no-progress"])
    assert first.exit_code == 0, first.output
    assert sorted(p.name for p in out.iterdir()) == ["biaser", "cvae", "eval", "timings.json"]
    timings = json.loads((out / "timings.json").read_text())
    assert {"data_s", "cvae_s", "biaser_s", "eval_s"} <= set(timings)
    before = (out / "biaser" / "best.pt").read_bytes()
    second = runner.invoke(app, ["didactic", "--preset", preset, "--out", str(out),
                                 "--no-progress"])
    assert second.exit_code == 0, second.output
    assert (out / "biaser" / "best.pt").read_bytes() == before  # finished phases are kept
