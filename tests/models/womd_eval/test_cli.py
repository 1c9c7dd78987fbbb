"""`rap eval --data`, `rap forecast`, `rap plot forecast`, `rap bench forecast` on the fixtures.

The model is the deterministic stub (tests/models/womd_eval/stub.py), put in place of the
checkpoint loader, so these tests check the commands' wiring, files and error handling.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from models.womd import forecast_api
from preprocess.data.loader import load_samples
from preprocess.shards.schema import META_SCHEMA_VERSION
from rapcli.main import app
from tests.models.womd_eval.stub import StubForecaster, write_futures_file

runner = CliRunner()


@pytest.fixture()
def stub_loader(monkeypatch: pytest.MonkeyPatch) -> None:
    def load(cvae_dir: Path, biaser_dir: Path | None = None, device: str | None = None
             ) -> StubForecaster:
        return StubForecaster(has_biaser=biaser_dir is not None)

    monkeypatch.setattr(forecast_api, "load_forecaster", load)


@pytest.fixture(scope="module")
def futures_file(fixture_shards: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("futures") / "futures.parquet"
    write_futures_file(path, load_samples(fixture_shards), [0.0, 1.0, 2.0, 3.0])
    return path


def _eval_args(shards: Path, out: Path, *extra: str) -> list[str]:
    return ["eval", "--cvae", "c", "--biaser", "b", "--data", str(shards), "--out", str(out),
            "--sigma", "0", "0.95", "--reference-samples", "16", "--no-progress", *extra]


def test_eval_writes_table2(stub_loader: None, fixture_shards: Path, futures_file: Path,
                            tmp_path: Path) -> None:
    out = tmp_path / "eval"
    result = runner.invoke(app, _eval_args(fixture_shards, out, "--futures", str(futures_file)))
    assert result.exit_code == 0, result.output
    assert "Table 2" in result.output and "re-simulated truth" in result.output
    for name in ("table2.csv", "table2.json", "table2.md", "table2.tex", "config.json"):
        assert (out / name).is_file(), name
    payload = json.loads((out / "table2.json").read_text())
    counts = payload["counts"]
    assert counts["scenes_read"] == 12
    assert counts["evaluated"] + counts["excluded_no_final_step"] == 12
    assert counts["with_truth"] == counts["evaluated"]
    assert [r["sigma"] for r in payload["rows"]] == [None, None, 0.0, 0.95, None]
    assert payload["rows"][-1]["model"] == "re-simulated futures"
    config = json.loads((out / "config.json").read_text())
    assert config["eval"]["reference_samples"] == 16 and config["futures"] == str(futures_file)


@pytest.mark.parametrize("case", ["bad-futures", "missing-data", "bad-sigma", "old-schema"],
                         ids=["bad-futures", "missing-data", "bad-sigma", "old-schema"])
def test_eval_bad_input_one_line_exit_2(stub_loader: None, fixture_shards: Path,
                                        tmp_path: Path, case: str) -> None:
    out = tmp_path / "eval"
    bad = tmp_path / "bad.parquet"
    bad.write_text("garbage")
    old = tmp_path / "old"
    old.mkdir()
    table = pq.read_table(sorted(fixture_shards.glob("*.parquet"))[0])
    meta = dict(table.schema.metadata) | {META_SCHEMA_VERSION: b"999"}
    pq.write_table(table.replace_schema_metadata(meta), old / "old.parquet")
    args = {
        "old-schema": _eval_args(old, out),
        "bad-futures": _eval_args(fixture_shards, out, "--futures", str(bad)),
        "missing-data": _eval_args(tmp_path / "nowhere", out),
        "bad-sigma": _eval_args(fixture_shards, out)[:-1] + ["1.5", "--no-progress"],
    }[case]
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    errors = [ln for ln in result.output.splitlines() if "rror" in ln]
    assert len(errors) == 1, result.output  # one line naming the option (a usage error)
    assert "Traceback" not in result.output
    assert not out.exists()  # nothing written
    option = {"old-schema": "--data", "bad-futures": "--futures", "missing-data": "--data",
              "bad-sigma": "--sigma"}[case]
    assert f"Invalid value for {option}:" in result.output, result.output  # the option typed
    if case == "old-schema":
        assert "schema version 999" in result.output


@pytest.mark.parametrize("suffix", [".json", ".parquet"], ids=["json", "parquet"])
def test_forecast_world_coordinates(stub_loader: None, fixture_shards: Path, tmp_path: Path,
                                    suffix: str) -> None:
    out = tmp_path / f"f{suffix}"
    result = runner.invoke(app, ["forecast", "--cvae", "c", "--biaser", "b", "--data",
                                 str(fixture_shards), "--index", "3", "--sigma", "0.5",
                                 "--samples", "3", "--out", str(out)])
    assert result.exit_code == 0, result.output
    scene = forecast_api.load_scene(fixture_shards, 3)
    # Stub sample 0 at sigma 0.5: the truth shifted by 51 m along the frame's x axis.
    local = scene.agent_states[:, None, 0, 11:, :2].astype(np.float64) + [51.0, 0.0]
    expected = scene.to_world(local)[0, 0]
    if suffix == ".json":
        payload = json.loads(out.read_text())
        assert payload["frame"] == "world" and payload["sigma"] == 0.5
        got = np.array(payload["scenes"][0]["samples"][0]["xy_m"])
        assert payload["scenes"][0]["scenario_id"] == scene.scenario_id[0]
    else:
        table = pq.read_table(out)
        assert table.num_rows == 3 and table.column("sample").to_pylist() == [0, 1, 2]
        got = table.column("xy_m").combine_chunks().to_numpy_ndarray()[0]
    valid = scene.agent_valid[0, 0, 11:]
    np.testing.assert_allclose(got[valid], expected[valid], atol=1e-3)


def test_forecast_errors(stub_loader: None, fixture_shards: Path, tmp_path: Path) -> None:
    base = ["forecast", "--cvae", "c", "--data", str(fixture_shards)]
    cases = [
        (base + ["--index", "999", "--out", str(tmp_path / "f.json")], "--index"),
        (base + ["--out", str(tmp_path / "f.txt")], "--out"),
        (base + ["--sigma", "0.5", "--out", str(tmp_path / "f.json")], "--biaser"),
    ]
    for args, needle in cases:
        result = runner.invoke(app, args)
        assert result.exit_code == 2 and needle in result.output, result.output


def test_plot_forecast_with_futures(stub_loader: None, fixture_shards: Path,
                                    futures_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "scene.png"
    result = runner.invoke(app, ["plot", "forecast", "--cvae", "c", "--biaser", "b", "--data",
                                 str(fixture_shards), "--index", "0", "--samples", "4",
                                 "--futures", str(futures_file), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.stat().st_size > 10_000
    numbers = json.loads(out.with_suffix(".json").read_text())
    assert len(numbers["panels"]) == 3
    true_costs = numbers["panels"]["re-simulated futures"]["costs"]
    assert true_costs == pytest.approx([0.0, 1.0, 2.0, 3.0], abs=1e-3)


def test_bench_forecast(stub_loader: None, fixture_shards: Path, tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    result = runner.invoke(app, ["bench", "forecast", "--cvae", "c", "--data",
                                 str(fixture_shards), "--repeats", "2", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "16 / 1 samples" in result.output and "peak memory, 20 samples" in result.output
    payload = json.loads(out.read_text())
    assert set(payload["latency_ms_median"]) == {"1", "16", "256"}
    assert payload["ratio_to_one_sample"]["1"] == 1.0


def test_family_entry_point(stub_loader: None, fixture_shards: Path, tmp_path: Path) -> None:
    from models.registry import EvalRequest, UnsupportedOption
    from models.womd.forecast_api import DataSourceError
    from models.womd.table2 import evaluate_request
    from preprocess.shards.futures import FuturesFileError
    from rapio.errors import FieldError

    request = EvalRequest(cvae=Path("c"), biaser=Path("b"), out=tmp_path / "e", sigmas=(0.95,),
                          data=fixture_shards, reference_samples=8, progress=False)
    summary = evaluate_request(request)
    assert summary.columns[:4] == ["model", "sigma", "minFDE(16)", "FDE(1)"]
    assert [row[0] for row in summary.rows] == ["constant velocity", "unbiased CVAE", "RAP"]
    assert "excluded" in summary.title and (tmp_path / "e" / "table2.tex") in summary.paths
    bad = tmp_path / "bad.parquet"
    bad.write_text("x")
    # Typed errors, each naming its file or field; only the CLI words them as options.
    cases: list[tuple[dict, type[Exception], str]] = [
        ({"futures": bad}, FuturesFileError, str(bad)),
        ({"data": tmp_path / "no"}, DataSourceError, str(tmp_path / "no")),
        ({"sigmas": (2.0,)}, FieldError, "Table2Config.sigmas"),
        ({"sigmas": (0.5, 0.5)}, FieldError, "repeated"),
        ({"val_size": 3}, UnsupportedOption, "--val-size"),
    ]
    for changes, error, named in cases:
        with pytest.raises(error) as info:
            evaluate_request(dataclasses.replace(request, out=tmp_path / "x", **changes))
        assert named in str(info.value)
        if error is FieldError:
            assert (info.value.owner, info.value.field) == ("Table2Config", "sigmas")
    assert not (tmp_path / "x").exists()
    (tmp_path / "file").write_text("")
    with pytest.raises(FieldError) as out_info:
        evaluate_request(dataclasses.replace(request, out=tmp_path / "file"))
    assert (out_info.value.owner, out_info.value.field) == ("EvalRequest", "out")
