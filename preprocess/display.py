"""Fitting summary tables into narrow terminals (80 columns): names elided in the middle.

Shard names such as `training.tfrecord-00042-of-01000` differ at their end, so a name too long
for its column keeps its head and its tail and loses the middle, on one line, instead of
wrapping over several lines as rich's folding does.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, Final

ELLIPSIS: Final[str] = "…"
SHARD_SUFFIX: Final[str] = ".parquet"


def elide_middle(text: str, width: int) -> str:
    """Return `text`, or its head + "…" + tail in `width` characters when it is longer.

    The tail keeps two thirds: WOMD file names differ in their numbers at the end.
    """
    if width < 5 or len(text) <= width:
        return text if len(text) <= max(width, 1) else text[: max(width, 1)]
    tail = (2 * (width - 1)) // 3
    head = width - 1 - tail
    return f"{text[:head]}{ELLIPSIS}{text[-tail:]}"


def short_shard_name(name: str) -> str:
    """Shard name without the `.parquet` every shard has (the table title says it)."""
    return name[: -len(SHARD_SUFFIX)] if name.endswith(SHARD_SUFFIX) else name


def name_column_width(console_width: int, names: Iterable[str], other_widths: Iterable[int]) -> int:
    """Width left for a name column beside columns of the given content widths.

    Counts the layout of `compact_table`: three characters between two columns, no edges.
    """
    widths = list(other_widths)
    used = sum(w + 3 for w in widths)
    longest = max((len(n) for n in names), default=8)
    return max(12, min(longest, console_width - used))


def compact_table(title: str) -> Any:
    """Return a rich table without edges: a rule under the header, 3 characters between columns."""
    from rich import box
    from rich.table import Table

    return Table(title=title, box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False)
