"""`scripts/closed-loop-paired.py` from the shell: a hand-computed pairing and bad files."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "closed-loop-paired.py"
HEADER = "row,index,family,collision,ttc_cost,progress\n"


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True)


def test_pairs_rows_of_two_files_by_episode(tmp_path: Path) -> None:
    a = tmp_path / "a.csv"
    b = tmp_path / "b.csv"
    # episodes 0-2 in A, 1-3 in B: only 1 and 2 pair; differences 0 - 1 and 1 - 1 -> mean -0.5
    a.write_text(HEADER + "A,0,merge,1,0.5,1\nA,1,merge,0,0.1,1\nA,2,merge,1,0.2,1\n")
    b.write_text(HEADER + "B,1,merge,1,0.3,1\nB,2,merge,1,0.2,1\nB,3,merge,0,0.0,1\n")
    res = _run(str(a), "A", str(b), "B")
    assert res.returncode == 0, res.stderr
    line = next(x for x in res.stdout.splitlines() if x.strip().startswith("collision:"))
    assert "-0.500" in line and "over 2" in line
    ttc = next(x for x in res.stdout.splitlines() if x.strip().startswith("ttc_cost:"))
    assert "-0.100" in ttc  # (0.1 - 0.3 + 0.2 - 0.2) / 2


def test_missing_or_foreign_file_is_one_line_exit_2(tmp_path: Path) -> None:
    foreign = tmp_path / "x.csv"
    foreign.write_text("x,y\n1,2\n")
    for path in (tmp_path / "missing.csv", foreign):
        res = _run(str(path), "A", str(path), "B")
        assert res.returncode == 2
        assert "Traceback" not in res.stderr
        assert str(path) in res.stderr
        assert len(res.stderr.strip().splitlines()) <= 2  # argparse's usage line + the error


def test_unknown_row_names_the_rows_there(tmp_path: Path) -> None:
    a = tmp_path / "a.csv"
    a.write_text(HEADER + "A,0,merge,1,0.5,1\n")
    res = _run(str(a), "Z", str(a), "A")
    assert res.returncode == 2 and "no row 'Z' (rows: A)" in res.stderr
