"""The check every bad-input test of the WOMD commands makes on a CliRunner result."""

from __future__ import annotations

from typing import Any


def one_line_exit_2(result: Any, *words: str) -> None:
    """Exit 2, no traceback, one error line holding ``words`` (option errors of the CLI
    parser come with its two usage lines)."""
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output, result.output
    errors = [line for line in result.output.splitlines()
              if line.lower().startswith("error")]
    assert len(errors) == 1, result.output
    for word in words:
        assert word in errors[0], errors[0]
