"""`rap plan` / `rap bench planner` take --cvae / --biaser, and the older --cvae-dir /
--biaser-dir as hidden aliases that reach the library the same way."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from rapcli.main import app

runner = CliRunner()


def _run_folder(path: Path) -> Path:
    path.mkdir()
    (path / "best.pt").write_bytes(b"")  # what the option's check looks for
    return path


@pytest.fixture
def calls(monkeypatch: pytest.MonkeyPatch) -> list[tuple[Any, ...]]:
    import planning.pipeline

    seen: list[tuple[Any, ...]] = []
    monkeypatch.setattr(planning.pipeline, "run_plan",
                        lambda rows, config, out, cvae, biaser, name, threads: seen.append(
                            ("plan", cvae, biaser)))  # fmt: skip
    monkeypatch.setattr(planning.pipeline, "run_bench",
                        lambda samples, repeats, out, cvae, biaser: seen.append(
                            ("bench", cvae, biaser)))  # fmt: skip
    return seen


@pytest.mark.parametrize("names", [("--cvae", "--biaser"), ("--cvae-dir", "--biaser-dir")])
@pytest.mark.parametrize("command", [["plan", "--rows", "table1"], ["bench", "planner"]])
def test_new_and_old_names_give_the_same_pair(
    tmp_path: Path, calls: list[tuple[Any, ...]], names: tuple[str, str], command: list[str]
) -> None:
    cvae, biaser = _run_folder(tmp_path / "cvae"), _run_folder(tmp_path / "biaser")
    result = runner.invoke(app, [*command, names[0], str(cvae), names[1], str(biaser),
                                 "--out", str(tmp_path / ("out" if command[0] == "plan"
                                                          else "t.json"))])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert calls == [(command[0], cvae, biaser)]


def test_both_names_at_once_are_refused(tmp_path: Path, calls: list[tuple[Any, ...]]) -> None:
    cvae = _run_folder(tmp_path / "cvae")
    result = runner.invoke(app, ["plan", "--cvae", str(cvae), "--cvae-dir", str(cvae)])
    assert result.exit_code == 2
    assert "--cvae-dir: give --cvae only" in result.output
    assert calls == []


def test_a_biaser_without_its_cvae_names_the_new_option(tmp_path: Path) -> None:
    biaser = _run_folder(tmp_path / "biaser")
    result = runner.invoke(app, ["plan", "--biaser-dir", str(biaser)])
    assert result.exit_code == 2
    assert "give --cvae too" in result.output


@pytest.mark.parametrize("command", [["plan"], ["bench", "planner"]])
def test_help_shows_the_new_names_only(command: list[str]) -> None:
    text = runner.invoke(app, [*command, "--help"]).output
    assert "--cvae " in text and "--biaser " in text
    assert "--cvae-dir" not in text and "--biaser-dir" not in text
