"""How calibrated a trained WOMD CVAE is against `rap synth`'s re-simulated futures.

    .venv/bin/python scripts/womd-calibration.py CVAE_DIR SHARDS FUTURES.parquet [SCENES [TEMPS]]

Prints, over the first SCENES (default 500) validation scenes: the latent dimensions the
posterior uses (mean |posterior mean - prior mean| above 0.3), the simulator's own FDE(1),
and for prior temperatures 0, 0.3, 0.5, 0.7 and 1 (1 is the model as trained; TEMPS,
comma-separated, chooses others) FDE(1),
minFDE(16) and the error of the 256-sample CVaR of the TTC cost against the true CVaR of the
re-simulated futures at sigma 0, 0.5 and 0.95, and the energy distance of 16 samples to
the futures (whole trajectories); then the same error of the 4-sample CVaR. A mixture
latent's temperature scales every component's standard deviation (weights unchanged), and
its "dims used" line reads the mixture's mean. docs/womd.md reads its output.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models.latent.energy import energy_distance  # noqa: E402
from models.latent.gaussian import sample_diag_gaussian  # noqa: E402
from models.latent.mixture import GaussianMixture, draw_mixture, moments  # noqa: E402
from models.risk import cvar  # noqa: E402
from models.womd.forecast_api import load_forecaster  # noqa: E402
from models.womd.futures_truth import join_truth, read_futures  # noqa: E402
from preprocess.data.loader import (  # noqa: E402
    PREDICTED_ROW,
    RoleAssignment,
    iter_batches,
    shard_paths,
)

SIGMAS = (0.0, 0.5, 0.95)
TEMPERATURES = (0.0, 0.3, 0.5, 0.7, 1.0)


def main(cvae_dir: str, shards: str, futures_path: str, max_scenes: int = 500,
         temperatures: tuple[float, ...] = TEMPERATURES) -> None:
    """Print the calibration summary (see the module docstring)."""
    torch.set_num_threads(1)
    f = load_forecaster(cvae_dir, None, device="cpu")
    futures = read_futures(futures_path)
    gen = torch.Generator().manual_seed(0)
    acc: dict[float, dict[str, list[torch.Tensor]]] = {
        t: {"fde1": [], "minfde": [], "ref_err": [], "c4_err": [], "ed": []}
        for t in temperatures}
    offsets, truth_fde1 = [], []
    n = 0
    for batch in iter_batches(shard_paths(shards), batch_size=100, roles=RoleAssignment.STORED):
        tb = batch.to(f.device)
        join = join_truth(batch, futures)
        has_truth = torch.from_numpy(join.has_truth)
        true_xy = torch.from_numpy(join.futures_xy_m).float()
        with torch.no_grad():
            ctx = f.encode(tb)
            gt = tb.agent_states[:, PREDICTED_ROW, 11:, :2].float()
            mu_p, logvar_p = ctx.prior_mu, ctx.prior_logvar
            post = f.cvae.posterior(ctx.encoding, tb)  # type: ignore[attr-defined]
            mu_q = moments(post)[0] if isinstance(post, GaussianMixture) else post[0]
            offsets.append((mu_q - mu_p).abs())
            true_costs = f.cost(tb, true_xy).double()
            truth_fde1.append((true_xy[:, 0, -1] - gt[:, -1]).norm(dim=-1)[has_truth])
            true_risk = torch.stack([cvar(true_costs, s) for s in SIGMAS], -1)
            for t in temperatures:
                shift = 2 * np.log(max(t, 1e-6))
                mix = ctx.prior_mixture
                z = (draw_mixture(GaussianMixture(mix.logits, mix.mu, mix.logvar + shift), 256,
                                  gen) if mix is not None
                     else sample_diag_gaussian(mu_p, logvar_p + shift, 256, gen))
                xy = f.adapter.decode(ctx, z).float()  # type: ignore[attr-defined]
                dist = (xy[:, :, -1] - gt[:, None, -1]).norm(dim=-1)
                acc[t]["fde1"].append(dist[:, 0])
                acc[t]["minfde"].append(dist[:, :16].min(1).values)
                costs = f.cost(tb, xy).double()
                ref = torch.stack([cvar(costs, s) for s in SIGMAS], -1)
                acc[t]["ref_err"].append((ref - true_risk)[has_truth])
                four = torch.stack([cvar(costs[:, :4], s) for s in SIGMAS], -1)
                acc[t]["c4_err"].append((four - true_risk)[has_truth])
                acc[t]["ed"].append(energy_distance(xy[has_truth][:, :16],
                                                    true_xy[has_truth]).float())
        n += len(batch)
        if n >= max_scenes:
            break
    per_dim = torch.cat(offsets).mean(0)
    print(f"scenes {n}; latent dims used (mean |mu_q - mu_p| > 0.3): "
          f"{int((per_dim > 0.3).sum())} of {per_dim.numel()}: {per_dim.numpy().round(2)}")
    print(f"simulator FDE(1) {torch.cat(truth_fde1).mean():.2f} m")
    for t in temperatures:
        a = {k: torch.cat(v) for k, v in acc[t].items()}
        err = a["ref_err"]
        print(f"T={t}: FDE(1) {a['fde1'].mean():.2f} minFDE(16) {a['minfde'].mean():.2f}; "
              f"256-sample CVaR - true at sigma {SIGMAS}: {err.mean(0).numpy().round(3)} "
              f"(abs {err.abs().mean(0).numpy().round(3)}); energy distance(16) to the "
              f"futures {a['ed'].mean():.3f}")
    if 1.0 not in acc:
        return
    c4 = torch.cat(acc[1.0]["c4_err"])
    print(f"T=1 4-sample CVaR - true: {c4.mean(0).numpy().round(3)} "
          f"(abs {c4.abs().mean(0).numpy().round(3)})")


if __name__ == "__main__":
    if len(sys.argv) not in (4, 5, 6):
        sys.exit(__doc__)
    scenes = int(sys.argv[4]) if len(sys.argv) > 4 else 500
    temps = (tuple(float(t) for t in sys.argv[5].split(",")) if len(sys.argv) > 5
             else TEMPERATURES)
    main(sys.argv[1], sys.argv[2], sys.argv[3], scenes, temps)
