"""Bad input around the mixture latent: one line naming the problem, exit 2, nothing written.

A mixture CVAE given to a Gaussian preset's biaser (and the reverse), K <= 0 in a preset,
and a futures file of other scenes.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from models.womd.presets import PRESETS_DIR, load_preset
from models.womd.train_cvae import train_womd_cvae
from rapcli.main import app
from tests.models.womd_eval.cli_checks import one_line_exit_2
from tests.models.womd_eval.stub import make_batch, write_futures_file

runner = CliRunner()


@pytest.fixture(scope="module")
def mixture_cvae(fixture_shards: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    preset = load_preset("womd-tiny-mixture")
    preset = dataclasses.replace(preset, cvae=dataclasses.replace(preset.cvae, epochs=1))
    out = tmp_path_factory.mktemp("mixture_cvae") / "cvae"
    train_womd_cvae(preset, fixture_shards, fixture_shards, out, progress=False, device="cpu")
    return out




@pytest.mark.parametrize("preset, which", [("womd-tiny", "mixture"),
                                           ("womd-tiny-mixture", "gaussian")])
def test_biaser_refuses_a_cvae_of_the_other_latent(
        preset: str, which: str, mixture_cvae: Path, tiny_pair: tuple[Path, Path],
        fixture_shards: Path, tmp_path: Path) -> None:
    cvae = mixture_cvae if which == "mixture" else tiny_pair[0]
    out = tmp_path / "biaser"
    result = runner.invoke(app, ["train", "biaser", "--preset", preset, "--cvae", str(cvae),
                                 "--data", str(fixture_shards), "--out", str(out),
                                 "--no-progress"])
    one_line_exit_2(result, "model.")
    assert "latent" in result.output or "components" in result.output
    assert not out.exists()


@pytest.mark.parametrize("k", [0, -2])
def test_preset_with_no_components_is_refused(k: int, fixture_shards: Path,
                                              tmp_path: Path) -> None:
    data = json.loads((PRESETS_DIR / "womd-tiny-mixture.json").read_text())
    data["model"]["components"] = k
    bad = tmp_path / "bad-preset.json"
    bad.write_text(json.dumps(data))
    out = tmp_path / "cvae"
    result = runner.invoke(app, ["train", "cvae", "--preset", str(bad), "--data",
                                 str(fixture_shards), "--val-data", str(fixture_shards),
                                 "--out", str(out), "--no-progress"])
    one_line_exit_2(result, "model.components", "bad-preset.json")
    assert not out.exists()


def test_futures_of_other_scenes_are_refused(tiny_pair: tuple[Path, Path], fixture_shards: Path,
                                             tmp_path: Path) -> None:
    other = tmp_path / "other-futures.parquet"
    write_futures_file(other, make_batch(3), [0.0, 1.0])  # scenes "scene-0".. not in the data
    out = tmp_path / "eval"
    out.mkdir()
    (out / "keep.txt").write_text("earlier")
    result = runner.invoke(app, ["eval", "--cvae", str(tiny_pair[0]), "--biaser",
                                 str(tiny_pair[1]), "--data", str(fixture_shards), "--futures",
                                 str(other), "--out", str(out), "--no-progress"])
    one_line_exit_2(result, "other-futures.parquet", "none of its 3 future sets")
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
