"""Table 3 evaluates each RAP row at its own sigma (a known answer with the prior as biaser).

With an untrained residual biased encoder (zero offset: exactly the inferred prior) the
biased samples are unbiased ones, so the expected risk error of the row at sigma is
E[cost] - CVaR_sigma. Both are known from the reference samples Table 3 draws first with
its seed: the mean of a scene's reference costs estimates E[cost], their CVaR is the row's
reference. The rows' means must match within their own standard errors, and the
expectations at sigma 0 and 1 are far apart, so a row evaluated at another row's sigma fails.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

from models.didactic.adapter import sorted_unbiased_costs
from models.didactic.biased_encoder import BiasedEncoder
from models.didactic.config import DataConfig, EvalConfig
from models.didactic.data import TensorData
from models.didactic.presets import load_preset
from models.didactic.table3 import evaluate_table3
from models.didactic.train_cvae import CVAETask
from models.risk import cvar_from_sorted


@pytest.fixture(scope="module")
def trained():
    from sim.dataset import generate

    torch.manual_seed(0)
    train, val = generate(600, seed=41), generate(300, seed=42)
    pair = [TensorData(d.agent_past, d.agent_future, d.robot_past, d.robot_future)
            for d in (train, val)]
    base = load_preset("didactic-tiny")
    preset = dataclasses.replace(
        base, data=DataConfig(),
        cvae=dataclasses.replace(base.cvae, batch_size=100),
        eval=EvalConfig(sigmas=(0.0, 0.5, 0.95, 1.0), reference_samples=256, batch_size=100,
                        seed=77))
    task = CVAETask(preset, pair[0], pair[1])  # a few hundred ELBO steps: a CVAE with spread
    optimizer = task.make_optimizer()
    g = torch.Generator().manual_seed(0)
    for epoch in range(1, 4):
        for batch in task.batches(epoch, g):
            loss, _ = task.train_step(batch, epoch, g)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    cvae = task.cvae.eval().requires_grad_(False)
    return preset, cvae, pair[1]


def test_each_rap_row_uses_its_own_sigma(trained) -> None:
    preset, cvae, val = trained
    biaser = BiasedEncoder(preset.model, residual=True, sigma_gate=True).eval()
    rows = evaluate_table3(preset, cvae, biaser, val, progress=False)
    reference = sorted_unbiased_costs(cvae, val, 256, preset.cost,
                                      torch.Generator().manual_seed(77), progress=False)
    mean_cost = reference.mean(-1)
    expected = {}
    for sigma in preset.eval.sigmas:
        cvar = cvar_from_sorted(reference, torch.full((len(val),), sigma))
        expected[sigma] = float((mean_cost - cvar).mean())
    assert expected[1.0] - expected[0.0] < -0.1  # the test can tell the rows apart
    rap = {row.sigma: row for row in rows if row.model == "RAP"}
    assert sorted(rap) == list(preset.eval.sigmas)
    for sigma, row in rap.items():
        assert row.risk_error is not None
        print(f"sigma {sigma}: risk error {row.risk_error.mean:.4f} +- "
              f"{row.risk_error.stderr:.4f}, expected {expected[sigma]:.4f}")
        assert abs(row.risk_error.mean - expected[sigma]) < 4 * row.risk_error.stderr + 0.005
