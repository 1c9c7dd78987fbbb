"""The dependency table of docs/design.md section 3, checked by import-linter.

The contracts live in pyproject.toml (`[tool.importlinter]`); this test runs them, so the
README's test command checks them. A second test plants an upward import in a throw-away
package to show that the checker does fail.
"""

from __future__ import annotations

import re
import sys
import textwrap
from pathlib import Path

import pytest
from importlinter import cli as importlinter_cli  # the dev extra pins it: fail, never skip

tomllib = pytest.importorskip("tomllib")  # Python 3.11+

REPO = Path(__file__).resolve().parents[1]


def test_import_contracts_hold(capsys: pytest.CaptureFixture[str]) -> None:
    code = importlinter_cli.lint_imports(
        config_filename=str(REPO / "pyproject.toml"), no_cache=True
    )
    out = capsys.readouterr().out
    assert code == 0, out
    assert "3 kept, 0 broken" in out


def test_design_table_packages_are_all_in_the_contract() -> None:
    config = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["importlinter"]
    table = (REPO / "docs" / "design.md").read_text().split("## 3. Packages")[1].split("## 4")[0]
    documented = set(re.findall(r"^\| `([a-z_]+)/` \|", table, re.M))
    assert {"rapcli", "viewer", "synth", "models", "planning", "sim", "riskcore", "rapio"} <= (
        documented
    )
    assert documented <= set(config["root_packages"])
    layers = next(c for c in config["contracts"] if c["id"] == "packages")["layers"]
    in_layers = {name.strip() for layer in layers for name in layer.split("|")}
    assert in_layers == set(config["root_packages"])


def test_an_upward_import_breaks_the_contract(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    for name, body in {
        "toyhigh": "",
        "toylow": "def f():\n    from toyhigh import thing  # lazy, still counted\n",
    }.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text(body)
    (tmp_path / "toyhigh" / "thing.py").write_text("")
    config = tmp_path / "contracts.toml"
    config.write_text(
        textwrap.dedent(
            """
            [tool.importlinter]
            root_packages = ["toyhigh", "toylow"]

            [[tool.importlinter.contracts]]
            name = "toy layers"
            type = "layers"
            layers = ["toyhigh", "toylow"]
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    for mod in [m for m in sys.modules if m.startswith("toy")]:
        monkeypatch.delitem(sys.modules, mod)
    code = importlinter_cli.lint_imports(config_filename=str(config), no_cache=True)
    out = capsys.readouterr().out
    assert code != 0
    assert "toylow -> toyhigh" in out
