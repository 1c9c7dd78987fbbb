"""Progress bars of loops over batches (rich, the library of every bar and table of the CLI).

`progress_bar` wraps an iterable: with ``enabled`` False it yields the items and draws
nothing; otherwise a rich bar on stderr counts them (of ``total`` when known) and shows an
optional note (e.g. the last loss). Drawing runs in rich's own refresh thread, a few times a
second, so a fast loop pays almost nothing per item.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any, Generic, TypeVar

_T = TypeVar("_T")

REFRESH_PER_SECOND = 2.0


class ProgressBar(Generic[_T]):
    """Iterate ``iterable`` behind a progress bar (see the module docstring).

    Args:
        iterable: the items.
        description: text before the bar, e.g. ``epoch 3/10``.
        total: number of items, None when unknown (the bar then only counts).
        enabled: False: no bar at all.
        transient: remove the bar when the loop ends (True) or leave it on screen.
    """

    def __init__(self, iterable: Iterable[_T], description: str, total: int | None = None,
                 enabled: bool = True, transient: bool = True) -> None:
        self.iterable = iterable
        self.description = description
        self.total = total
        self.enabled = enabled
        self.transient = transient
        self._bar: Any = None
        self._task: Any = None

    def note(self, text: str) -> None:
        """Show ``text`` after the bar (the next refresh draws it); a no-op when disabled."""
        if self._bar is not None:
            self._bar.update(self._task, note=text)

    def __iter__(self) -> Iterator[_T]:
        if not self.enabled:
            yield from self.iterable
            return
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                      TimeElapsedColumn(), TextColumn("{task.fields[note]}"),
                      console=_console(), transient=self.transient,
                      refresh_per_second=REFRESH_PER_SECOND) as bar:
            self._bar = bar
            self._task = bar.add_task(self.description, total=self.total, note="")
            try:
                for item in self.iterable:
                    yield item
                    bar.advance(self._task)
            finally:
                self._bar = None


def _console() -> Any:
    from rich.console import Console

    return Console(stderr=True)


def progress_bar(iterable: Iterable[_T], description: str, total: int | None = None,
                 enabled: bool = True, transient: bool = True) -> ProgressBar[_T]:
    """Return a :class:`ProgressBar` over ``iterable`` (the arguments are the same)."""
    return ProgressBar(iterable, description, total, enabled, transient)
