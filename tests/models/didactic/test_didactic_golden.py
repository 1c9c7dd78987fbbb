"""Golden values of the didactic family: the refactors of models/ must not move them.

The pinned numbers live in ``tests/golden/didactic_golden.json``; ``tests/golden/README.md``
says how they were produced and when to regenerate them.
"""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
import torch

from tests.golden.didactic_golden import GOLDEN_PATH, network_values, table3_tiny_values

# float32 kernels differ between torch's CPU paths (ATEN_CPU_CAPABILITY default, avx2,
# avx512): the tolerances are a few times the largest difference that
# tests/golden/measure_paths.py found between those paths (README.md in tests/golden/).
# The networks are one forward/backward pass: differences in the last bits only. The tiny
# preset trains for 7 epochs, which amplifies them to about 2% on the Table 3 cells.
NETWORKS_TOL = (2e-5, 1e-6)  # (relative, absolute)
TABLE3_TINY_TOL = (6e-2, 1e-3)


def _compare(expected: Any, found: Any, tol: tuple[float, float], where: str = "") -> None:
    """Assert equal structure, and numbers within ``tol`` = (relative, absolute)."""
    if isinstance(expected, dict):
        assert isinstance(found, dict) and sorted(found) == sorted(expected), where
        for key in expected:
            _compare(expected[key], found[key], tol, f"{where}.{key}")
    elif isinstance(expected, list):
        assert isinstance(found, list) and len(found) == len(expected), where
        for i, (e, f) in enumerate(zip(expected, found, strict=True)):
            _compare(e, f, tol, f"{where}[{i}]")
    elif isinstance(expected, float) and isinstance(found, (int, float)):
        assert math.isclose(found, expected, rel_tol=tol[0], abs_tol=tol[1]), (
            f"{where}: golden {expected!r}, now {found!r}")
    else:
        assert found == expected, f"{where}: golden {expected!r}, now {found!r}"


@pytest.fixture(scope="module")
def golden() -> dict[str, Any]:
    return json.loads(GOLDEN_PATH.read_text())


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_networks_match_the_golden_values(golden: dict[str, Any]) -> None:
    _compare(golden["networks"], json.loads(json.dumps(network_values())), NETWORKS_TOL,
             "networks")


@pytest.mark.slow
def test_tiny_preset_table3_and_training_match_the_golden_values(
        golden: dict[str, Any]) -> None:
    """The didactic-tiny preset end to end (about 10 s): every Table 3 cell, every epoch."""
    found = json.loads(json.dumps(table3_tiny_values()))
    _compare(golden["table3_tiny"], found, TABLE3_TINY_TOL, "table3_tiny")
