"""Every wrong command-line value ends in one line naming the option, exit code 2.

The first tests walk the whole command tree of the app, so commands added later are covered
without editing this file: `--help` works, an unknown option and a value of the wrong type
(a word for a number, an unknown choice) exit 2 without a traceback. The others are the
cases the library used to answer with a traceback.
"""

from __future__ import annotations

import enum
import types
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import typer.main
from typer.testing import CliRunner

from rapcli.main import app

runner = CliRunner()


def _leaves(group: Any, prefix: list[str]) -> Iterator[tuple[list[str], Any]]:
    for name, command in sorted(group.commands.items()):
        if hasattr(command, "commands"):
            yield from _leaves(command, [*prefix, name])
        else:
            yield [*prefix, name], command


LEAVES = list(_leaves(typer.main.get_command(app), []))
IDS = [" ".join(path) for path, _ in LEAVES]


def _base(annotation: Any) -> Any:
    """int for `int | None` and `list[int]`, the type itself otherwise."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        return _base(args[0]) if len(args) == 1 else annotation
    if origin in (list, tuple):
        return _base(typing.get_args(annotation)[0])
    return annotation


def _annotation(param: Any) -> Any:
    return _base(param.type_descriptor.annotation)


def _bogus(param: Any) -> str | None:
    """A value of the wrong type for a typed parameter, None when any string is a value."""
    typ = _annotation(param)
    if typ in (int, float):
        return "not-a-number"
    if isinstance(typ, type) and issubclass(typ, enum.Enum):
        return "no-such-choice"
    return None


def _required_args(command: Any, skip: str) -> list[str]:
    """Placeholder values for every required parameter but `skip`."""
    args: list[str] = []
    for param in command.params:
        if not param.required or param.name == skip:
            continue
        value = "/nonexistent/placeholder" if _annotation(param) is Path else "x"
        args += [value] if param.param_type_name == "argument" else [param.opts[0], value]
    return args


def _assert_clean_usage_error(result: Any, *needles: str) -> None:
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert not isinstance(result.exception, Exception) or isinstance(
        result.exception, SystemExit
    ), repr(result.exception)
    for needle in needles:
        assert needle in result.output, result.output


def test_the_walk_sees_every_command() -> None:
    assert len(LEAVES) >= 19  # the 19 of this writing; new commands add more
    assert {"preprocess", "inspect", "plan", "train cvae", "sim generate"} <= set(IDS)


@pytest.mark.parametrize(("path", "command"), LEAVES, ids=IDS)
def test_every_command_has_help_and_refuses_bad_options(path: list[str], command: Any) -> None:
    result = runner.invoke(app, [*path, "--help"])
    assert result.exit_code == 0, result.output
    assert "Usage:" in result.output
    _assert_clean_usage_error(
        runner.invoke(app, [*path, "--no-such-option", "1"]), "No such option"
    )
    typed = [p for p in command.params if p.param_type_name == "option" and _bogus(p)]
    for param in typed:
        args = [*path, *_required_args(command, param.name), param.opts[0], _bogus(param)]
        result = runner.invoke(app, args)
        _assert_clean_usage_error(result)
        assert "Invalid value" in result.output or "Missing" in result.output, result.output


def test_version() -> None:
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.output.startswith("rap 0."), result.output


@pytest.fixture
def a_file(tmp_path: Path) -> Path:
    path = tmp_path / "a_file"
    path.write_text("not a folder")
    return path


@pytest.fixture
def empty_dir(tmp_path: Path) -> Path:
    path = tmp_path / "empty"
    path.mkdir()
    return path


BAD_VALUES = [
    (["plan", "--rows", "bogus"], "'--rows'"),
    (["plan", "--rows", "oracle", "--scene", "bogus"], "'--scene'"),
    (["plan", "--rows", "oracle", "--episodes", "0"], "'--episodes'"),
    (["plan", "--rows", "none", "--row", "garbage"], "'--row'"),
    (["plan", "--rows", "none", "--row", "rap,x,risk-neutral,0.9,1"], "'--row'"),
    (["plan", "--rows", "oracle", "--out", "{file}"], "'--out'"),
    (["plan", "--biaser", "{empty}"], "'--biaser'"),
    (["plan", "--cvae", "{empty}"], "'--cvae'"),
    (["plan", "--biaser-dir", "{empty}"], "'--biaser-dir'"),  # the older names, still taken
    (["plan", "--cvae-dir", "{empty}"], "'--cvae-dir'"),
    (["plan", "--rows", "table1"], "need --cvae"),
    (["plan", "--rows", "sweep", "--samples", "0"], "'--samples'"),
    (["plan", "--rows", "oracle", "--sigma", "1.5"], "'--sigma'"),
    (["bench", "planner", "--repeats", "0"], "'--repeats'"),
    (["bench", "planner", "--samples", "0"], "'--samples'"),
    (["bench", "planner", "--biaser", "{file}"], "'--biaser'"),
    (["bench", "planner", "--biaser-dir", "{file}"], "'--biaser-dir'"),
    (["bench", "preprocess", "--repeats", "0"], "'--repeats'"),
    (["bench", "preprocess", "/nonexistent/x.tfrecord"], "no such file or directory"),
    (["sim", "generate", "--size", "0"], "'--size'"),
    (["sim", "generate", "--split", "bogus"], "'--split'"),
    (["sim", "generate", "--cache-dir", "{file}"], "'--cache-dir'"),
    (["sim", "generate", "--pedestrian-speed-scale", "0"], "'--pedestrian-speed-scale'"),
    (["plot", "planner-cost", "{file}"], "cannot read JSON"),
    (["plot", "planner-cost", "/nonexistent/r.json"], "no such file"),
    (["plot", "planner-time", "{empty}"], "a folder, not a file"),
    (["plot", "ttc-map", "--lambda-t", "0"], "'--lambda-t'"),
    (["plot", "ttc-map", "--out", "{empty}"], "'--out'"),
    (["plot", "scene", "{empty}", "--index", "-1"], "'--index'"),
    (["inspect", "{empty}"], "no *.parquet shards"),
    (["inspect", "{file}"], "not a readable Parquet file"),
    (["inspect", "{empty}", "--index", "-2"], "'--index'"),
    (["preprocess", "{empty}", "--out", "{file}"], "'--out'"),
    (["preprocess", "{empty}", "--out", "{empty}/o", "--workers", "0"], "'--workers'"),
    (["preprocess", "{empty}", "--out", "{empty}/o"], "no input file found"),
    (["preprocess", "{empty}", "--out", "{empty}/o", "--shard", "1/x"], "--shard"),
    (["fixtures", "generate", "--out", "{file}"], "'--out'"),
    (["fixtures", "check", "--dir", "/nonexistent/fixtures"], "'--dir'"),
    # an existing regular file as an output folder
    (["train", "cvae", "--preset", "didactic-tiny", "--out", "{file}"], "'--out'"),
    (["train", "biaser", "--preset", "didactic-tiny", "--cvae", "{empty}", "--out", "{file}"],
     "'--out'"),
    (["eval", "--cvae", "{empty}", "--biaser", "{empty}", "--out", "{file}"], "'--out'"),
    (["didactic", "--out", "{file}"], "'--out'"),
    (["synth", "generate", "--scenes", "2", "--out", "{file}"], "'--out'"),
    (["synth", "stats", "{empty}", "--out", "{file}"], "'--out'"),
    (["synth", "benchmark", "synth-v1", "--out", "{file}"], "'--out'"),
    (["bench", "train", "--data", "{empty}", "--out", "{empty}"], "'--out'"),
    # devices, threads, repeats
    (["forecast", "--cvae", "{empty}", "--data", "{empty}", "--out", "{empty}/f.json",
      "--device", "bogus"], "'--device'"),
    (["bench", "train", "--data", "{empty}", "--device", "bogus"], "'--device'"),
    (["bench", "forecast", "--data", "{empty}", "--preset", "womd-tiny", "--threads", "0"],
     "'--threads'"),
    (["bench", "forecast", "--data", "{empty}", "--preset", "womd-tiny", "--repeats", "0"],
     "'--repeats'"),
    (["bench", "train", "--data", "{empty}", "--repeats", "0"], "'--repeats'"),
    (["bench", "viewer", "--shards", "{empty}", "--threads", "0"], "'--threads'"),
    # sizes: a documented maximum, checked before anything is allocated
    (["bench", "train", "--data", "{empty}", "--batch-size", "100000"], "at most 1024"),
    (["eval", "--cvae", "{empty}", "--biaser", "{empty}", "--out", "{empty}/e",
      "--reference-samples", "50000"], "at most 16384"),
    (["eval", "--cvae", "{empty}", "--biaser", "{empty}", "--out", "{empty}/e",
      "--reference-samples", "0"], "'--reference-samples'"),
    (["plot", "risk-vs-samples", "--cvae", "{empty}", "--biaser", "{empty}", "--out",
      "{empty}/r.png", "--reference-samples", "50000"], "at most 16384"),
    (["forecast", "--cvae", "{empty}", "--data", "{empty}", "--out", "{empty}/f.json",
      "--samples", "10000000"], "at most 65536"),
    (["synth", "generate", "--out", "{empty}/s", "--scenes", "2", "--resample", "100000"],
     "--resample: SynthConfig.resample must be at most 4096"),
    (["synth", "generate", "--out", "{empty}/s", "--scenes", "100000", "--resample", "4096"],
     "GiB in memory"),
    (["synth", "generate", "--out", "{empty}/s", "--scenes", "2", "--start",
      "9223372036854775807"], "--start: SynthConfig.start: scene indices are int64"),
    (["synth", "benchmark", "synth-v1", "--out", "{empty}/b", "--scale", "2"],
     "--scale: scale must be in (0, 1], got 2.0"),
    # figures are PNG files, their numbers beside them as .json
    (["plot", "forecast", "--cvae", "{empty}", "--biaser", "{empty}", "--data", "{empty}",
      "--out", "{empty}/fig.json"], "give a name ending in .png"),
    (["plot", "forecast", "--cvae", "{empty}", "--biaser", "{empty}", "--data", "{empty}",
      "--out", "{empty}/x.jpg"], "give a name ending in .png"),
    (["plot", "latent", "--cvae", "{empty}", "--biaser", "{empty}", "--out", "{empty}/x.json"],
     "give a name ending in .png"),
    # files that are not what the command reads
    (["bench", "preprocess", "{file}"], "a_file: record 0 at byte 0"),
    (["eval", "--preset", "didactic", "--cvae", "{empty}", "--biaser", "{empty}", "--out",
      "{empty}/e", "--seed", "3"], "--seed is not used by the 'didactic' family"),
]


@pytest.mark.parametrize(("args", "needle"), BAD_VALUES, ids=[" ".join(a) for a, _ in BAD_VALUES])
def test_bad_value_is_one_line_naming_the_option(
    args: list[str], needle: str, a_file: Path, empty_dir: Path
) -> None:
    args = [a.format(file=a_file, empty=empty_dir) for a in args]
    result = runner.invoke(app, args)
    _assert_clean_usage_error(result, needle)
    error_lines = [line for line in result.output.splitlines() if "rror" in line]
    assert len(error_lines) == 1, result.output
    assert a_file.read_text() == "not a folder"  # nothing written over it


def test_inspect_index_out_of_range_names_the_option(tmp_path: Path) -> None:
    from preprocess.womd.tfrecord import write_records
    from tests.preprocess.scene_builders import make_scenario, scenario_to_proto_bytes

    write_records(tmp_path / "in" / "a.tfrecord", [scenario_to_proto_bytes(make_scenario())])
    out = tmp_path / "out"
    assert runner.invoke(app, ["preprocess", str(tmp_path / "in"), "--out", str(out),
                               "--no-progress"]).exit_code == 0  # fmt: skip
    result = runner.invoke(app, ["inspect", str(out), "--index", "5"])
    _assert_clean_usage_error(result, "--index", "sample index 5 out of range (1 samples)")
