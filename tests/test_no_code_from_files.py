"""Checkpoints and the cost cache are loaded without running anything they hold.

A pickle that writes a file when unpickled is planted as `--cvae`, as `--biaser` and as the
biaser's cost cache; each time the command refuses it in one line (exit 2) and the file the
pickle would write never appears. A text file given as a checkpoint is named as not one.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from rapcli.main import app

runner = CliRunner()


class _Planted:
    """Unpickling this calls ``os.system``: what a hostile checkpoint would do."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (os.system, (f"touch {self.marker}",))


def _plant(path: Path, marker: Path, payload: dict[str, object] | None = None) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"format": "rap-checkpoint-v1", **(payload or {}), "x": _Planted(marker)}, path)
    return path


def test_the_planted_pickle_does_run_when_loaded_unsafely(tmp_path: Path) -> None:
    """The planted file is a real threat (else the tests below could not fail)."""
    marker = tmp_path / "ran"
    _plant(tmp_path / "evil.pt", marker)
    torch.load(tmp_path / "evil.pt", weights_only=False)
    assert marker.exists()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path]:
    """A tiny didactic preset (JSON path) and a CVAE trained one epoch with it."""
    from models.didactic.presets import PRESETS_DIR

    root = tmp_path_factory.mktemp("tiny")
    raw = json.loads((PRESETS_DIR / "didactic-tiny.json").read_text())
    raw["data"] = {"train_size": 200, "val_size": 50, "cache_dir": str(root / "data")}
    raw["cvae"]["epochs"] = 1
    raw["biaser"].update({"epochs": 1, "k1": 16, "k2": 4})
    raw["eval"].update({"reference_samples": 32})
    preset = root / "tiny.json"
    preset.write_text(json.dumps(raw))
    result = runner.invoke(app, ["train", "cvae", "--preset", str(preset), "--out",
                                 str(root / "cvae"), "--no-progress"])
    assert result.exit_code == 0, result.output
    return str(preset), root / "cvae"


def _refused(result: object, marker: Path, needle: str) -> None:
    output = result.output  # type: ignore[attr-defined]
    assert result.exit_code == 2, output  # type: ignore[attr-defined]
    assert "Traceback" not in output
    errors = [line for line in output.splitlines() if "rror" in line]
    assert len(errors) == 1, output
    assert needle in output, output
    assert not marker.exists()


def test_a_planted_cvae_is_refused_unrun(tmp_path: Path, tiny: tuple[str, Path]) -> None:
    preset, cvae = tiny
    marker = tmp_path / "ran"
    evil = _plant(tmp_path / "evil" / "best.pt", marker).parent
    for args in (["train", "biaser", "--cvae", str(evil), "--out", str(tmp_path / "b")],
                 ["eval", "--cvae", str(evil), "--biaser", str(evil), "--out",
                  str(tmp_path / "e")]):
        result = runner.invoke(app, [*args, "--preset", preset, "--no-progress"])
        _refused(result, marker, "could run code")
    assert not (tmp_path / "b").exists() or not any((tmp_path / "b").iterdir())


def test_a_planted_biaser_is_refused_unrun(tmp_path: Path, tiny: tuple[str, Path]) -> None:
    preset, cvae = tiny
    marker = tmp_path / "ran"
    evil = _plant(tmp_path / "evil" / "best.pt", marker).parent
    result = runner.invoke(app, ["eval", "--preset", preset, "--cvae", str(cvae), "--biaser",
                                 str(evil), "--out", str(tmp_path / "e"), "--no-progress"])
    _refused(result, marker, "could run code")


def test_a_planted_cost_cache_is_refused_unrun(tmp_path: Path, tiny: tuple[str, Path]) -> None:
    preset, cvae = tiny
    marker = tmp_path / "ran"
    out = tmp_path / "biaser"
    _plant(out / "k1_costs.pt", marker)
    planted = (out / "k1_costs.pt").read_bytes()
    result = runner.invoke(app, ["train", "biaser", "--preset", preset, "--cvae", str(cvae),
                                 "--out", str(out), "--no-progress"])
    _refused(result, marker, "k1_costs.pt")
    assert (out / "k1_costs.pt").read_bytes() == planted  # left for the user to look at


def test_a_truncated_cost_cache_is_rebuilt(tmp_path: Path, tiny: tuple[str, Path]) -> None:
    preset, cvae = tiny
    out = tmp_path / "biaser"
    out.mkdir()
    (out / "k1_costs.pt").write_bytes(b"PK\x03\x04 truncated")
    result = runner.invoke(app, ["train", "biaser", "--preset", preset, "--cvae", str(cvae),
                                 "--out", str(out), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "rebuilding it" in result.output
    payload = torch.load(out / "k1_costs.pt", weights_only=True)
    assert set(payload) == {"key", "tensors"}


def test_a_text_file_as_cvae_is_named_as_not_a_checkpoint(
    tmp_path: Path, tiny: tuple[str, Path]
) -> None:
    preset, _ = tiny
    text = tmp_path / "notes.pt"
    text.write_text("these are my notes, not a checkpoint\n" * 20)
    result = runner.invoke(app, ["train", "biaser", "--preset", preset, "--cvae", str(text),
                                 "--out", str(tmp_path / "b"), "--no-progress"])
    _refused(result, tmp_path / "never", "notes.pt: not a checkpoint written by rap")
    assert "Memo" not in result.output
