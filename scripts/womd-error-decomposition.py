"""Where a trained WOMD CVAE's forecasts miss: along and across the true path, per family.

    .venv/bin/python scripts/womd-error-decomposition.py CVAE_DIR SHARDS FUTURES.parquet [SCENES]

Over the first SCENES (default 500) validation scenes with re-simulated futures, four
forecast sources are compared with the recorded future, each split into an along-track part
(arc length of the forecast's projection on the recorded path minus the recorded arc length
at the same step: negative is behind, i.e. too slow) and a cross-track part (signed lateral
distance from that path, left positive):

- ``mean``: the decoder at the inferred prior's mean (T = 0; a mixture: its heaviest
  component's mean);
- ``sample``: one prior sample (T = 1), the FDE(1) forecast;
- ``sim``: one re-simulated future (the simulator's own FDE(1));
- ``sim-mean``: the mean of the re-simulated futures, the best single point in squared
  error, so the floor of ``mean``.

Printed per family and over all scenes, at 1, 3, 5 and 8 s: the mean displacement, the mean
along-track error (the speed bias), its root mean square, the mean |cross-track| error. Then,
as distributions (16 prior samples against the re-simulated futures): the along and cross
spread of each (standard deviation over draws, averaged over scenes) and the gap of their
means; the final points' distance to the nearest lane point (vehicles; the recorded future's
own as the floor); the mean speed over the 8 s against the recorded one. docs/womd.md reads
its output.
"""

from __future__ import annotations

import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models.latent.gaussian import sample_diag_gaussian  # noqa: E402
from models.latent.mixture import draw_mixture, latent_input  # noqa: E402
from models.womd.forecast_api import load_forecaster  # noqa: E402
from models.womd.futures_truth import join_truth, read_futures  # noqa: E402
from preprocess.data.loader import (  # noqa: E402
    PREDICTED_ROW,
    RoleAssignment,
    iter_batches,
    shard_paths,
)

HORIZONS_S = (1.0, 3.0, 5.0, 8.0)
LANE_TYPES = (1, 2, 3)
"""MapType codes of lane centres (freeway, surface street, bike lane)."""
SAMPLES = 16


def path_coordinates(path: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arc length along a path and signed lateral offset of points (left positive).

    The path is extended straight beyond both ends by 1 km (its first and last directions),
    so points behind its start or past its end still project on it.

    Args:
        path: (N, 2) path points, N >= 2 (consecutive equal points are allowed).
        points: (..., 2) points.

    Returns:
        (...) arc length of each point's projection, measured from ``path[0]`` (negative
        behind it), and (...) signed distance from the path.
    """
    seg = np.diff(path, axis=0)
    length = np.linalg.norm(seg, axis=-1)
    keep = length > 1e-6
    if not keep.any():  # a standing path: along the x axis of the frame
        seg, length = np.array([[1.0, 0.0]]), np.array([1.0])
        start = path[:1]
    else:
        seg, length, start = seg[keep], length[keep], path[:-1][keep]
    unit = seg / length[:, None]
    ext = 1000.0
    start = np.concatenate([start[:1] - ext * unit[:1], start, start[-1:] + seg[-1:]])
    unit = np.concatenate([unit[:1], unit, unit[-1:]])
    length = np.concatenate([[ext], length, [ext]])
    cum = np.concatenate([[-ext], np.cumsum(length[:-1]) - ext])
    flat = points.reshape(-1, 1, 2) - start[None]
    t = np.clip((flat * unit[None]).sum(-1), 0.0, length[None])
    foot = start[None] + t[..., None] * unit[None]
    dist = np.linalg.norm(points.reshape(-1, 1, 2) - foot, axis=-1)
    best = dist.argmin(-1)
    rows = np.arange(len(best))
    rel = flat[rows, best]
    side = np.sign(unit[best, 0] * rel[:, 1] - unit[best, 1] * rel[:, 0])
    along = cum[best] + t[rows, best]
    return along.reshape(points.shape[:-1]), (side * dist[rows, best]).reshape(points.shape[:-1])


def track_errors(recorded: np.ndarray, forecast: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Along- and cross-track errors of forecasts against the recorded future.

    Args:
        recorded: (T, 2) recorded future; the path starts at the frame origin (the agent's
            current position).
        forecast: (..., T, 2) forecasts of the same steps.

    Returns:
        (..., T) along-track error (forecast's arc length minus the recorded one at the same
        step) and (..., T) signed cross-track offset.
    """
    path = np.concatenate([np.zeros((1, 2)), recorded])
    ref_along, _ = path_coordinates(path, recorded)
    along, cross = path_coordinates(path, forecast)
    return along - ref_along, cross


