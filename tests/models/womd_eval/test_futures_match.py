"""A futures file is checked against the data before Table 2 is computed.

None of its rows matching an agent of the data (a file of another set) is an error naming
the file; a file matching some agents gives the truth columns over those, and the counts
sentence says how many have futures and how many have none.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from typer.testing import CliRunner

from models.womd import forecast_api
from models.womd.futures_truth import FuturesFileError, check_futures_match, read_futures
from preprocess.data.loader import load_samples
from rapcli.main import app
from tests.models.womd_eval.stub import StubForecaster, write_futures_file

runner = CliRunner()


@pytest.fixture()
def stub_loader(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(forecast_api, "load_forecaster",
                        lambda cvae, biaser=None, device=None: StubForecaster(
                            has_biaser=biaser is not None))


def _other_set(fixture_shards: Path, path: Path) -> Path:
    batch = load_samples(fixture_shards)
    renamed = dataclasses.replace(batch, scenario_id=[f"other-{s}" for s in batch.scenario_id])
    write_futures_file(path, renamed, [0.0, 1.0])
    return path


def test_a_futures_file_of_another_set_is_an_error(
    stub_loader: None, fixture_shards: Path, tmp_path: Path
) -> None:
    futures = _other_set(fixture_shards, tmp_path / "futures.parquet")
    with pytest.raises(FuturesFileError, match="none of its 12 future sets belongs to one of "
                                               "the 12 agents"):
        check_futures_match(read_futures(futures), sorted(fixture_shards.glob("*.parquet")))
    out = tmp_path / "eval"
    result = runner.invoke(app, ["eval", "--cvae", "c", "--biaser", "b", "--data",
                                 str(fixture_shards), "--out", str(out), "--futures",
                                 str(futures), "--no-progress"])
    assert result.exit_code == 2, result.output
    assert "futures.parquet: none of its" in result.output and "Traceback" not in result.output
    assert not out.exists()


def test_a_futures_file_matching_some_agents_says_how_many(
    stub_loader: None, fixture_shards: Path, tmp_path: Path
) -> None:
    futures = tmp_path / "futures.parquet"
    write_futures_file(futures, load_samples(fixture_shards), [0.0, 1.0], skip=(0, 1, 2))
    shards = sorted(fixture_shards.glob("*.parquet"))
    assert check_futures_match(read_futures(futures), shards) == 9
    result = runner.invoke(app, ["eval", "--cvae", "c", "--biaser", "b", "--data",
                                 str(fixture_shards), "--out", str(tmp_path / "eval"),
                                 "--futures", str(futures), "--reference-samples", "16",
                                 "--no-progress"])
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert "Truth columns over the 9 agents with re-simulated futures (2 rows whose futures " \
           "belong to another agent and 0 without a futures row left out)" in text, text
