"""The research scripts docs/womd.md quotes run on the fixtures and use only public names."""

from __future__ import annotations

import ast
import runpy
import sys
from pathlib import Path

import pytest

from preprocess.data.loader import load_samples
from tests.models.womd_eval.stub import write_futures_file

SCRIPTS = Path(__file__).resolve().parents[3] / "scripts"
NAMES = ("womd-calibration.py", "womd-calibration-bounds.py", "womd-k1-bias.py",
         "womd-biaser-diagnosis.py", "womd-error-decomposition.py")


def test_docs_quote_exactly_these_scripts() -> None:
    doc = (SCRIPTS.parent / "docs" / "womd.md").read_text()
    quoted = {name for name in (p.name for p in SCRIPTS.glob("womd-*.py")) if name in doc}
    assert quoted == set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_imports_only_public_names(name: str) -> None:
    tree = ast.parse((SCRIPTS / name).read_text())
    private = [
        f"{node.module}.{alias.name}" for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0
        and not node.module.startswith("__")
        for alias in node.names
        if alias.name.startswith("_") or any(p.startswith("_") for p in node.module.split("."))
    ]
    assert private == []


def _run(name: str, args: list[str], monkeypatch: pytest.MonkeyPatch,
         capsys: pytest.CaptureFixture[str]) -> str:
    monkeypatch.setattr(sys, "argv", [str(SCRIPTS / name), *args])
    runpy.run_path(str(SCRIPTS / name), run_name="__main__")
    return capsys.readouterr().out


@pytest.fixture(scope="module")
def futures_file(fixture_shards: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("scripts_futures") / "futures.parquet"
    write_futures_file(path, load_samples(fixture_shards), [0.0, 1.0, 2.0, 3.0])
    return path


def test_each_script_runs_on_the_fixtures(tiny_pair: tuple[Path, Path], fixture_shards: Path,
                                          futures_file: Path, tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    from models.womd.table2 import Table2Config, run_table2

    cvae, biaser = (str(p) for p in tiny_pair)
    shards = str(fixture_shards)
    out = _run("womd-calibration.py", [cvae, shards, str(futures_file), "12", "0,1"],
               monkeypatch, capsys)
    assert out.startswith("scenes 12;") and "T=0.0: FDE(1)" in out and "T=1.0: FDE(1)" in out
    out = _run("womd-error-decomposition.py", [cvae, shards, str(futures_file), "12"],
               monkeypatch, capsys)
    assert out.startswith("scenes 12;") and "== all (" in out and "sim-mean disp" in out
    out = _run("womd-k1-bias.py", [cvae, shards, "12"], monkeypatch, capsys)
    assert out.startswith("12 scenes, 1024 unbiased samples") and "K = 256:" in out
    out = _run("womd-biaser-diagnosis.py", [cvae, biaser, shards, "0.95", "12"], monkeypatch,
               capsys)
    assert out.startswith("sigma 0.95; 12 scenes") and "mean cost, oracle: all" in out
    run_table2(Path(cvae), Path(biaser), fixture_shards, tmp_path / "eval",
               Table2Config(sigmas=(0.5, 0.95), reference_samples=16, batch_size=8),
               futures_path=futures_file, device="cpu", progress=False)
    table = str(tmp_path / "eval" / "table2.json")
    out = _run("womd-calibration-bounds.py", [table, table], monkeypatch, capsys)
    assert out.count(f"== {table}") == 2 and "FDE(1)" in out and "met" in out
