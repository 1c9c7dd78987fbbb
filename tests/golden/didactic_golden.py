"""Compute the pinned values of the didactic family (imported by the test and the script).

Two sets, both on CPU with one torch thread (reductions then run in one fixed order):

- ``networks``: the CVAE and both biased-encoder variants built from seeded weights, run
  on the committed tiny input (``didactic_input.json``): prior, decoded fixed latents,
  ELBO loss, biased Gaussians, and one Algorithm 1 step (loss and its parts) with a seeded
  K1 cache.
- ``table3_tiny``: the ``didactic-tiny`` preset end to end (its cached simulator splits,
  CVAE 4 epochs, biaser 3 epochs, Table 3): every Table 3 cell and the biaser's per-epoch
  training metrics.

See README.md in this folder for when and how to regenerate ``didactic_golden.json``.
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
from pathlib import Path
from typing import Any

import torch

HERE = Path(__file__).resolve().parent
INPUT_PATH = HERE / "didactic_input.json"
GOLDEN_PATH = HERE / "didactic_golden.json"
INPUT_SCENES = 6
INPUT_SEED = 424_242
WEIGHT_SEED = 0


def make_input() -> dict[str, list[Any]]:
    """The tiny input: simulator scenes, fixed latents and risk levels (written once)."""
    from sim.dataset import generate

    data = generate(INPUT_SCENES, seed=INPUT_SEED)
    g = torch.Generator().manual_seed(INPUT_SEED)
    return {
        "agent_past": data.agent_past.tolist(),
        "agent_future": data.agent_future.tolist(),
        "robot_past": data.robot_past.tolist(),
        "robot_future": data.robot_future.tolist(),
        "z": torch.randn(INPUT_SCENES, 3, 2, generator=g).tolist(),
        "sigma": torch.rand(INPUT_SCENES, generator=g).tolist(),
    }


def load_input() -> dict[str, torch.Tensor]:
    """Read the committed tiny input as float32 tensors."""
    raw = json.loads(INPUT_PATH.read_text())
    return {k: torch.tensor(v, dtype=torch.float32) for k, v in raw.items()}


def _floats(t: torch.Tensor) -> list[Any]:
    return t.detach().double().tolist()


def network_values() -> dict[str, Any]:
    """Outputs of the seeded didactic networks on the committed input."""
    from models.didactic.adapter import SceneBatch
    from models.didactic.biased_encoder import BiasedEncoder
    from models.didactic.config import BiaserTrainConfig, ModelConfig
    from models.didactic.cvae import DidacticCVAE
    from models.didactic.data import TensorData
    from models.didactic.presets import load_preset
    from models.didactic.train_biaser import BiaserTask

    torch.set_num_threads(1)
    x = load_input()
    config = ModelConfig()
    torch.manual_seed(WEIGHT_SEED)
    cvae = DidacticCVAE(config)
    free = BiasedEncoder(config, residual=False, sigma_gate=False)
    gated = BiasedEncoder(config, residual=True, sigma_gate=True)
    # the residual encoder starts at exactly the prior; perturb its zero last layer
    # (seeded) so that its output is worth pinning
    last = gated.encoder.mlp[-1]
    with torch.no_grad():
        gen = torch.Generator().manual_seed(WEIGHT_SEED + 1)
        last.weight.copy_(0.1 * torch.randn(last.weight.shape, generator=gen))
        last.bias.copy_(0.1 * torch.randn(last.bias.shape, generator=gen))
    out: dict[str, Any] = {}
    with torch.no_grad():
        context = cvae.encode_context(x["agent_past"])
        out["prior_mu"] = _floats(context.prior_mu)
        out["prior_logvar"] = _floats(context.prior_logvar)
        out["decoded"] = _floats(cvae.decode(context, x["z"]))
        mu_q, logvar_q = cvae.encode_posterior(context, x["agent_future"])
        out["posterior_mu"] = _floats(mu_q)
        out["posterior_logvar"] = _floats(logvar_q)
        for name, enc in (("free", free), ("gated", gated)):
            mu_b, logvar_b = enc(context, x["sigma"], x["robot_future"])
            out[f"biased_{name}_mu"] = _floats(mu_b)
            out[f"biased_{name}_logvar"] = _floats(logvar_b)
        loss, parts = cvae.elbo_loss(x["agent_past"], x["agent_future"], 0.3, 0.1,
                                     torch.Generator().manual_seed(5))
        out["elbo_loss"] = float(loss)
        out["elbo_recon_m2"] = float(parts["recon_m2"])
        out["elbo_kl"] = float(parts["kl"])
    # One Algorithm 1 step on the input through the didactic biaser task, both latent
    # samplers, at epoch 2 (the penalty schedule's second value): the task's seeded K1
    # cache, the step's loss and parts, and the validation risk errors.
    for sampling in ("rqmc", "iid"):
        preset = dataclasses.replace(
            load_preset("didactic-tiny"),
            biaser=BiaserTrainConfig(algorithm1=dataclasses.replace(
                BiaserTrainConfig().algorithm1, k1=32, k2=8, latent_sampling=sampling,
                val_sigmas=(0.0, 0.5, 0.95, 1.0))))
        data = TensorData(x["agent_past"], x["agent_future"], x["robot_past"],
                          x["robot_future"])
        torch.manual_seed(WEIGHT_SEED)
        task = BiaserTask(preset, cvae, data, data, progress=False)
        with torch.no_grad():
            last = task.biaser.encoder.mlp[-1]
            gen = torch.Generator().manual_seed(WEIGHT_SEED + 2)
            last.weight.copy_(0.1 * torch.randn(last.weight.shape, generator=gen))
            last.bias.copy_(0.1 * torch.randn(last.bias.shape, generator=gen))
        out[f"k1_sorted_costs_{sampling}"] = _floats(task.train_costs)
        loss, parts = task.train_step(SceneBatch.take(data, torch.arange(INPUT_SCENES)), 2,
                                      torch.Generator().manual_seed(11))
        loss.backward()
        grad = task.biaser.encoder.mlp[0].weight.grad
        assert grad is not None
        out[f"step_{sampling}"] = {"loss": float(loss.detach()), **parts,
                                   "grad_first_layer_sum": float(grad.double().sum()),
                                   "grad_first_layer_abs_sum": float(grad.double().abs().sum())}
        with torch.no_grad():
            out[f"validate_{sampling}"] = task.validate(1)
    return out


def table3_tiny_values() -> dict[str, Any]:
    """The ``didactic-tiny`` preset end to end: Table 3 cells and the training metrics."""
    from models.didactic.config import DataConfig
    from models.didactic.pipeline import run_pipeline
    from models.didactic.presets import load_preset

    with tempfile.TemporaryDirectory() as tmp:
        preset = load_preset("didactic-tiny")
        preset = dataclasses.replace(
            preset, data=dataclasses.replace(preset.data, cache_dir=str(Path(tmp) / "data")))
        assert isinstance(preset.data, DataConfig)
        rows, _ = run_pipeline(preset, Path(tmp) / "run", progress=False)
        metrics = {}
        for phase in ("cvae", "biaser"):
            lines = (Path(tmp) / "run" / phase / "metrics.jsonl").read_text().splitlines()
            metrics[phase] = [{k: v for k, v in json.loads(line).items()
                               if not k.endswith("_s")} for line in lines]
    return {"rows": [r.as_dict() for r in rows], "metrics": metrics}


def compute_all() -> dict[str, Any]:
    """Every pinned value (what ``didactic_golden.json`` holds)."""
    return {"torch": torch.__version__, "networks": network_values(),
            "table3_tiny": table3_tiny_values()}
