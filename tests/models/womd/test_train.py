"""End-to-end on the fixtures: both phases a few steps, resume, NaN stop, the forecaster API,
the encoder once per scene, and bad input (each a clear message, nothing overwritten)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch

from models.training.checkpoint import CheckpointError, ConfigMismatchError
from models.training.trainer import NonFiniteLossError
from models.womd.config import WomdPreset
from models.womd.cvae import WomdCVAE
from models.womd.predictor import WomdForecaster
from models.womd.train_biaser import train_womd_biaser
from models.womd.train_cvae import train_womd_cvae
from preprocess.data.loader import load_samples


@pytest.fixture(scope="module")
def trained_pair(tmp_path_factory: pytest.TempPathFactory, womd_shards: Path,
                 tiny_preset: WomdPreset) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("womd-train")
    train_womd_cvae(tiny_preset, womd_shards, womd_shards, root / "cvae", progress=False)
    train_womd_biaser(tiny_preset, root / "cvae", womd_shards, womd_shards, root / "biaser",
                      progress=False)
    return root / "cvae", root / "biaser"


def test_both_phases_write_their_files_and_finite_metrics(trained_pair: tuple[Path, Path]) -> None:
    for folder, metric in zip(trained_pair, ("val_min_fde_4", "val_risk_abs_error"),
                              strict=True):
        names = {p.name for p in folder.iterdir()}
        assert {"last.pt", "best.pt", "config.json", "metrics.jsonl", "metrics.csv"} <= names
        rows = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines()]
        assert len(rows) == 1 and rows[0]["step"] == 10  # 21 samples // batch 2
        assert all(torch.isfinite(torch.tensor(float(v))) for k, v in rows[0].items())
        assert metric in rows[0]
        config = json.loads((folder / "config.json").read_text())
        assert config["family"] == "womd"
    assert (trained_pair[1] / "k1_costs.pt").is_file()


def test_resume_continues_the_step_count_and_is_exact(
    tmp_path: Path, womd_shards: Path, tiny_preset: WomdPreset,
) -> None:
    two = dataclasses.replace(tiny_preset, cvae=dataclasses.replace(tiny_preset.cvae, epochs=2))
    straight = train_womd_cvae(two, womd_shards, womd_shards, tmp_path / "a", progress=False)
    train_womd_cvae(tiny_preset, womd_shards, womd_shards, tmp_path / "b", progress=False)
    resumed = train_womd_cvae(two, womd_shards, womd_shards, tmp_path / "b", resume=True,
                              progress=False)
    assert [r["step"] for r in resumed.history] == [10, 20]
    assert [r["epoch"] for r in resumed.history] == [1, 2]
    assert resumed.history[-1]["train_loss"] == pytest.approx(
        straight.history[-1]["train_loss"], rel=1e-6)


def test_nan_loss_stops_clearly_and_keeps_the_last_good_checkpoint(
    tmp_path: Path, womd_shards: Path, tiny_preset: WomdPreset, monkeypatch: pytest.MonkeyPatch,
) -> None:
    train_womd_cvae(tiny_preset, womd_shards, womd_shards, tmp_path, progress=False)
    before = (tmp_path / "last.pt").read_bytes()
    original = WomdCVAE.elbo_loss
    calls = {"n": 0}

    def poisoned(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        loss, parts = original(self, *args, **kwargs)
        calls["n"] += 1
        return (loss * float("nan") if calls["n"] == 3 else loss), parts

    monkeypatch.setattr(WomdCVAE, "elbo_loss", poisoned)
    two = dataclasses.replace(tiny_preset, cvae=dataclasses.replace(tiny_preset.cvae, epochs=2))
    with pytest.raises(NonFiniteLossError, match=r"epoch 2, step 13: training loss is nan.*"
                                                 r"last.pt"):
        train_womd_cvae(two, womd_shards, womd_shards, tmp_path, resume=True, progress=False)
    assert (tmp_path / "last.pt").read_bytes() == before


def test_forecaster_samples_costs_and_encodes_once_per_scene(
    trained_pair: tuple[Path, Path], womd_shards: Path,
) -> None:
    model = WomdForecaster.load(*trained_pair)
    assert model.has_biaser and model.config.name == "womd-tiny"
    batch = load_samples(womd_shards).to(model.device)
    calls = {"n": 0}
    hook = model.cvae.scene_encoder.register_forward_hook(
        lambda *_: calls.__setitem__("n", calls["n"] + 1))
    for n_samples in (1, 16, 64):
        calls["n"] = 0
        ctx = model.encode(batch)
        unbiased = model.sample(ctx, batch, n_samples)
        biased = model.sample(ctx, batch, n_samples, sigma=0.95)
        per_scene = model.sample(ctx, batch, n_samples,
                                 sigma=torch.full((len(batch.scenario_id),), 0.5))
        assert calls["n"] == 1
        for out in (unbiased, biased, per_scene):
            assert out.shape == (len(batch.scenario_id), n_samples, 80, 2)
            assert bool(torch.isfinite(out).all())
    hook.remove()
    costs = model.cost(batch, unbiased)
    assert costs.shape == (len(batch.scenario_id), 64) and bool((costs >= 0).all())
    gen = torch.Generator().manual_seed(3)
    again = torch.Generator().manual_seed(3)
    torch.testing.assert_close(model.sample(ctx, batch, 4, generator=gen),
                               model.sample(ctx, batch, 4, generator=again))
    with pytest.raises(ValueError, match=r"sigma must lie in \[0, 1\]"):
        model.sample(ctx, batch, 2, sigma=1.5)
    unbiased_only = WomdForecaster.load(trained_pair[0])
    with pytest.raises(ValueError, match="no biaser loaded"):
        unbiased_only.sample(unbiased_only.encode(batch), batch, 2, sigma=0.5)


def test_bad_folders_are_named_and_nothing_is_overwritten(
    trained_pair: tuple[Path, Path], womd_shards: Path, tiny_preset: WomdPreset, tmp_path: Path,
) -> None:
    cvae_dir, biaser_dir = trained_pair
    with pytest.raises(CheckpointError, match=r"--cvae .*biaser.*: a biaser checkpoint, "
                                              r"expected a cvae one"):
        WomdForecaster.load(biaser_dir)
    with pytest.raises(CheckpointError, match=r"--cvae .*nowhere: folder not found"):
        WomdForecaster.load(tmp_path / "nowhere")
    with pytest.raises(CheckpointError, match=r"--cvae .*biaser.*: a biaser checkpoint"):
        train_womd_biaser(tiny_preset, biaser_dir, womd_shards, womd_shards, tmp_path / "b2",
                          progress=False)
    assert not (tmp_path / "b2").exists()
    before = (cvae_dir / "last.pt").read_bytes()
    with pytest.raises(CheckpointError, match=r"last.pt: a checkpoint already exists"):
        train_womd_cvae(tiny_preset, womd_shards, womd_shards, cvae_dir, progress=False)
    assert (cvae_dir / "last.pt").read_bytes() == before
    other = dataclasses.replace(tiny_preset, model=dataclasses.replace(tiny_preset.model,
                                                                        width=12))
    with pytest.raises(ConfigMismatchError, match=r"config field 'model.width' differs"):
        train_womd_cvae(other, womd_shards, womd_shards, cvae_dir, resume=True, progress=False)
    with pytest.raises(ConfigMismatchError, match=r"'model.width' differs"):
        train_womd_biaser(other, cvae_dir, womd_shards, womd_shards, tmp_path / "b3",
                          progress=False)
    assert (cvae_dir / "last.pt").read_bytes() == before
    from preprocess.data.stream import DataSourceError

    with pytest.raises(DataSourceError, match=r"missing: data folder or shard not found"):
        train_womd_cvae(tiny_preset, tmp_path / "missing", womd_shards, tmp_path / "c2",
                        progress=False)
    assert not (tmp_path / "c2").exists()


def test_a_didactic_checkpoint_is_not_a_womd_run(tmp_path: Path) -> None:
    from models.training.checkpoint import save_checkpoint

    save_checkpoint(tmp_path / "best.pt", {"config": {"phase": "cvae", "name": "didactic"}})
    with pytest.raises(CheckpointError, match=r"not a WOMD run \(family None"):
        WomdForecaster.load(tmp_path)


def test_bench_train_prints_every_stage_and_the_ratio(womd_shards: Path, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from rapcli.main import app

    out = tmp_path / "bench.json"
    result = CliRunner().invoke(app, ["bench", "train", "--preset", "womd-tiny", "--data",
                                      str(womd_shards), "--repeats", "1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    for label in ("CVAE step", "K1 cache", "biaser step", "reference design",
                  "ratio reference / ours", "shard stream"):
        assert label in result.output
    figures = json.loads(out.read_text())
    assert figures["reference_over_ours"] > 0 and figures["cvae_samples_per_s"] > 0
    missing = CliRunner().invoke(app, ["bench", "train", "--data", str(tmp_path / "none")])
    assert missing.exit_code == 2 and "none: data folder not found" in missing.output


def test_cli_errors_are_one_line_naming_the_option(womd_shards: Path, tmp_path: Path,
                                                   trained_pair: tuple[Path, Path]) -> None:
    from typer.testing import CliRunner

    from rapcli.main import app

    runner = CliRunner(env={"COLUMNS": "400"})  # no wrapping inside Typer's error box
    no_data = runner.invoke(app, ["train", "cvae", "--preset", "womd-tiny", "--out",
                                  str(tmp_path / "x")])
    assert no_data.exit_code == 2 and "--data" in no_data.output
    missing = runner.invoke(app, ["train", "cvae", "--preset", "womd-tiny", "--data",
                                  str(tmp_path / "gone"), "--val-data", str(womd_shards),
                                  "--out", str(tmp_path / "x")])
    assert missing.exit_code == 2 and "gone: data folder or shard not found" in missing.output
    as_cvae = runner.invoke(app, ["train", "biaser", "--preset", "womd-tiny", "--cvae",
                                  str(trained_pair[1]), "--data", str(womd_shards), "--out",
                                  str(tmp_path / "y")])
    assert as_cvae.exit_code == 2
    assert "a biaser checkpoint, expected a cvae one" in as_cvae.output
    assert "Traceback" not in as_cvae.output and not (tmp_path / "x").exists()


def test_data_too_small_for_one_batch_is_refused_before_anything_is_written(
        womd_shards: Path, tmp_path: Path, trained_pair: tuple[Path, Path]) -> None:
    # a batch of 64 is larger than the 21 fixture samples: with drop_last every
    # epoch would take no optimiser step (and a 200-epoch run would save an untrained model)
    from typer.testing import CliRunner

    from models.womd.presets import preset_path
    from rapcli.main import app

    preset = json.loads(preset_path("womd-tiny").read_text())
    for phase in ("cvae", "biaser"):
        preset[phase]["batch_size"] = 64
    big_batch = tmp_path / "womd-tiny-batch64.json"
    big_batch.write_text(json.dumps(preset))
    runner = CliRunner(env={"COLUMNS": "400"})
    for phase, extra in (("cvae", []), ("biaser", ["--cvae", str(trained_pair[0])])):
        out = tmp_path / phase
        result = runner.invoke(app, ["train", phase, "--preset", str(big_batch), "--data",
                                     str(womd_shards), "--val-data", str(womd_shards),
                                     "--out", str(out), *extra])
        assert result.exit_code == 2, result.output
        assert (f"Invalid value for --data: 21 training samples make no full batch of "
                f"{phase}.batch_size 64") in result.output
        assert "Traceback" not in result.output and not out.exists()


def test_a_biaser_of_another_code_version_is_named_as_the_biaser(
    trained_pair: tuple[Path, Path], tmp_path: Path,
) -> None:
    import shutil

    cvae, biaser = trained_pair
    other = tmp_path / "biaser"
    shutil.copytree(biaser, other)
    payload = torch.load(other / "best.pt", weights_only=True)
    payload["config"]["biaser"]["a_later_option"] = 1.0  # written by a newer version
    torch.save(payload, other / "best.pt")
    with pytest.raises(CheckpointError, match=rf"--biaser {other}: .*best.pt: biaser: "
                                              r"unknown field\(s\) \['a_later_option'\]"):
        WomdForecaster.load(cvae, other)
