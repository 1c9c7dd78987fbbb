"""Where a trained WOMD biased encoder falls short of the CVaR it should match, and why.

    .venv/bin/python scripts/womd-biaser-diagnosis.py CVAE_DIR BIASER_DIR SHARDS [SIGMA] [SCENES]

Over the first SCENES (default 300) scenes, at risk level SIGMA (default 0.95), with 256
unbiased samples per scene as the reference. The "used" latent dimensions are those the CVAE's
posterior moves from the prior (mean |posterior mean - prior mean| above 0.3, as in
scripts/womd-calibration.py); the others barely change a forecast.

The "oracle" is a diagonal Gaussian fitted to the unbiased latents of the top (1 - SIGMA)
costs of each scene: how close the biaser's family of distributions can come. Printed:
- per used dimension: the biased and the oracle standard deviation as a fraction of the
  prior's, and their mean shifts from the prior's mean in prior standard deviations; the
  per-scene correlation of the two shifts and their mean distance;
- the same two figures averaged over the unused dimensions;
- mean costs (64 samples each) of: the biased encoder; the oracle; the biased encoder with its
  unused dimensions set back to the prior; the biased encoder with the oracle's used
  dimensions. The last two say whether the shortfall lies in the used or the unused
  dimensions.
Each cost as the mean over all scenes and over those with a reference above 0.3. docs/womd.md
reads its output.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import torch
from torch import Tensor

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models.latent.gaussian import sample_diag_gaussian  # noqa: E402
from models.risk import cvar  # noqa: E402
from models.womd.forecast_api import load_forecaster  # noqa: E402
from preprocess.data.loader import RoleAssignment, iter_batches, shard_paths  # noqa: E402
from preprocess.data.stream import IndexedBatch  # noqa: E402

REFERENCE_SAMPLES = 256
BIASED_SAMPLES = 64
USED_OFFSET = 0.3


def _swap(base_mu: Tensor, base_lv: Tensor, mu: Tensor, lv: Tensor,
          dims: Tensor) -> tuple[Tensor, Tensor]:
    """Return (base_mu, base_lv) with the dimensions `dims` taken from (mu, lv)."""
    out_mu, out_lv = base_mu.clone(), base_lv.clone()
    out_mu[:, dims], out_lv[:, dims] = mu[:, dims], lv[:, dims]
    return out_mu, out_lv


def main(cvae_dir: str, biaser_dir: str, shards: str, sigma: float = 0.95,
         max_scenes: int = 300) -> None:
    """Print the diagnosis (see the module docstring)."""
    torch.set_num_threads(1)
    f = load_forecaster(cvae_dir, biaser_dir, device="cpu")
    gen = torch.Generator().manual_seed(0)
    n_top = max(2, math.ceil((1.0 - sigma) * REFERENCE_SAMPLES))
    batches = []
    n = 0
    for batch in iter_batches(shard_paths(shards), batch_size=100, roles=RoleAssignment.STORED):
        batches.append(batch)
        n += len(batch)
        if n >= max_scenes:
            break
    rows: dict[str, list[Tensor]] = {}
    contexts = []  # kept for the second pass, which needs the used dimensions first

    def add(key: str, value: Tensor) -> None:
        rows.setdefault(key, []).append(value.double())

    for batch in batches:
        tb = batch.to(f.device)
        with torch.no_grad():
            ctx = f.encode(tb)
            contexts.append((tb, ctx))
            mu_p, lv_p = ctx.prior_mu, ctx.prior_logvar
            std_p = (0.5 * lv_p).exp()
            mu_q, _ = f.cvae.posterior(ctx.encoding, tb)  # type: ignore[attr-defined]
            z = sample_diag_gaussian(mu_p, lv_p, REFERENCE_SAMPLES, gen)

            costs = f.cost(tb, f.adapter.decode(ctx, z).float()).double()  # type: ignore[attr-defined]
            whole = IndexedBatch(tb, torch.arange(len(batch), device=f.device))
            mu_b, lv_b = f.adapter.biased(ctx, whole, torch.full((len(batch),), sigma))  # type: ignore[attr-defined]
            top = costs.argsort(-1, descending=True)[:, :n_top]
            z_top = torch.gather(z, 1, top[..., None].expand(-1, -1, z.shape[-1]))
            mu_o, lv_o = z_top.mean(1), 2.0 * z_top.std(1).clamp(min=1e-6).log()
        add("offset_q", (mu_q - mu_p).abs())
        add("ratio_b", (0.5 * lv_b).exp() / std_p)
        add("ratio_o", (0.5 * lv_o).exp() / std_p)
        add("shift_b", (mu_b - mu_p) / std_p)
        add("shift_o", (mu_o - mu_p) / std_p)
        add("reference", cvar(costs, sigma))
        for key, value in (("_mu_b", mu_b), ("_lv_b", lv_b), ("_mu_o", mu_o), ("_lv_o", lv_o),
                           ("_mu_p", mu_p), ("_lv_p", lv_p)):
            add(key, value)
    table = {k: torch.cat(v) for k, v in rows.items()}
    used = (table["offset_q"].mean(0) > USED_OFFSET).nonzero().flatten()
    unused = (table["offset_q"].mean(0) <= USED_OFFSET).nonzero().flatten()
    risky = table["reference"] > 0.3
    print(f"sigma {sigma}; {n} scenes, {int(risky.sum())} with a reference above 0.3; "
          f"used latent dimensions {used.tolist()} of {table['offset_q'].shape[1]}")
    for d in used.tolist():
        sb, so = table["shift_b"][:, d], table["shift_o"][:, d]
        corr = torch.corrcoef(torch.stack([sb, so]))[0, 1]
        print(f"dim {d}: std ratio biased {table['ratio_b'][:, d].mean():.2f}, oracle "
              f"{table['ratio_o'][:, d].mean():.2f}; shift biased {sb.mean():+.2f}, oracle "
              f"{so.mean():+.2f} (mean |difference| {(sb - so).abs().mean():.2f}, "
              f"correlation {corr:.2f})")
    if len(unused):
        print(f"unused dims: std ratio biased {table['ratio_b'][:, unused].mean():.2f}, oracle "
              f"{table['ratio_o'][:, unused].mean():.2f}; mean |shift| biased "
              f"{table['shift_b'][:, unused].abs().mean():.2f}, oracle "
              f"{table['shift_o'][:, unused].abs().mean():.2f}")
    costs_of: dict[str, list[Tensor]] = {k: [] for k in (
        "reference", "biased", "oracle", "biased, unused dims at the prior",
        "biased, used dims from the oracle")}
    start = 0
    for tb, ctx in contexts:
        sl = slice(start, start + len(tb.scenario_id))
        start += len(tb.scenario_id)
        mu_b, lv_b = table["_mu_b"][sl].float(), table["_lv_b"][sl].float()
        mu_o, lv_o = table["_mu_o"][sl].float(), table["_lv_o"][sl].float()
        mu_p, lv_p = table["_mu_p"][sl].float(), table["_lv_p"][sl].float()
        with torch.no_grad():
            cases = {"biased": (mu_b, lv_b), "oracle": (mu_o, lv_o),
                     "biased, unused dims at the prior": _swap(mu_p, lv_p, mu_b, lv_b, used),
                     "biased, used dims from the oracle": _swap(mu_b, lv_b, mu_o, lv_o, used)}
            for key, (mu, lv) in cases.items():
                zs = sample_diag_gaussian(mu, lv, BIASED_SAMPLES, gen)
                c = f.cost(tb, f.adapter.decode(ctx, zs).float()).double()  # type: ignore[attr-defined]
                costs_of[key].append(c.mean(-1))
        costs_of["reference"].append(table["reference"][sl])
    for key, values in costs_of.items():
        v = torch.cat(values)
        print(f"mean cost, {key}: all {v.mean():.3f}, reference > 0.3 {v[risky].mean():.3f}")


if __name__ == "__main__":
    if len(sys.argv) not in (4, 5, 6):
        sys.exit(__doc__)
    args = sys.argv[1:]
    main(args[0], args[1], args[2], *(float(a) for a in args[3:4]), *(int(a) for a in args[4:5]))
