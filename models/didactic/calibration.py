"""A trained didactic CVAE judged against the exact posterior predictive, and a prior temperature.

For each validation scene the simulator's exact posterior predictive given the observed past
(`models.didactic.posterior`) is known, so a forecaster's calibration can be measured as a
distance between distributions, not only against one observed future:

- ``energy_score`` / ``energy_score_final``: the fair energy score of the forecast samples
  against the observed future (whole trajectory, RMS over steps / final position;
  `models.latent.energy`); the exact predictive's own score is the floor a forecaster can
  reach on average;
- ``energy_distance`` / ``energy_distance_final``: the unbiased energy distance between the
  forecast samples and draws of the exact predictive (0 on average for a perfect forecaster);
- ``fde1`` and ``min_fde16`` as in Table 3.

A prior temperature tau multiplies the standard deviation of the inferred prior (of every
component of a mixture; the weights stay) when sampling. ``sweep`` scores a grid of tau;
the tau with the lowest mean energy score on the scenes given is the fitted one (the energy
score is a proper scoring rule, so the fit rewards calibration, not sharpness).

`python -m models.didactic.calibration --cvae RUN/cvae --scenes 1000 --tau 0.8 1 1.2`
prints one JSON line per tau.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import torch
from torch import Tensor

from models.didactic.cvae import DidacticCVAE
from models.didactic.posterior import sample_posterior_predictive
from models.evaluation import compute_fde, compute_min_fde, mean_and_stderr
from models.latent.energy import energy_distance, energy_score
from models.latent.mixture import GaussianMixture, LatentDist, sample_latent
from sim.config import SimConfig


def tempered(dist: LatentDist, tau: float) -> LatentDist:
    """Return the latent with every Gaussian's standard deviation multiplied by tau (> 0)."""
    if not tau > 0:
        raise ValueError(f"prior temperature must be > 0, got {tau!r}")
    shift = 2.0 * math.log(tau)
    if isinstance(dist, GaussianMixture):
        return GaussianMixture(dist.logits, dist.mu, dist.logvar + shift)
    mu, logvar = dist
    return mu, logvar + shift


def sweep(
    cvae: DidacticCVAE,
    agent_past: Tensor,
    agent_future: Tensor,
    sim_config: SimConfig,
    taus: list[float],
    n_samples: int = 64,
    seed: int = 0,
    batch_size: int = 250,
) -> list[dict[str, object]]:
    """Score the CVAE's prior samples at each temperature (module docs).

    Args:
        cvae: trained CVAE (eval mode).
        agent_past: (N, P, 2) observed pasts.
        agent_future: (N, T, 2) observed futures.
        sim_config: the simulator's parameters the scenes were drawn with.
        taus: prior temperatures.
        n_samples: forecast draws per scene and predictive draws per scene.
        seed: seed of all draws (the same predictive draws serve every tau).
        batch_size: scenes per batch.

    Returns:
        One dict per tau: ``tau`` and metric -> {"mean", "stderr"}.
    """
    per_tau: dict[float, dict[str, list[Tensor]]] = {t: {} for t in taus}
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for i in range(0, agent_past.shape[0], batch_size):
            past, fut = agent_past[i:i + batch_size], agent_future[i:i + batch_size]
            truth = sample_posterior_predictive(past, sim_config, n_samples, gen)
            context = cvae.encode_context(past)
            for tau in taus:
                dist = tempered(context.prior, tau)
                samples = cvae.decode(context, sample_latent(dist, n_samples, gen))
                sixteen = cvae.decode(context, sample_latent(dist, 16, gen))
                values = {
                    "fde1": compute_fde(samples, fut),
                    "min_fde16": compute_min_fde(sixteen, fut),
                    "energy_score": energy_score(samples, fut),
                    "energy_score_final": energy_score(samples[..., -1:, :], fut[:, -1:]),
                    "energy_distance": energy_distance(samples, truth),
                    "energy_distance_final": energy_distance(samples[..., -1:, :],
                                                             truth[..., -1:, :]),
                }
                for name, value in values.items():
                    per_tau[tau].setdefault(name, []).append(value)
    rows: list[dict[str, object]] = []
    for tau in taus:
        row: dict[str, object] = {"tau": tau}
        for name, parts in per_tau[tau].items():
            stats = mean_and_stderr(torch.cat(parts).double())
            row[name] = {"mean": stats.mean, "stderr": stats.stderr}
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    """Print one JSON line per temperature for a ``rap train cvae`` folder."""
    from models.didactic.checkpoints import load_cvae
    from sim.dataset import Split, load_or_generate

    parser = argparse.ArgumentParser(prog="python -m models.didactic.calibration",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--cvae", required=True, help="a rap train cvae folder")
    parser.add_argument("--scenes", type=int, default=1000, help="first N validation scenes")
    parser.add_argument("--tau", type=float, nargs="+", default=[1.0])
    parser.add_argument("--samples", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cache-dir", default="runs/didactic/data")
    args = parser.parse_args(argv)
    if args.scenes <= 0 or args.samples < 2:
        print("--scenes must be > 0 and --samples >= 2", file=sys.stderr)
        return 2
    if any(not t > 0 for t in args.tau):
        print(f"--tau: every value must be > 0, got {args.tau}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    try:
        cvae, _, path = load_cvae(Path(args.cvae))
    except ValueError as exc:  # CheckpointError and config errors: one line naming the file
        print(f"--cvae: {exc}", file=sys.stderr)
        return 2
    cfg = SimConfig()
    val = load_or_generate(Split.VAL, cfg, cache_dir=Path(args.cache_dir))
    n = min(args.scenes, len(val))
    for row in sweep(cvae, val.agent_past[:n], val.agent_future[:n], cfg, args.tau,
                     n_samples=args.samples, seed=args.seed):
        print(json.dumps({"checkpoint": str(path), "scenes": n, **row}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
