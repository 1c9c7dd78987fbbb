"""The `rap` command tree: every group and command a user reaches, and fast `--help`."""

from __future__ import annotations

import subprocess
import sys

import typer
from typer.main import get_command

from rapcli.main import app

EXPECTED = {
    "preprocess": None,
    "inspect": None,
    "eval": None,
    "plan": None,
    "plan-closed-loop": None,
    "didactic": None,
    "forecast": None,
    "view": None,
    "train": {"cvae", "biaser"},
    "plot": {
        "scene",
        "travel-histogram",
        "risk-vs-samples",
        "latent",
        "planner-cost",
        "planner-time",
        "ttc-map",
        "forecast",
    },
    "bench": {"preprocess", "planner", "train", "forecast", "viewer"},
    "fixtures": {"generate", "check"},
    "sim": {"generate"},
    "synth": {"generate", "stats", "benchmark"},
}


def test_command_tree_is_the_documented_one() -> None:
    root = get_command(app)
    assert isinstance(root, typer.core.TyperGroup)
    assert set(root.commands) == set(EXPECTED)
    for name, subcommands in EXPECTED.items():
        command = root.commands[name]
        if subcommands is None:
            assert not isinstance(command, typer.core.TyperGroup), name
        else:
            assert isinstance(command, typer.core.TyperGroup), name
            assert set(command.commands) == subcommands, name


def test_help_does_not_import_heavy_libraries() -> None:
    # Command modules import torch / pyarrow / TensorFlow inside the commands, so `rap --help`
    # and shell completion stay fast.
    code = (
        "import sys; from rapcli.main import app; "
        "heavy = [m for m in ('torch', 'tensorflow', 'pyarrow') if m in sys.modules]; "
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_version_is_the_installed_package_version() -> None:
    from importlib.metadata import version

    from typer.testing import CliRunner

    result = CliRunner().invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output.strip() == f"rap {version('rap-toolkit')}"
