"""The dependency table of docs/design.md section 3, checked by import-linter.

The contracts live in pyproject.toml (`[tool.importlinter]`); this test runs them, so the
README's test command checks them. A second test plants an upward import in a throw-away
package to show that the checker does fail.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python 3.11+

REPO = Path(__file__).resolve().parents[1]
# In a child process: import-linter's output and its stream handling stay out of pytest's
# capture (run in-process after tests/preprocess/test_womd_real.py, it wrote to a closed stream).
_LINT = (
    "import sys; from importlinter.cli import lint_imports; "
    "sys.exit(lint_imports(config_filename=sys.argv[1], no_cache=True))"
)


def _lint(config: Path, cwd: Path, extra_path: Path | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        str(p) for p in (extra_path, REPO) if p is not None
    )}  # fmt: skip
    return subprocess.run(
        [sys.executable, "-c", _LINT, str(config)], cwd=cwd, env=env, capture_output=True,
        text=True, timeout=300,
    )  # fmt: skip


def test_import_contracts_hold() -> None:
    run = _lint(REPO / "pyproject.toml", REPO)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "4 kept, 0 broken" in run.stdout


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


def test_no_upward_import_is_excused() -> None:
    # futures.parquet's reader sits below both synth/ and models/: nothing needs an exception
    config = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["importlinter"]
    assert all(not c.get("ignored_imports") for c in config["contracts"])


def test_an_upward_import_breaks_the_contract(tmp_path: Path) -> None:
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
    run = _lint(config, tmp_path, extra_path=tmp_path)
    assert run.returncode != 0
    assert "toylow -> toyhigh" in run.stdout, run.stdout + run.stderr
