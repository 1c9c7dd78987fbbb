import numpy as np
import pytest
import torch

from models.womd.baselines import constant_velocity


def _past(vx: float, vy: float, x0: float = 1.0, y0: float = -2.0) -> np.ndarray:
    past = np.zeros((1, 11, 7), np.float32)
    past[0, -1, :5] = [x0, y0, 0.3, vx, vy]
    return past


@pytest.mark.parametrize("lib", ["numpy", "torch"])
def test_constant_velocity_known_answer(lib: str) -> None:
    past, valid = _past(2.0, -0.5), np.ones((1, 11), bool)
    if lib == "torch":
        out = constant_velocity(torch.from_numpy(past), torch.from_numpy(valid)).numpy()
    else:
        out = constant_velocity(past, valid)
    assert out.shape == (1, 80, 2)
    # After 8 s at (2, -0.5) m/s from (1, -2): (17, -6); after 0.1 s: (1.2, -2.05).
    np.testing.assert_allclose(out[0, -1], [17.0, -6.0], atol=1e-5)
    np.testing.assert_allclose(out[0, 0], [1.2, -2.05], atol=1e-6)


def test_constant_velocity_invalid_current_step_holds_still() -> None:
    valid = np.ones((1, 11), bool)
    valid[0, -1] = False
    out = constant_velocity(_past(5.0, 5.0), valid)
    np.testing.assert_allclose(out[0], np.tile([1.0, -2.0], (80, 1)))
