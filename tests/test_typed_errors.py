"""Library code raises typed errors naming the field; nobody reads a message to route it."""

from __future__ import annotations

import pickle
import re
from pathlib import Path

from rapio.errors import FieldError

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("rapcli", "viewer", "planning", "synth", "models", "preprocess", "sim", "riskcore",
            "rapio")
# Deciding something from an exception's text: `"x" in str(exc)`, a regex over it, or its
# first argument compared with something.
PARSING = re.compile(
    r"""(['"][^'"]*['"]\s+(not\s+)?in\s+str\(\s*\w+\s*\))"""
    r"""|(re\.(match|search|fullmatch|sub|findall)\([^\n]*str\(\s*(e|exc|err|error)\s*\))"""
    r"""|(\.args\[0\]\s*(==|!=|in|\.startswith))""",
)


def test_field_error_keeps_owner_and_field_through_pickle() -> None:
    exc = FieldError("SynthConfig", "scenes", "SynthConfig.scenes must be >= 1, got 0")
    back = pickle.loads(pickle.dumps(exc))  # raised in a worker, re-raised in the parent
    assert isinstance(back, ValueError)
    assert (back.owner, back.field, str(back)) == (exc.owner, exc.field, str(exc))


def test_the_pattern_finds_message_parsing() -> None:
    planted = [
        'option = "--sigma" if "sigmas" in str(exc) else "--x"',
        'named = re.match(r"(--[a-z-]+)", str(exc))',
        'text = re.sub(r"SynthConfig\\.(\\w+)", f, str(exc))',
        'if exc.args[0].startswith("--"):',
    ]
    assert all(PARSING.search(line) for line in planted)
    assert not PARSING.search('typer.echo(f"error: {exc}")')


def test_no_package_routes_an_error_by_its_message() -> None:
    found = [
        f"{path.relative_to(REPO)}:{number}: {line.strip()}"
        for package in PACKAGES
        for path in sorted((REPO / package).rglob("*.py"))
        for number, line in enumerate(path.read_text().splitlines(), 1)
        if PARSING.search(line)
    ]
    assert found == []
