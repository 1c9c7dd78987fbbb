"""The exact posterior predictive of the didactic simulator given a noisy observed past.

What the best calibrated forecaster can know. The simulator (`sim.pedestrian`) draws a start s
uniform on the road box, a heading theta uniform on (-pi, pi], a favoured pace (fast with
probability p_fast) and, for every step k >= 1, the pace of that step (the favoured one
flipped with probability p_change_pace). The clean position at step t is
s + d_t u(theta), d_t the distance walked after t steps (d_0 = 0), and every observed
position carries independent N(0, std^2 I) noise.

For the observed past o_0..o_{P-1} (P = 5) and one sequence c of the P - 1 past paces (16 of
them), integrating s over the plane and theta over the circle is closed form:

- s given (c, theta) is Gaussian, mean mean_t(o_t - d_t u), covariance std^2 / P I;
- with o'_t, d'_t the values minus their means over t, A_c = sum_t d'_t o'_t (a 2-vector)
  and B_c = sum_t d'_t^2, the likelihood integrated over s is proportional to
  exp((2 u . A_c - B_c) / (2 std^2)); so theta given c is von Mises with mean direction
  atan2(A_c) and concentration |A_c| / std^2, and integrating theta gives
  exp(-B_c / (2 std^2)) I_0(|A_c| / std^2);
- the posterior of (favoured pace, c) is thus proportional to
  p(favoured) p(c | favoured) exp(-B_c / (2 std^2)) I_0(|A_c| / std^2).

The road box bounds s; drawing from the unbounded posterior and rejecting draws whose s lies
outside the box samples the bounded one exactly (the box prior is flat). The future is then
the simulator's own: fresh paces given the favoured one, the same heading, fresh noise.
Sampling is exact; no approximation is made beyond floating point.

`python -m models.didactic.posterior` prints what such a forecaster scores on the
validation scenes (FDE(1), minFDE(16), the best point forecast's FDE, the energy score).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from dataclasses import dataclass

import torch
from torch import Tensor

from models.evaluation import compute_fde, compute_min_fde, final_displacement, mean_and_stderr
from models.latent.energy import energy_score
from sim.config import SimConfig
from sim.pedestrian import step_speeds_mps


def sample_von_mises(mean: Tensor, concentration: Tensor, generator: torch.Generator) -> Tensor:
    """Exact von Mises draws (Best and Fisher, 1979, Appl. Statist. 28:152), float64.

    Args:
        mean: (...) mean directions in rad.
        concentration: (...) kappa >= 0 (kappa 0: uniform on the circle).
        generator: torch generator.

    Returns:
        (...) angles in (-pi, pi].
    """
    kappa = concentration.double().clamp_min(1e-8)
    tau = 1.0 + torch.sqrt(1.0 + 4.0 * kappa**2)
    rho = (tau - torch.sqrt(2.0 * tau)) / (2.0 * kappa)
    r = (1.0 + rho**2) / (2.0 * rho)
    out = torch.empty_like(kappa)
    todo = torch.ones_like(kappa, dtype=torch.bool)
    while bool(todo.any()):
        idx = todo.nonzero(as_tuple=True)
        u = torch.rand((3, *kappa[idx].shape), generator=generator, dtype=torch.float64)
        z = torch.cos(math.pi * u[0])
        f = ((1.0 + r[idx] * z) / (r[idx] + z)).clamp(-1.0, 1.0)
        c = kappa[idx] * (r[idx] - f)
        u2 = u[1].clamp_min(1e-300)
        accept = (c * (2.0 - c) - u2 > 0) | (torch.log(c / u2) + 1.0 - c >= 0)
        angle = torch.sign(u[2] - 0.5) * torch.acos(f)
        sub = out[idx]
        sub[accept] = angle[accept]
        out[idx] = sub
        done = todo.clone()
        done[idx] = accept
        todo = todo & ~done
    return torch.remainder(mean.double() + out + math.pi, 2 * math.pi) - math.pi


@dataclass(frozen=True)
class PacePosterior:
    """Posterior over (favoured pace, past paces) and the von Mises heading of each, per scene.

    Attributes:
        log_weight: (B, 2, C) normalised log posterior of (favoured slow/fast, past paces c).
        direction: (B, C) von Mises mean direction of the heading given c.
        concentration: (B, C) von Mises concentration.
        distance: (C, P) distance walked at each past step given c (m).
    """

    log_weight: Tensor
    direction: Tensor
    concentration: Tensor
    distance: Tensor


def past_pace_sequences(config: SimConfig) -> Tensor:
    """(C, P) bool: every pace sequence of the past steps (column 0, the start, unused)."""
    steps = config.num_past - 1
    seqs = torch.tensor(list(itertools.product([False, True], repeat=steps)), dtype=torch.bool)
    return torch.cat([torch.zeros(seqs.shape[0], 1, dtype=torch.bool), seqs], dim=1)


def pace_posterior(agent_past: Tensor, config: SimConfig) -> PacePosterior:
    """Closed-form posterior of the hidden paces and heading given the noisy past (module docs).

    Args:
        agent_past: (B, P, 2) observed positions, metres.
        config: the simulator's parameters (noise std must be > 0).

    Returns:
        The posterior.
    """
    std = config.position_noise_std_m
    if not std > 0:
        raise ValueError("SimConfig.position_noise_std_m must be > 0 for the posterior")
    seqs = past_pace_sequences(config)  # (C, P)
    speeds = step_speeds_mps(seqs, config)
    speeds[:, 0] = 0.0
    dist = torch.cumsum(speeds * config.dt_s, dim=-1)  # (C, P)
    past = agent_past.double()
    o_c = past - past.mean(dim=1, keepdim=True)  # (B, P, 2)
    d_c = dist - dist.mean(dim=1, keepdim=True)  # (C, P)
    a = torch.einsum("cp,bpk->bck", d_c, o_c)  # (B, C, 2)
    b = (d_c**2).sum(-1)  # (C,)
    norm_a = torch.linalg.vector_norm(a, dim=-1)
    kappa = norm_a / std**2
    log_i0 = torch.log(torch.special.i0e(kappa)) + kappa
    log_lik = log_i0 - b / (2 * std**2)  # (B, C)
    n_fast = seqs[:, 1:].sum(-1).double()  # (C,)
    n_steps = seqs.shape[1] - 1
    q = config.p_change_pace
    eps = 1e-300
    # favoured slow: a fast step is a flip; favoured fast: a slow step is a flip
    log_pc = torch.stack([
        n_fast * math.log(max(q, eps)) + (n_steps - n_fast) * math.log(max(1 - q, eps)),
        (n_steps - n_fast) * math.log(max(q, eps)) + n_fast * math.log(max(1 - q, eps)),
    ])  # (2, C)
    log_pf = torch.tensor([math.log(max(1 - config.p_fast, eps)),
                           math.log(max(config.p_fast, eps))], dtype=torch.float64)
    joint = log_pf[None, :, None] + log_pc[None] + log_lik[:, None, :]  # (B, 2, C)
    joint = joint - torch.logsumexp(joint.flatten(1), dim=-1)[:, None, None]
    return PacePosterior(joint, torch.atan2(a[..., 1], a[..., 0]), kappa, dist)


def sample_posterior_predictive(
    agent_past: Tensor,
    config: SimConfig,
    n_samples: int,
    generator: torch.Generator,
    max_rounds: int = 10_000,
    final_only: bool = False,
) -> Tensor:
    """Exact draws of the observed future given the observed past (module docs).

    Args:
        agent_past: (B, P, 2) observed pedestrian past, metres.
        config: the simulator's parameters the scenes were drawn with.
        n_samples: draws per scene.
        generator: torch generator.
        max_rounds: rejection rounds for starts outside the road box before giving up.
        final_only: return only the final step (T = 1), distributed as the last step of
            the full future.

    Returns:
        (B, n_samples, T, 2) float32 futures (T = config.num_future, or 1 with final_only).
    """
    post = pace_posterior(agent_past, config)
    bsz, p = agent_past.shape[:2]
    n_seq = post.distance.shape[0]
    past = agent_past.double()
    std = config.position_noise_std_m
    start = torch.empty(bsz, n_samples, 2, dtype=torch.float64)
    heading = torch.empty(bsz, n_samples, dtype=torch.float64)
    favoured = torch.empty(bsz, n_samples, dtype=torch.bool)
    walked = torch.empty(bsz, n_samples, dtype=torch.float64)
    cdf = post.log_weight.flatten(1).exp().cumsum(-1)  # (B, 2C)
    cdf = cdf / cdf[:, -1:]
    lo = torch.tensor([config.x_start_low_m, config.y_bottom_m], dtype=torch.float64)
    hi = torch.tensor([config.road_length_m, config.y_top_m], dtype=torch.float64)
    centre_past = past.mean(1)  # (B, 2)
    todo = torch.arange(bsz * n_samples)  # flat indices of the draws still to make
    for _ in range(max_rounds):
        if todo.numel() == 0:
            break
        rows = todo // n_samples
        u = torch.rand(todo.shape[0], 1, generator=generator, dtype=torch.float64)
        pick = torch.searchsorted(cdf[rows], u).squeeze(-1).clamp_max(cdf.shape[1] - 1)
        fav = pick // n_seq == 1
        seq = pick % n_seq
        theta = sample_von_mises(post.direction[rows, seq], post.concentration[rows, seq],
                                 generator)
        unit = torch.stack((torch.cos(theta), torch.sin(theta)), dim=-1)  # (M, 2)
        d = post.distance[seq]  # (M, P)
        centre = centre_past[rows] - d.mean(-1, keepdim=True) * unit
        s = centre + std / math.sqrt(p) * torch.randn(centre.shape, generator=generator,
                                                        dtype=torch.float64)
        inside = ((s >= lo) & (s <= hi)).all(-1)
        idx = todo[inside]
        start.view(-1, 2)[idx] = s[inside]
        heading.view(-1)[idx] = theta[inside]
        favoured.view(-1)[idx] = fav[inside]
        walked.view(-1)[idx] = d[inside, -1]
        todo = todo[~inside]
    if todo.numel() > 0:
        raise RuntimeError(f"posterior predictive: {todo.numel()} draws kept their start "
                           f"outside the road box after {max_rounds} rounds")
    t = config.num_future
    flips = torch.rand(bsz, n_samples, t, generator=generator) < config.p_change_pace
    paces = favoured[..., None] ^ flips
    steps = step_speeds_mps(paces, config) * config.dt_s
    dist = walked[..., None] + torch.cumsum(steps, dim=-1)  # (B, K, T)
    if final_only:
        dist = dist[..., -1:]
    unit = torch.stack((torch.cos(heading), torch.sin(heading)), dim=-1)
    clean = start[:, :, None, :] + dist[..., None] * unit[:, :, None, :]
    noise = torch.randn(clean.shape, generator=generator, dtype=torch.float64)
    return (clean + std * noise).to(torch.float32)


def geometric_median(points: Tensor, iterations: int = 100) -> Tensor:
    """(B, 2) Weiszfeld geometric median of (B, K, 2) points: the point minimising mean distance."""
    x = points.double()
    m = x.mean(1)
    for _ in range(iterations):
        w = 1.0 / torch.linalg.vector_norm(x - m[:, None], dim=-1).clamp_min(1e-9)
        m = (w[..., None] * x).sum(1) / w.sum(1, keepdim=True)
    return m


def floor_metrics(
    agent_past: Tensor,
    agent_future: Tensor,
    config: SimConfig,
    seed: int = 0,
    fde_samples: int = 64,
    min_fde_sets: int = 4,
    median_samples: int = 1024,
    batch_size: int = 500,
) -> dict[str, dict[str, float]]:
    """Score the exact posterior predictive on scenes (mean and standard error per metric).

    Args:
        agent_past: (N, P, 2) observed pasts.
        agent_future: (N, T, 2) observed futures.
        config: the simulator's parameters the scenes were drawn with.
        seed: seed of the draws.
        fde_samples: draws averaged for FDE(1) (each draw is one FDE(1); averaging lowers
            the noise, not the expectation) and used for the energy score.
        min_fde_sets: independent sets of 16 draws averaged for minFDE(16).
        median_samples: draws from which each scene's geometric median is taken.
        batch_size: scenes per batch.

    Returns:
        Metric name -> {"mean", "stderr"}: ``fde1`` (a calibrated sampler's FDE(1)),
        ``min_fde16``, ``point_fde`` (FDE of the predictive's geometric median, the best point
        forecast), ``energy_score_final`` (final positions) and ``energy_score`` (whole
        futures, RMS over steps; `models.latent.energy`).
    """
    gen = torch.Generator().manual_seed(seed)
    out: dict[str, list[Tensor]] = {k: [] for k in
                                    ("fde1", "min_fde16", "point_fde", "energy_score_final",
                                     "energy_score")}
    for i in range(0, agent_past.shape[0], batch_size):
        past, fut = agent_past[i:i + batch_size], agent_future[i:i + batch_size]
        draws = sample_posterior_predictive(past, config, fde_samples, gen)
        out["fde1"].append(compute_fde(draws, fut))
        out["energy_score"].append(energy_score(draws, fut))
        out["energy_score_final"].append(energy_score(draws[..., -1:, :], fut[:, -1:]))
        sets = sample_posterior_predictive(past, config, 16 * min_fde_sets, gen)
        mins = [compute_min_fde(sets[:, j * 16:(j + 1) * 16], fut) for j in range(min_fde_sets)]
        out["min_fde16"].append(torch.stack(mins).mean(0))
        many = sample_posterior_predictive(past, config, median_samples, gen, final_only=True)
        med = geometric_median(many[:, :, -1])
        point = med[:, None, None, :].to(torch.float32).expand(-1, 1, fut.shape[1], 2)
        out["point_fde"].append(final_displacement(point, fut)[:, 0])
    result = {}
    for name, values in out.items():
        stats = mean_and_stderr(torch.cat(values).double())
        result[name] = {"mean": float(stats.mean), "stderr": float(stats.stderr)}
    return result


def main(argv: list[str] | None = None) -> int:
    """Print the floor metrics on the validation split (JSON), optionally at another noise."""
    from sim.dataset import SPLIT_SEEDS, Split, generate, load_or_generate

    parser = argparse.ArgumentParser(prog="python -m models.didactic.posterior",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=10_000, help="validation scenes (first N)")
    parser.add_argument("--noise", type=float, nargs="*", default=[],
                        help="also regenerate the validation scenes (same seed) at these "
                             "observation noise std (m) and score them")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--median-samples", type=int, default=1024,
                        help="draws per scene for the geometric median (the point forecast)")
    parser.add_argument("--cache-dir", default="runs/didactic/data")
    args = parser.parse_args(argv)
    if args.scenes <= 0:
        print(f"--scenes: must be > 0, got {args.scenes}", file=sys.stderr)
        return 2
    if args.median_samples <= 0:
        print(f"--median-samples: must be > 0, got {args.median_samples}", file=sys.stderr)
        return 2
    if any(not n > 0 for n in args.noise):
        print(f"--noise: every value must be > 0, got {args.noise}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    base = SimConfig()
    rows = []
    val = load_or_generate(Split.VAL, base, cache_dir=args.cache_dir)
    configs = [(base, val)]
    for noise in args.noise:
        cfg = SimConfig.from_dict({**base.to_dict(), "position_noise_std_m": noise})
        configs.append((cfg, generate(len(val), SPLIT_SEEDS[Split.VAL], cfg)))
    for cfg, data in configs:
        n = min(args.scenes, len(data))
        metrics = floor_metrics(data.agent_past[:n], data.agent_future[:n], cfg, seed=args.seed,
                                median_samples=args.median_samples, batch_size=250)
        rows.append({"noise_std_m": cfg.position_noise_std_m, "scenes": n, **metrics})
        print(json.dumps(rows[-1]), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