def nearest_lane_m(points: np.ndarray, map_points: np.ndarray, map_valid: np.ndarray,
                   map_types: np.ndarray) -> np.ndarray:
    """(P,) distance of points (P, 2) to the nearest valid lane-centre point of one scene."""
    lane = np.isin(map_types, LANE_TYPES)[:, None] & map_valid
    pts = map_points[lane]
    if len(pts) == 0:
        return np.full(len(points), np.nan)
    return np.linalg.norm(points[:, None] - pts[None], axis=-1).min(-1)


def main(cvae_dir: str, shards: str, futures_path: str, max_scenes: int = 500) -> None:
    """Print the decomposition (see the module docstring)."""
    torch.set_num_threads(1)
    f = load_forecaster(cvae_dir, None, device="cpu")
    index = read_futures(futures_path)
    import pyarrow.parquet as pq

    table = pq.read_table(futures_path, columns=["scenario_id", "track_id", "family"])
    family_of = {(s, int(t)): fam for s, t, fam in zip(
        table.column("scenario_id").to_pylist(), table.column("track_id").to_pylist(),
        table.column("family").to_pylist(), strict=True)}
    steps = [int(round(h / 0.1)) - 1 for h in HORIZONS_S]
    gen = torch.Generator().manual_seed(0)
    rows: dict[str, list[dict[str, np.ndarray]]] = defaultdict(list)
    n = 0
    for batch in iter_batches(shard_paths(shards), batch_size=100, roles=RoleAssignment.STORED):
        tb = batch.to(f.device)
        join = join_truth(batch, index)
        with torch.no_grad():
            ctx = f.encode(tb)
            mix = ctx.prior_mixture
            if mix is not None:
                top = mix.logits.argmax(-1)
                mu = mix.mu[torch.arange(len(top)), top]
                z_mean = latent_input(mu, top, mix.components)[:, None]
                z = draw_mixture(mix, SAMPLES, gen)
            else:
                z_mean = ctx.prior_mu[:, None]
                z = sample_diag_gaussian(ctx.prior_mu, ctx.prior_logvar, SAMPLES, gen)
            mean_xy = f.adapter.decode(ctx, z_mean)[:, 0].double().numpy()  # type: ignore[attr-defined]
            samp_xy = f.adapter.decode(ctx, z).double().numpy()  # type: ignore[attr-defined]
        states = batch.agent_states[:, PREDICTED_ROW]
        valid = batch.agent_valid[:, PREDICTED_ROW, 11:]
        for b in range(len(batch)):
            if not join.has_truth[b] or not valid[b].all():
                continue
            key = (batch.scenario_id[b], int(batch.agent_track_ids[b, PREDICTED_ROW]))
            fam = family_of.get(key, "?")
            gt = states[b, 11:, :2].astype(np.float64)
            sims = join.futures_xy_m[b]
            sources = {"mean": mean_xy[b], "sample": samp_xy[b, 0], "sim": sims[0],
                       "sim-mean": sims.mean(0)}
            rec: dict[str, np.ndarray] = {}
            for name, xy in sources.items():
                along, cross = (e[steps] for e in track_errors(gt, xy))
                rec[f"{name}/disp"] = np.linalg.norm(xy[steps] - gt[steps], axis=-1)
                rec[f"{name}/along"], rec[f"{name}/cross"] = along, cross
            s_along, s_cross = (e[:, steps] for e in track_errors(gt, samp_xy[b]))
            t_along, t_cross = (e[:, steps] for e in track_errors(gt, sims))
            rec["spread/along_model"], rec["spread/along_sim"] = s_along.std(0), t_along.std(0)
            rec["spread/cross_model"], rec["spread/cross_sim"] = s_cross.std(0), t_cross.std(0)
            rec["gap/along"] = s_along.mean(0) - t_along.mean(0)
            rec["gap/cross"] = s_cross.mean(0) - t_cross.mean(0)
            rec["speed/model"] = np.array([np.linalg.norm(np.diff(
                np.concatenate([np.zeros((SAMPLES, 1, 2)), samp_xy[b]], 1), axis=1),
                axis=-1).sum(1).mean() / 8.0])
            rec["speed/sim"] = np.array([np.linalg.norm(np.diff(
                np.concatenate([np.zeros((len(sims), 1, 2)), sims], 1), axis=1),
                axis=-1).sum(1).mean() / 8.0])
            if int(batch.agent_types[b, PREDICTED_ROW]) == 1:  # vehicle
                finals = np.concatenate([gt[-1:], samp_xy[b][:, -1]])
                d = nearest_lane_m(finals, batch.map_points[b], batch.map_valid[b],
                                   batch.map_types[b])
                rec["lane/recorded"], rec["lane/model"] = d[:1], np.array([d[1:].mean()])
            for group in (fam, "all"):
                rows[group].append(rec)
        n += len(batch)
        if n >= max_scenes:
            break
    horizons = " / ".join(f"{h:g}" for h in HORIZONS_S)
    print(f"scenes {n}; horizons {horizons} s; errors in metres (along: negative = behind)")
    for group in sorted(rows, key=lambda g: (g == "all", g)):
        recs = rows[group]

        def stack(key: str, recs: list[dict[str, np.ndarray]] = recs) -> np.ndarray:
            return np.stack([r[key] for r in recs if key in r]) if any(
                key in r for r in recs) else np.full((1, 1), np.nan)

        print(f"== {group} ({len(recs)} agents)")
        for name in ("mean", "sample", "sim", "sim-mean"):
            disp, along, cross = (stack(f"{name}/{k}") for k in ("disp", "along", "cross"))
            print(f"  {name:8s} disp {_fmt(disp.mean(0))}  along {_fmt(along.mean(0))}  "
                  f"rms along {_fmt(np.sqrt((along ** 2).mean(0)))}  "
                  f"|cross| {_fmt(np.abs(cross).mean(0))}")
        print(f"  spread along model {_fmt(stack('spread/along_model').mean(0))} "
              f"sim {_fmt(stack('spread/along_sim').mean(0))}; cross model "
              f"{_fmt(stack('spread/cross_model').mean(0))} sim "
              f"{_fmt(stack('spread/cross_sim').mean(0))}")
        print(f"  mean gap (model - sim) along {_fmt(stack('gap/along').mean(0))} "
              f"|along| {_fmt(np.abs(stack('gap/along')).mean(0))} "
              f"|cross| {_fmt(np.abs(stack('gap/cross')).mean(0))}")
        lane_model, lane_rec = stack("lane/model"), stack("lane/recorded")
        lanes = (f"model {np.nanmean(lane_model):.2f} recorded {np.nanmean(lane_rec):.2f} m"
                 if np.isfinite(lane_model).any() else "no vehicle")
        print(f"  mean speed over 8 s: model {stack('speed/model').mean():.2f} sim "
              f"{stack('speed/sim').mean():.2f} m/s; final point to nearest lane: {lanes}")


def _fmt(values: np.ndarray) -> str:
    return "/".join(f"{v:+.2f}" if v < 0 else f"{v:.2f}" for v in np.ravel(values))


if __name__ == "__main__":
    if len(sys.argv) not in (4, 5):
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]) if len(sys.argv) > 4 else 500)
