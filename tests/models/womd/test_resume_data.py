"""`--resume` with other data is refused, naming the field; config.json is not rewritten."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rapcli.main import app

runner = CliRunner()


@pytest.mark.slow
def test_resume_with_other_data_is_refused_and_the_config_kept(
    tmp_path: Path, womd_shards: Path
) -> None:
    other = tmp_path / "other"
    shutil.copytree(womd_shards, other)
    out = tmp_path / "cvae"
    args = ["train", "cvae", "--preset", "womd-tiny", "--epochs", "1", "--val-data",
            str(womd_shards), "--out", str(out), "--no-progress"]
    assert runner.invoke(app, [*args, "--data", str(womd_shards)]).exit_code == 0
    config = (out / "config.json").read_bytes()
    last = (out / "last.pt").read_bytes()
    assert json.loads(config)["run"]["train_data"] == [str(womd_shards.resolve())]
    result = runner.invoke(app, [*args, "--data", str(other), "--resume", "--epochs", "2"])
    assert result.exit_code == 2, result.output
    assert "config field 'run.train_data' differs" in result.output
    assert "Traceback" not in result.output
    assert (out / "config.json").read_bytes() == config
    assert (out / "last.pt").read_bytes() == last
