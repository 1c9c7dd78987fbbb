"""How noisy Algorithm 1's risk error is, and the over-estimate rho makes of that noise.

In training, each step compares r_hat (the mean cost of K2 biased samples) with r (the CVaR
of the scene's K1 cached unbiased samples) through the asymmetric rho. Both are estimates:
with large sample counts they would be r_hat* and r*, and the training error r_hat - r is
the systematic part r_hat* - r* plus zero-mean noise. Minimising E[rho(d + noise)] does not
give d = 0 (:func:`models.objectives.risk_loss_bias`). For a trained CVAE and biased encoder
this module measures, per risk level sigma, on the first N scenes of a split:

- ``target_std``: the standard deviation of r at the training K1 (two independent draws of
  the K1 samples, with the training's latent sampling);
- ``estimate_std``: the same for r_hat at the training K2;
- ``noise_std``: their quadrature sum, the noise rho sees per scene;
- ``target_bias``: the mean of r - r* (the finite-K1 CVaR estimate is biased low at high
  sigma: the biaser learns that lower target);
- ``error_mean``: the systematic part, mean of r_hat* - r* (``--reference-samples`` draws
  each), what Table 3's risk error column measures at 4 samples on the validation split;
- ``error_spread``: its standard deviation over scenes (what the network does not fit);
- ``predicted_bias``: d* for Gaussian noise of ``noise_std`` (closed form, ``asymmetry``
  and ``rho_form`` of the biaser's config);
- ``predicted_bias_empirical``: d* for the measured noise draws (r_hat - r_hat*) - (r - r*)
  of the scenes pooled, a Monte-Carlo check without the Gaussian assumption.

`python -m models.didactic.risk_noise --cvae RUN/cvae --biaser RUN/biaser --scenes 1000`
prints one JSON line per sigma.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from models.algorithm1 import Algorithm1Config, biased_costs
from models.cost import TTCCostConfig
from models.didactic.adapter import DidacticAdapter, chunks, sorted_unbiased_costs
from models.didactic.biased_encoder import BiasedEncoder
from models.didactic.cvae import DidacticCVAE
from models.didactic.data import TensorData, TrajectoryData
from models.latent.gaussian import LatentSampling
from models.objectives import asymmetric_risk_loss, risk_loss_bias
from models.risk import cvar_from_sorted


def empirical_bias(noise: Tensor, asymmetry: float, config: Algorithm1Config) -> float:
    """argmin_d mean rho(d + noise) over a grid of 1/20 of the noise's standard deviation."""
    std = float(noise.std())
    if std == 0:
        return 0.0
    grid = torch.linspace(-std, 8 * std, 181, dtype=torch.float64)
    values = asymmetric_risk_loss(grid[:, None] + noise.double()[None, :], asymmetry,
                                  config.rho_form).mean(-1)
    return float(grid[int(values.argmin())])


def _biased_sorted(adapter: DidacticAdapter, data: TrajectoryData, sigma: float,
                   n_samples: int, generator: torch.Generator, sampling: LatentSampling,
                   batch: int) -> Tensor:
    parts = []
    for scenes in chunks(data, batch):
        ctx = adapter.encode_context(scenes)
        s = torch.full((adapter.batch_size(scenes),), float(sigma))
        costs, _ = biased_costs(adapter, scenes, ctx, s, n_samples, generator, sampling)
        parts.append(costs)
    return torch.cat(parts)


