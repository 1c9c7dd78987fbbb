"""The along/cross-track split of scripts/womd-error-decomposition.py on hand-made paths."""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[3] / "scripts" / "womd-error-decomposition.py"


@pytest.fixture(scope="module")
def script() -> dict[str, object]:
    return runpy.run_path(str(SCRIPT), run_name="womd_error_decomposition")


def test_straight_path_gives_offsets_exactly(script: dict[str, object]) -> None:
    coords = script["path_coordinates"]
    path = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    points = np.array([[5.0, 2.0], [15.0, -3.0], [-4.0, 1.0], [30.0, 0.5]])
    along, cross = coords(path, points)  # type: ignore[operator]
    np.testing.assert_allclose(along, [5.0, 15.0, -4.0, 30.0])
    np.testing.assert_allclose(cross, [2.0, -3.0, 1.0, 0.5])


def test_right_angle_path_and_standing_points(script: dict[str, object]) -> None:
    coords = script["path_coordinates"]
    # east 10 m, then north 10 m; repeated points (a stop) change nothing
    path = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    along, cross = coords(path, np.array([[9.0, 6.0], [11.0, 4.0]]))  # type: ignore[operator]
    np.testing.assert_allclose(along, [16.0, 14.0])
    np.testing.assert_allclose(cross, [1.0, -1.0])


def test_track_errors_split_speed_from_lateral(script: dict[str, object]) -> None:
    errors = script["track_errors"]
    t = np.arange(1, 81) * 0.1
    recorded = np.stack([10.0 * t, np.zeros_like(t)], -1)  # 10 m/s along x
    slow_left = np.stack([8.0 * t, np.full_like(t, 1.5)], -1)  # 8 m/s, 1.5 m to the left
    along, cross = errors(recorded, slow_left[None])  # type: ignore[operator]
    np.testing.assert_allclose(along[0], -2.0 * t, atol=1e-9)
    np.testing.assert_allclose(cross[0], 1.5, atol=1e-9)
