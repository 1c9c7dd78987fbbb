"""Every repository path and every `rap` command a doc names exists.

Docs checked: README.md, CHANGELOG.md, docs/*.md, fixtures/README.md, tests/golden/README.md.

- Paths: in backticks, in Markdown links and in code blocks, every word that starts with one of
  the repository's top-level folders (`models/...`, `tests/...`) or names a top-level file
  (`pyproject.toml`) must exist; relative links (`[x](schema.md)`) are resolved from the doc's
  folder. A trailing `::test` or `:line` is dropped; a glob must match something.
- Commands: `rap ...` in backticks and code blocks (also `python -m rapcli ...` and
  `torchrun ... -m rapcli ...`): each sub-command must exist in the Typer app, where `a/b` and
  `a|b` name alternatives, and each `--option` after the command must be one of its options.
"""

from __future__ import annotations

import re
import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import typer.main

from rapcli.main import app

REPO = Path(__file__).resolve().parents[1]
DOCS = sorted(
    [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
    + [p for p in (REPO / "CHANGELOG.md", REPO / "fixtures" / "README.md",
                   REPO / "tests" / "golden" / "README.md") if p.is_file()]
)  # fmt: skip
TOP_DIRS = tuple(
    p.name for p in REPO.iterdir() if p.is_dir() and not p.name.startswith(".")
    and p.name not in {"runs", "build", "dist"} and not p.name.endswith(".egg-info")
) + (".ci",)  # fmt: skip
TOP_FILES = ("README.md", "CHANGELOG.md", "pyproject.toml", ".gitignore")

_BACKTICK = re.compile(r"`([^`\n]+)`")
_LINK = re.compile(r"\]\(([^)\s]+)\)")
_FENCE = re.compile(r"^```.*?$(.*?)^```", re.S | re.M)
_STRIP = "`'\"()[]{}<>,;.:"


@dataclass(frozen=True)
class Mention:
    """Something a doc names, with where."""

    doc: Path
    text: str

    def where(self) -> str:
        return f"{self.doc.relative_to(REPO)}: {self.text!r}"


def _code_blocks(text: str) -> list[str]:
    """The code blocks of a doc, continuation lines joined."""
    return [m.group(1).replace("\\\n", " ") for m in _FENCE.finditer(text)]


def _prose(text: str) -> str:
    return _FENCE.sub("", text)


def _path_words(text: str) -> list[str]:
    words = []
    for block in _code_blocks(text):
        words += block.split()
    for span in _BACKTICK.findall(_prose(text)):
        if not re.match(r"(\S*/)?rap ", span):  # commands: checked against the app below
            words += span.split()
    return words


def _as_repo_path(word: str) -> str | None:
    """The repository path a word names, or None when it names none."""
    word = word.strip(_STRIP)
    word = word.split("::")[0]
    word = re.sub(r":\d+(-\d+)?$", "", word)
    word = word.split("#")[0]
    if word.startswith("./"):
        word = word[2:]
    if word in TOP_FILES:
        return word
    head = word.split("/")[0]
    # DIR, OUT/x, viewer-NAME.png, $VAR, ...: placeholders, not paths (README is a real name).
    placeholder = re.search(
        r"[$]|\.\.\.|(^|/|-)[A-Z_]{2,}(\.[a-z]+)?(/|$)", word.replace("README", "r")
    )
    if "/" in word and head in TOP_DIRS and not placeholder:
        return word.rstrip(".,:;")
    return None


def _path_mentions() -> list[tuple[Mention, Path, bool]]:
    """(mention, path to check, is a glob)."""
    found = []
    for doc in DOCS:
        text = doc.read_text(encoding="utf-8")
        for word in _path_words(text):
            path = _as_repo_path(word)
            if path is not None:
                found.append((Mention(doc, word), REPO / path, any(c in path for c in "*?[")))
        for target in _LINK.findall(text):
            if re.match(r"[a-z]+://|#|mailto:", target):
                continue
            target = target.split("#")[0]
            if target:
                found.append((Mention(doc, target), (doc.parent / target).resolve(), False))
    return found


PATHS = _path_mentions()


def test_docs_name_paths_at_all():
    assert len(DOCS) >= 10
    assert len(PATHS) > 100  # the parser finds them (a broken regex would pass everything)
    assert any(p.name == "manifest.py" for _, p, _ in PATHS)


@pytest.mark.parametrize(("mention", "path", "glob"), PATHS, ids=lambda v: getattr(v, "text", ""))
def test_path_exists(mention: Mention, path: Path, glob: bool):
    if glob:
        matches = list(REPO.glob(str(path.relative_to(REPO))))
        assert matches, f"{mention.where()}: the glob matches nothing in the repository"
    else:
        assert path.exists(), f"{mention.where()}: no such file or folder in the repository"


# Commands ------------------------------------------------------------------------------------

ROOT = typer.main.get_command(app)


def _command_words(text: str) -> list[list[str]]:
    """Word lists after `rap` (or `-m rapcli`) in code blocks and backtick spans."""
    found = []
    lines = [line for block in _code_blocks(text) for line in block.splitlines()]
    lines += [s for s in _BACKTICK.findall(_prose(text)) if re.match(r"(\S*/)?rap ", s)]
    for line in lines:
        line = line.split(" #")[0]
        try:
            words = shlex.split(line, comments=False)
        except ValueError:
            words = line.split()
        for i, word in enumerate(words):
            if (
                word == "rap"
                or word.endswith("/rap")
                or (word == "rapcli" and i > 0 and words[i - 1] == "-m")
            ):
                rest = []
                for w in words[i + 1 :]:
                    if w in ("|", "&&", ";", ">", "2>&1", "&", "||") or w.startswith(">"):
                        break
                    rest.append(w)
                found.append(rest)
    return found


def _command_mentions() -> list[tuple[Mention, list[str]]]:
    out = []
    for doc in DOCS:
        for words in _command_words(doc.read_text(encoding="utf-8")):
            out.append((Mention(doc, "rap " + " ".join(words)), words))
    return out


COMMANDS = _command_mentions()


def _options(command: Any) -> set[str]:
    opts = {"--help"}
    for param in command.params:
        names = (*param.opts, *getattr(param, "secondary_opts", ()))
        opts.update(o for o in names if o.startswith("--"))
    return opts


def _check(mention: Mention, command: Any, words: list[str]) -> None:
    """Walk `words` down the command tree (typer's own click: groups have `.commands`)."""
    if not words:
        return
    word, rest = words[0].strip("[]`,."), words[1:]
    if hasattr(command, "commands"):
        if word in ("...", "") or word.startswith("-"):
            if word.startswith("--"):
                assert word.split("=")[0] in _options(command), mention.where()
            return
        names = [n for n in re.split(r"[/|]", word) if n]
        for name in names:
            sub = command.commands.get(name)
            assert sub is not None, (
                f"{mention.where()}: `{name}` is not a sub-command of "
                f"`{command.name}` (it has {sorted(command.commands)})"
            )
            _check(mention, sub, rest)
        return
    options = _options(command)
    for w in words:
        w = w.strip("[]`,.()")
        if w.startswith("--") and re.match(r"--[a-z]", w):
            name = w.split("=")[0]
            assert name in options, (
                f"{mention.where()}: `{command.name}` has no option {name} "
                f"(it has {sorted(options)})"
            )


def test_docs_name_commands_at_all():
    assert len(COMMANDS) > 30
    assert any(words[:1] == ["preprocess"] for _, words in COMMANDS)


@pytest.mark.parametrize(("mention", "words"), COMMANDS, ids=lambda v: getattr(v, "text", ""))
def test_command_exists(mention: Mention, words: list[str]):
    _check(mention, ROOT, words)


def test_checker_catches_what_does_not_exist():
    fake = Mention(REPO / "README.md", "fake")
    with pytest.raises(AssertionError, match="not a sub-command"):
        _check(fake, ROOT, ["preprocss", "x"])
    with pytest.raises(AssertionError, match="no option --wrkers"):
        _check(fake, ROOT, ["preprocess", "x", "--wrkers", "2"])
    _check(fake, ROOT, ["train", "cvae|biaser"])
    with pytest.raises(AssertionError, match="not a sub-command"):
        _check(fake, ROOT, ["train", "cvae|biased"])
    assert _as_repo_path("`preprocess/bench.py:12`") == "preprocess/bench.py"
    assert _as_repo_path("tests/test_x.py::test_y") == "tests/test_x.py"
    assert _as_repo_path("runs/demo/") is None and _as_repo_path("/data/womd") is None
    assert _as_repo_path("synth/families/FAMILY.py") is None  # a placeholder
    assert _as_repo_path("tests/golden/README.md") == "tests/golden/README.md"
