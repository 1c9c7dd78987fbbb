"""Ctrl-C in `rap train` / `rap eval`: one line saying what was kept, exit 130 (128 + SIGINT)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

import models.registry
from rapcli.main import app

runner = CliRunner()


class _InterruptedFamily:
    """A family whose every entry point is interrupted by Ctrl-C."""

    def _interrupt(self, *args: Any) -> Any:
        raise KeyboardInterrupt

    train_cvae = train_biaser = evaluate = _interrupt


@pytest.fixture
def interrupted(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(models.registry, "family_of", lambda preset: _InterruptedFamily())


def test_train_before_the_first_epoch(interrupted: None, tmp_path: Path) -> None:
    out = tmp_path / "cvae"
    result = runner.invoke(app, ["train", "cvae", "--preset", "didactic-tiny", "--out", str(out)])
    assert result.exit_code == 130
    assert "interrupted (Ctrl-C)" in result.output
    assert f"no epoch finished, so {out} holds no checkpoint" in result.output
    assert not out.exists()


def test_train_after_an_epoch_names_last_pt(interrupted: None, tmp_path: Path) -> None:
    out = tmp_path / "biaser"
    out.mkdir()
    (out / "last.pt").write_bytes(b"checkpoint")
    result = runner.invoke(app, ["train", "biaser", "--preset", "didactic-tiny", "--cvae",
                                 str(tmp_path / "cvae"), "--out", str(out)])
    assert result.exit_code == 130
    assert f"{out / 'last.pt'} holds the last finished epoch" in result.output
    assert "--resume" in result.output
    assert (out / "last.pt").read_bytes() == b"checkpoint"


def test_eval(interrupted: None, tmp_path: Path) -> None:
    result = runner.invoke(app, ["eval", "--preset", "didactic-tiny", "--cvae", str(tmp_path),
                                 "--biaser", str(tmp_path), "--out", str(tmp_path / "eval")])
    assert result.exit_code == 130
    assert "evaluation writes its files only at the end" in result.output


def test_only_rank_zero_prints(interrupted: None, tmp_path: Path,
                               monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RANK", "1")
    result = runner.invoke(app, ["train", "cvae", "--preset", "didactic-tiny", "--out",
                                 str(tmp_path / "cvae")])
    assert result.exit_code == 130
    assert "interrupted" not in result.output


def test_womd_eval(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import models.womd.table2

    def interrupt(*args: Any, **kwargs: Any) -> Any:
        raise KeyboardInterrupt

    monkeypatch.setattr(models.womd.table2, "run_table2", interrupt)
    result = runner.invoke(app, ["eval", "--cvae", str(tmp_path), "--biaser", str(tmp_path),
                                 "--data", str(tmp_path), "--out", str(tmp_path / "eval"),
                                 "--sigma", "0.95"])
    assert result.exit_code == 130
    assert "evaluation writes its files only at the end" in result.output


def _interrupt(*args: Any, **kwargs: Any) -> Any:
    raise KeyboardInterrupt


def test_plan_keeps_the_earlier_tables(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import planning.pipeline

    monkeypatch.setattr(planning.pipeline, "run_plan", _interrupt)
    out = tmp_path / "plan"
    out.mkdir()
    (out / "table1.csv").write_text("earlier")
    result = runner.invoke(app, ["plan", "--rows", "table1", "--out", str(out)])
    assert result.exit_code == 130, result.output
    assert "interrupted (Ctrl-C): the tables are written only once every row has run" in (
        " ".join(result.output.split()))
    assert (out / "table1.csv").read_text() == "earlier"


def test_plan_closed_loop(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import planning.closed_loop.run

    monkeypatch.setattr(planning.closed_loop.run, "run_closed_loop", _interrupt)
    result = runner.invoke(app, ["plan-closed-loop", "--episodes", "1", "--rows", "none",
                                 "--row", "route,1,reference,-,nominal",
                                 "--out", str(tmp_path / "cl")])
    assert result.exit_code == 130, result.output
    assert "what OUT holds is an earlier run's" in " ".join(result.output.split())
