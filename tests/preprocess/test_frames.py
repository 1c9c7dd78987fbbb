"""`frames.wrap_angle`: the branch-free form gives numpy's `(a + pi) % (2 pi) - pi` bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from preprocess.build.frames import wrap_angle


def _reference(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_wrap_angle_is_bit_identical_to_the_modulo_form(dtype: type) -> None:
    rng = np.random.default_rng(0)
    edges = [0.0, -0.0, np.pi, -np.pi, 2 * np.pi, -2 * np.pi, 3 * np.pi, -3 * np.pi, 4 * np.pi,
             1e-300, -1e-300, 5e-324, 1e7, -1e7, np.inf, -np.inf, np.nan]  # fmt: skip
    heading = rng.uniform(-np.pi, np.pi, (2, 50_000)).astype(np.float32).astype(np.float64)
    near_pi = heading[0] - heading[1]  # heading - yaw, as the sample builder wraps
    values = np.concatenate(
        [rng.uniform(-8, 8, 100_000), rng.uniform(-1e4, 1e4, 10_000), near_pi, edges]
    )
    values = np.concatenate([values, np.nextafter(values, np.inf), np.nextafter(values, -np.inf)])
    with np.errstate(over="ignore"):  # the neighbours of +-inf are beyond float32
        values = values.astype(dtype)
    with np.errstate(invalid="ignore", over="ignore"):
        want, got = _reference(values), wrap_angle(values)
    assert got.dtype == want.dtype
    nan = np.isnan(want)
    assert (np.isnan(got) == nan).all()
    assert got[~nan].tobytes() == want[~nan].tobytes()
    # shapes and 0-d inputs
    grid = values[:600].reshape(20, 30)
    assert wrap_angle(grid).tobytes() == _reference(grid).tobytes()
    assert wrap_angle(np.asarray(dtype(4.0))) == _reference(np.asarray(dtype(4.0)))
