"""Per-epoch metrics written as JSON lines and as a CSV table (both rewritten atomically)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from rapio.atomic import atomic_write_text

JSONL_NAME = "metrics.jsonl"
CSV_NAME = "metrics.csv"


class MetricsLog:
    """Rows of epoch metrics kept in memory and mirrored to ``metrics.jsonl``/``metrics.csv``."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = out_dir
        self.rows: list[dict[str, Any]] = []

    def load(self, up_to_epoch: int) -> None:
        """Reload rows of a resumed run, keeping epochs <= ``up_to_epoch`` only."""
        path = self.out_dir / JSONL_NAME
        self.rows = []
        if path.is_file():
            for line_no, line in enumerate(path.read_text().splitlines(), start=1):
                if not line.strip():
                    continue
                try:
                    row = json.loads(line)
                except json.JSONDecodeError as exc:
                    raise ValueError(f"{path}:{line_no}: invalid JSON line ({exc})") from exc
                if int(row["epoch"]) <= up_to_epoch:
                    self.rows.append(row)
        self._write()

    def append(self, row: dict[str, Any]) -> None:
        """Add one epoch's row and rewrite both files."""
        self.rows.append(row)
        self._write()

    def _write(self) -> None:
        lines = "".join(json.dumps(row) + "\n" for row in self.rows)
        atomic_write_text(self.out_dir / JSONL_NAME, lines)
        keys: list[str] = []
        for row in self.rows:
            keys += [k for k in row if k not in keys]
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=keys)
        writer.writeheader()
        for row in self.rows:
            writer.writerow(row)
        atomic_write_text(self.out_dir / CSV_NAME, buffer.getvalue())
