"""Rewrite the pinned didactic values: ``python tests/golden/regenerate.py [--input]``.

Run from the repository root with the project's venv, on CPU. ``--input`` also rewrites the
committed tiny input (``didactic_input.json``) from the simulator; without it the input is
kept. Read README.md in this folder first: regenerating hides a change of results, so do it
only when a change of the numbers is intended, and say so in the commit message.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from tests.golden.didactic_golden import GOLDEN_PATH, INPUT_PATH, compute_all, make_input  # noqa: E402


def main(argv: list[str]) -> None:
    """Write the golden file (and the input with ``--input``)."""
    if "--input" in argv or not INPUT_PATH.is_file():
        INPUT_PATH.write_text(json.dumps(make_input()) + "\n")
        print(f"wrote {INPUT_PATH}")
    values = compute_all()
    GOLDEN_PATH.write_text(json.dumps(values, indent=1) + "\n")
    print(f"wrote {GOLDEN_PATH}")


if __name__ == "__main__":
    main(sys.argv[1:])
