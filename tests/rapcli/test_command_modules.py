"""Which module holds which command, and that the split kept `rap --help`'s order."""

from __future__ import annotations

import typer

from rapcli.main import app


def _commands() -> dict[str, object]:
    group = typer.main.get_command(app)
    ctx = group.make_context("rap", [], resilient_parsing=True)  # type: ignore[attr-defined]
    found: dict[str, object] = {}
    for name in group.list_commands(ctx):  # type: ignore[attr-defined]
        sub = group.get_command(ctx, name)  # type: ignore[attr-defined]
        if hasattr(sub, "list_commands"):
            for leaf in sub.list_commands(ctx):
                found[f"{name} {leaf}"] = sub.get_command(ctx, leaf)
        else:
            found[name] = sub
    return found


def test_family_verbs_and_sim_generate_live_in_their_own_modules() -> None:
    commands = _commands()
    modules = {name: commands[name].callback.__module__  # type: ignore[attr-defined]
               for name in ("train cvae", "train biaser", "eval", "sim generate", "didactic",
                            "plan")}  # fmt: skip
    assert modules == {
        "train cvae": "rapcli.family_cmds", "train biaser": "rapcli.family_cmds",
        "eval": "rapcli.family_cmds", "sim generate": "rapcli.sim_cmds",
        "didactic": "rapcli.didactic_cmds", "plan": "rapcli.planning_cmds",
    }  # fmt: skip


def test_help_lists_eval_then_didactic_then_plan_first() -> None:
    top = [name for name in _commands() if " " not in name]
    assert top[:4] == ["eval", "didactic", "plan", "plan-closed-loop"]
