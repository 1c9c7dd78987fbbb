"""rapio.progress: the one progress bar of the package's loops (rich)."""

from __future__ import annotations

import io

import pytest
from rich.console import Console

import rapio.progress as progress_module
from rapio.progress import progress_bar


def test_disabled_bar_yields_the_items_and_draws_nothing(
        capsys: pytest.CaptureFixture[str]) -> None:
    bar = progress_bar(iter(range(5)), "work", total=5, enabled=False)
    seen = []
    for item in bar:
        bar.note(f"at {item}")  # a no-op without a bar
        seen.append(item)
    assert seen == [0, 1, 2, 3, 4]
    assert capsys.readouterr() == ("", "")


def test_enabled_bar_counts_every_item_and_shows_the_note(
        monkeypatch: pytest.MonkeyPatch) -> None:
    screen = io.StringIO()
    monkeypatch.setattr(progress_module, "_console",
                        lambda: Console(file=screen, force_terminal=False, width=100))
    bar = progress_bar(["a", "b", "c"], "epoch 1/2", total=3, transient=False)
    seen = []
    for item in bar:
        seen.append(item)
        bar.note(f"loss {len(seen)}")
    assert seen == ["a", "b", "c"]
    text = screen.getvalue()
    assert "epoch 1/2" in text and "3/3" in text and "loss 3" in text


def test_leaving_the_loop_early_closes_the_bar(monkeypatch: pytest.MonkeyPatch) -> None:
    screen = io.StringIO()
    monkeypatch.setattr(progress_module, "_console",
                        lambda: Console(file=screen, force_terminal=False, width=100))
    bar = progress_bar(range(10), "scan", total=10, transient=False)
    it = iter(bar)
    assert [next(it), next(it)] == [0, 1]
    it.close()  # a `break` does the same when the generator is dropped
    assert bar._bar is None  # the rich Progress was stopped
    assert "1/10" in screen.getvalue()  # item 1 was handed out, not finished