@torch.no_grad()
def measure(cvae: DidacticCVAE, biaser: BiasedEncoder, data: TrajectoryData,
            cost: TTCCostConfig, config: Algorithm1Config, sigmas: list[float],
            reference_samples: int = 4096, seed: int = 0) -> list[dict[str, Any]]:
    """One row per sigma (module docs) over the scenes of ``data``.

    Args:
        cvae: frozen CVAE.
        biaser: trained biased encoder.
        data: scenes.
        cost: TTC cost parameters.
        config: the biaser's Algorithm 1 settings (K1, K2, latent sampling, rho).
        sigmas: risk levels.
        reference_samples: samples of r* and r_hat* per scene.
        seed: seeds every draw.
    """
    gen = torch.Generator().manual_seed(seed)
    sampling = config.latent_sampling
    adapter = DidacticAdapter(cvae, biaser, cost)

    def unbiased(k: int) -> Tensor:
        return sorted_unbiased_costs(cvae, data, k, cost, gen, progress=False,
                                     sampling=sampling)

    k1_a, k1_b, ref = unbiased(config.k1), unbiased(config.k1), unbiased(reference_samples)
    batch = max(1, 8192 // max(config.k2, 64))
    ref_batch = max(1, 8192 // reference_samples)
    rows: list[dict[str, Any]] = []
    for sigma in sigmas:
        s = torch.full((len(data),), float(sigma))
        r_a, r_b, r_ref = (cvar_from_sorted(c, s) for c in (k1_a, k1_b, ref))
        est_a = _biased_sorted(adapter, data, sigma, config.k2, gen, sampling, batch).mean(-1)
        est_b = _biased_sorted(adapter, data, sigma, config.k2, gen, sampling, batch).mean(-1)
        est_ref = _biased_sorted(adapter, data, sigma, reference_samples, gen, sampling,
                                 ref_batch).mean(-1)
        target_std = float((r_a - r_b).std() / math.sqrt(2.0))
        estimate_std = float((est_a - est_b).std() / math.sqrt(2.0))
        noise_std = math.hypot(target_std, estimate_std)
        systematic = est_ref - r_ref
        noise = torch.cat([(est_a - est_ref) - (r_a - r_ref), (est_b - est_ref) - (r_b - r_ref)])
        rows.append({
            "sigma": float(sigma), "scenes": len(data), "k1": config.k1, "k2": config.k2,
            "target_std": target_std, "estimate_std": estimate_std, "noise_std": noise_std,
            "target_bias": float((0.5 * (r_a + r_b) - r_ref).mean()),
            "error_mean": float(systematic.mean()),
            "error_mean_stderr": float(systematic.std() / math.sqrt(len(data))),
            "error_spread": float(systematic.std()),
            "error_quantiles": {f"{q:g}": float(systematic.quantile(q))
                                for q in (0.05, 0.25, 0.5, 0.75, 0.95)},
            "risky_scenes": float((r_ref > 0).double().mean()),
            "predicted_bias": risk_loss_bias(noise_std, config.asymmetry, config.rho_form),
            "predicted_bias_empirical": empirical_bias(noise, config.asymmetry, config),
            "predicted_bias_with_spread": risk_loss_bias(
                math.hypot(noise_std, float(systematic.std())), config.asymmetry,
                config.rho_form),
        })
    return rows


def main(argv: list[str] | None = None) -> int:
    """Print one JSON line per sigma for a CVAE and biaser pair."""
    from models.didactic.checkpoints import load_biaser, load_cvae, preset_of
    from models.didactic.data import head, load_splits
    from models.training.checkpoint import CheckpointError

    parser = argparse.ArgumentParser(prog="python -m models.didactic.risk_noise",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--cvae", required=True, help="a rap train cvae folder")
    parser.add_argument("--biaser", required=True, help="a rap train biaser folder")
    parser.add_argument("--which", default="best.pt", choices=["best.pt", "last.pt"])
    parser.add_argument("--split", default="train", choices=["train", "val"],
                        help="train: the biaser's own training scenes (default)")
    parser.add_argument("--scenes", type=int, default=1000, help="first N scenes of the split")
    parser.add_argument("--sigma", type=float, nargs="+", default=[0.3, 0.5, 0.8, 0.95])
    parser.add_argument("--reference-samples", type=int, default=4096)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--data-seed", type=int, default=None,
                        help="simulate --scenes fresh scenes with this seed instead of a split "
                             "(scenes no training, selection or Table 3 run has seen)")
    parser.add_argument("--cache-dir", default=None,
                        help="data cache (default: the biaser config's data.cache_dir)")
    args = parser.parse_args(argv)
    if args.scenes <= 0 or args.reference_samples < 2:
        print("--scenes must be > 0 and --reference-samples >= 2", file=sys.stderr)
        return 2
    if any(not 0.0 <= s < 1.0 for s in args.sigma):
        print(f"--sigma: every value must lie in [0, 1), got {args.sigma}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    try:
        cvae, _, _ = load_cvae(Path(args.cvae))
        biaser, config, path = load_biaser(Path(args.biaser), which=args.which)
    except (CheckpointError, ValueError) as exc:
        print(f"--cvae/--biaser: {exc}", file=sys.stderr)
        return 2
    preset = preset_of(config, path)
    if args.cache_dir is not None:
        from dataclasses import replace
        preset = replace(preset, data=replace(preset.data, cache_dir=args.cache_dir))
    if args.data_seed is not None:
        from sim.dataset import generate

        d = generate(args.scenes, seed=args.data_seed)
        data: TrajectoryData = TensorData(d.agent_past, d.agent_future, d.robot_past,
                                          d.robot_future)
        split = f"seed {args.data_seed}"
    else:
        train, val = load_splits(preset.data)
        data = head(train if args.split == "train" else val, args.scenes)
        split = args.split
    for row in measure(cvae, biaser, data, preset.cost, preset.biaser.algorithm1, args.sigma,
                       args.reference_samples, args.seed):
        print(json.dumps({"checkpoint": str(path), "split": split, **row}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
