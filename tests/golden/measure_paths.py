"""Measure how far the didactic golden values move between torch's CPU kernel paths.

``python tests/golden/measure_paths.py [CAPABILITY ...]`` recomputes both golden sets once
per ``ATEN_CPU_CAPABILITY`` (default: ``default`` and ``avx2``, plus the machine's best
path), each in its own process with one thread, and prints, for the committed golden file
and every pair of paths, the relative tolerance each set needs on top of its absolute
floor. The test's tolerances (``test_didactic_golden.py``) are a few times the largest
value this prints; README.md in this folder records the measurement.
"""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.golden.didactic_golden import GOLDEN_PATH  # noqa: E402

ABS_FLOOR = {"networks": 1e-6, "table3_tiny": 1e-3}

_CHILD = """
import json, sys, torch
sys.path.insert(0, sys.argv[2])
from tests.golden.didactic_golden import network_values, table3_tiny_values
torch.set_num_threads(1)
values = {"networks": network_values(), "table3_tiny": table3_tiny_values(),
          "capability": torch.backends.cpu.get_cpu_capability()}
with open(sys.argv[1], "w") as f:
    json.dump(values, f)
"""


def _leaves(x: Any, where: str = "") -> Iterator[tuple[str, Any]]:
    if isinstance(x, dict):
        for k in x:
            yield from _leaves(x[k], f"{where}.{k}")
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from _leaves(v, f"{where}[{i}]")
    else:
        yield where, x


def needed_rel_tol(a: Any, b: Any, abs_floor: float) -> tuple[float, str]:
    """The smallest relative tolerance (on top of ``abs_floor``) under which a equals b."""
    worst, where = 0.0, ""
    right = dict(_leaves(b))
    for key, x in _leaves(a):
        y = right[key]
        if isinstance(x, float):
            rel = max(0.0, abs(x - y) - abs_floor) / max(abs(x), abs(y), 1e-30)
            if rel > worst:
                worst, where = rel, key
        elif x != y:
            return float("inf"), key
    return worst, where


def _compute(capability: str | None) -> dict[str, Any]:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    if capability is not None:
        env["ATEN_CPU_CAPABILITY"] = capability
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "values.json"
        subprocess.run([sys.executable, "-c", _CHILD, str(out), str(ROOT)], env=env,
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return json.loads(out.read_text())


def main(argv: list[str]) -> None:
    """Print the tolerances each pair of kernel paths (and the golden file) needs."""
    runs: dict[str, dict[str, Any]] = {}
    for cap in argv or ["default", "avx2"]:
        runs[cap] = _compute(cap)
    best = _compute(None)
    if best["capability"].lower() not in runs:
        runs[best["capability"].lower()] = best
    golden = json.loads(GOLDEN_PATH.read_text())
    runs["golden file"] = golden
    print(f"golden file: torch {golden.get('torch', '?')}; paths here: {sorted(runs)}")
    for part, floor in ABS_FLOOR.items():
        for a, b in itertools.combinations(sorted(runs), 2):
            rel, where = needed_rel_tol(runs[a][part], runs[b][part], floor)
            print(f"{part:12s} {a:>12s} vs {b:<12s} needs rel {rel:.2e} (abs {floor:g})"
                  f"  worst at {where}")


if __name__ == "__main__":
    main(sys.argv[1:])
