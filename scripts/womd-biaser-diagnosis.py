"""Where a trained WOMD biased encoder falls short of the CVaR it should match, and why.

    .venv/bin/python scripts/womd-biaser-diagnosis.py CVAE_DIR BIASER_DIR SHARDS [SIGMA] [SCENES]

Over the first SCENES (default 300) scenes, at risk level SIGMA (default 0.95), with 256
unbiased samples as the reference: the biased latent's standard deviation as a fraction of
the prior's, its mean shift in prior standard deviations, the share of biased samples whose
cost reaches the unbiased samples' SIGMA quantile, the reference CVaR, the biased mean cost
(64 samples), and what a diagonal Gaussian fitted to the unbiased latents of the top
(1 - SIGMA) costs reaches (the "oracle": how close the biaser's family of distributions can
come). Each as the mean over all scenes and over those with a reference above 0.3.
docs/womd.md reads its output.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models.latent.gaussian import sample_diag_gaussian  # noqa: E402
from models.risk import cvar  # noqa: E402
from models.womd.forecast_api import load_forecaster  # noqa: E402
from models.womd.predictor import _indexed  # noqa: E402
from preprocess.data.loader import RoleAssignment, iter_batches, shard_paths  # noqa: E402

REFERENCE_SAMPLES = 256
BIASED_SAMPLES = 64


def main(cvae_dir: str, biaser_dir: str, shards: str, sigma: float = 0.95,
         max_scenes: int = 300) -> None:
    """Print the diagnosis (see the module docstring)."""
    torch.set_num_threads(1)
    f = load_forecaster(cvae_dir, biaser_dir, device="cpu")
    gen = torch.Generator().manual_seed(0)
    n_top = max(1, math.ceil((1.0 - sigma) * REFERENCE_SAMPLES))
    rows: dict[str, list[torch.Tensor]] = {k: [] for k in (
        "std_ratio", "shift_in_prior_std", "share_in_top", "reference", "biased_mean_cost",
        "oracle_mean_cost")}
    n = 0
    for batch in iter_batches(shard_paths(shards), batch_size=100, roles=RoleAssignment.STORED):
        tb = batch.to(f.device)
        with torch.no_grad():
            ctx = f.encode(tb)
            mu_p, logvar_p = ctx.prior_mu, ctx.prior_logvar
            std_p = (0.5 * logvar_p).exp()
            z = sample_diag_gaussian(mu_p, logvar_p, REFERENCE_SAMPLES, gen)
            costs = f.cost(tb, f.adapter.decode(ctx, z).float()).double()  # type: ignore[attr-defined]
            sig = torch.full((len(batch),), sigma)
            mu_b, logvar_b = f.adapter.biased(ctx, _indexed(tb), sig)  # type: ignore[attr-defined]
            z_b = sample_diag_gaussian(mu_b, logvar_b, BIASED_SAMPLES, gen)
            biased = f.cost(tb, f.adapter.decode(ctx, z_b).float()).double()  # type: ignore[attr-defined]
            top = costs.argsort(-1, descending=True)[:, :n_top]
            z_top = torch.gather(z, 1, top[..., None].expand(-1, -1, z.shape[-1]))
            spread = z_top.std(1, keepdim=True) if n_top > 1 else torch.zeros_like(z_top)
            z_o = z_top.mean(1, keepdim=True) + spread * torch.randn(
                z.shape[0], BIASED_SAMPLES, z.shape[-1], generator=gen)
            oracle = f.cost(tb, f.adapter.decode(ctx, z_o).float()).double()  # type: ignore[attr-defined]
        quantile = costs.quantile(sigma, dim=-1, keepdim=True)
        rows["std_ratio"].append(((0.5 * logvar_b).exp() / std_p).mean(-1))
        rows["shift_in_prior_std"].append(((mu_b - mu_p) / std_p).norm(dim=-1))
        rows["share_in_top"].append((biased >= quantile).double().mean(-1))
        rows["reference"].append(cvar(costs, sigma))
        rows["biased_mean_cost"].append(biased.mean(-1))
        rows["oracle_mean_cost"].append(oracle.mean(-1))
        n += len(batch)
        if n >= max_scenes:
            break
    table = {k: torch.cat(v).double() for k, v in rows.items()}
    risky = table["reference"] > 0.3
    print(f"sigma {sigma}; {n} scenes, {int(risky.sum())} with a reference above 0.3")
    for key, values in table.items():
        print(f"{key}: all {values.mean():.3f}, reference > 0.3 {values[risky].mean():.3f}")


if __name__ == "__main__":
    if len(sys.argv) not in (4, 5, 6):
        sys.exit(__doc__)
    args = sys.argv[1:]
    main(args[0], args[1], args[2], *(float(a) for a in args[3:4]), *(int(a) for a in args[4:5]))
