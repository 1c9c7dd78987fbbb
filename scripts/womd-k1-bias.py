"""How far below the many-sample CVaR the plug-in CVaR of K unbiased costs lies, per K.

    .venv/bin/python scripts/womd-k1-bias.py CVAE_DIR SHARDS [SCENES]

Draws 1 024 unbiased forecasts per scene for the first SCENES (default 300) scenes, cuts their
TTC costs into groups of K = 8 ... 256 and prints the mean plug-in CVaR at sigma 0.5, 0.8,
0.95 and 1 per K: the target a biaser trained with K1 = K is pulled toward (docs/womd.md,
the results' K1 paragraph).
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models.risk import cvar  # noqa: E402
from models.womd.forecast_api import load_forecaster  # noqa: E402
from preprocess.data.loader import RoleAssignment, iter_batches, shard_paths  # noqa: E402

DRAWS = 1024
GROUPS = (8, 16, 32, 64, 128, 256)
SIGMAS = (0.5, 0.8, 0.95, 1.0)


def main(cvae_dir: str, shards: str, max_scenes: int = 300) -> None:
    """Print the mean plug-in CVaR per group size (see the module docstring)."""
    torch.set_num_threads(1)
    f = load_forecaster(cvae_dir, None, device="cpu")
    gen = torch.Generator().manual_seed(0)
    sums: dict[int, list[torch.Tensor]] = {k: [] for k in GROUPS}
    n = 0
    for batch in iter_batches(shard_paths(shards), batch_size=100, roles=RoleAssignment.STORED):
        tb = batch.to(f.device)
        with torch.no_grad():
            ctx = f.encode(tb)
            costs = f.cost(tb, f.sample(ctx, tb, DRAWS, generator=gen).float()).double()
        for k in GROUPS:
            groups = costs.reshape(len(batch), DRAWS // k, k)
            per_sigma = [torch.stack([cvar(groups[:, j], s) for j in range(groups.shape[1])])
                         .mean(0) for s in SIGMAS]
            sums[k].append(torch.stack(per_sigma, -1))
        n += len(batch)
        if n >= max_scenes:
            break
    print(f"{n} scenes, {DRAWS} unbiased samples each; mean plug-in CVaR at sigma {SIGMAS}:")
    for k, parts in sums.items():
        print(f"K = {k:3d}: {torch.cat(parts).mean(0).numpy().round(3)}")


if __name__ == "__main__":
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2], *(int(a) for a in sys.argv[3:4]))
