"""Table 3 of the paper (supplement, simulation results) on the validation set.

Columns: minFDE(16), FDE(1), risk error(4), risk |error|(4), each mean +- standard error over
scenes. The reference risk of a scene is the CVaR at sigma of ``eval.reference_samples``
(4096, as in the paper's risk-vs-samples figure) unbiased samples; the risk estimate is the
mean cost of ``eval.risk_samples`` (4) biased samples. Each scene is evaluated against its
own robot trajectory from the data set.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from models.didactic.adapter import sorted_unbiased_costs
from models.didactic.biased_encoder import BiasedEncoder
from models.didactic.config import DidacticPreset
from models.didactic.cvae import Context, DidacticCVAE
from models.didactic.data import TrajectoryData
from models.didactic.scene_cost import forecast_costs
from models.didactic.train_biaser import cost_config_of
from models.evaluation import (
    MeanStderr,
    compute_fde,
    compute_min_fde,
    compute_risk_error,
    mean_and_stderr,
)
from models.latent.mixture import LatentDist, sample_latent
from models.risk import cvar_from_sorted
from models.training.config_io import to_jsonable
from rapio.atomic import atomic_write_json, atomic_write_text
from rapio.progress import progress_bar

COLUMNS = ("min_fde", "fde", "risk_error", "risk_abs_error")


@dataclass
class Table3Row:
    """One model row: ``sigma`` None is the unbiased CVAE (no risk columns)."""

    model: str
    sigma: float | None
    min_fde: MeanStderr
    fde: MeanStderr
    risk_error: MeanStderr | None
    risk_abs_error: MeanStderr | None

    def as_dict(self) -> dict[str, Any]:
        """Flat JSON/CSV row."""
        out: dict[str, Any] = {"model": self.model, "sigma": self.sigma}
        for name in COLUMNS:
            value = getattr(self, name)
            out[f"{name}_mean"] = None if value is None else value.mean
            out[f"{name}_stderr"] = None if value is None else value.stderr
        out["n_scenes"] = self.min_fde.n
        return out


def cells(row: Table3Row) -> list[str]:
    """Format the cells of one row (model, sigma, then the four columns)."""
    sigma = "-" if row.sigma is None else f"{row.sigma:g}"
    vals = [getattr(row, c) for c in COLUMNS]
    return [row.model, sigma] + ["-" if v is None else v.format() for v in vals]


def header(preset: DidacticPreset) -> list[str]:
    """Return the column titles with the sample counts of the preset."""
    e = preset.eval
    return ["model", "sigma", f"minFDE({e.min_fde_samples})", f"FDE({e.fde_samples})",
            f"risk error({e.risk_samples})", f"risk abs error({e.risk_samples})"]


def to_markdown(rows: list[Table3Row], preset: DidacticPreset) -> str:
    """Render the table as GitHub Markdown."""
    head = header(preset)
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    lines += ["| " + " | ".join(cells(r)) + " |" for r in rows]
    return "\n".join(lines) + "\n"


@torch.no_grad()
def evaluate_table3(
    preset: DidacticPreset,
    cvae: DidacticCVAE,
    biaser: BiasedEncoder,
    data: TrajectoryData,
    progress: bool = True,
) -> list[Table3Row]:
    """Compute the rows of Table 3 over ``data`` (the validation scenes).

    Args:
        preset: gives ``eval`` (sigmas, sample counts, seed) and the TTC cost.
        cvae: frozen CVAE.
        biaser: trained biased encoder.
        data: scenes.
        progress: progress bars.
    """
    cfg = preset.eval
    cost_cfg = cost_config_of(preset)
    generator = torch.Generator().manual_seed(cfg.seed)
    reference = sorted_unbiased_costs(cvae, data, cfg.reference_samples, cost_cfg, generator,
                                      progress=progress, desc="reference costs")
    per_model: dict[str, dict[str, list[Tensor]]] = {}
    keys = ["unbiased"] + [f"{s:g}" for s in cfg.sigmas]

    def add(key: str, name: str, value: Tensor) -> None:
        per_model.setdefault(key, {}).setdefault(name, []).append(value)

    starts = range(0, len(data), cfg.batch_size)
    for start in progress_bar(starts, "table 3", total=len(starts), enabled=progress):
        sl = slice(start, start + cfg.batch_size)
        past, future = data.agent_past[sl], data.agent_future[sl]
        context = cvae.encode_context(past)
        n = past.shape[0]
        dists: dict[str, LatentDist] = {"unbiased": context.prior}
        for sigma in cfg.sigmas:
            dists[f"{sigma:g}"] = biaser(context, torch.full((n,), float(sigma)),
                                         data.robot_future[sl])
        for key, dist in dists.items():
            def draw(k: int, dist: LatentDist = dist, context: Context = context) -> Tensor:
                return cvae.decode(context, sample_latent(dist, k, generator))

            add(key, "min_fde", compute_min_fde(draw(cfg.min_fde_samples), future))
            add(key, "fde", compute_fde(draw(cfg.fde_samples), future))
            if key == "unbiased":
                continue
            costs = forecast_costs(past, draw(cfg.risk_samples), data.robot_past[sl],
                                   data.robot_future[sl], cost_cfg)
            sigma_t = torch.full((n,), float(key))
            err = compute_risk_error(costs, cvar_from_sorted(reference[sl], sigma_t))
            add(key, "risk_error", err)
            add(key, "risk_abs_error", err.abs())

    rows: list[Table3Row] = []
    for key in keys:
        stats = {name: mean_and_stderr(torch.cat(v)) for name, v in per_model[key].items()}
        rows.append(Table3Row(
            model="unbiased CVAE" if key == "unbiased" else "RAP",
            sigma=None if key == "unbiased" else float(key),
            min_fde=stats["min_fde"], fde=stats["fde"],
            risk_error=stats.get("risk_error"), risk_abs_error=stats.get("risk_abs_error"),
        ))
    return rows


def write_table3(rows: list[Table3Row], preset: DidacticPreset, out_dir: Path,
                 resolved: dict[str, Any]) -> list[Path]:
    """Write ``table3.csv``, ``table3.json``, ``table3.md`` and ``config.json``; return paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    flat = [r.as_dict() for r in rows]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(flat[0]))
    writer.writeheader()
    writer.writerows(flat)
    paths = [out_dir / "table3.csv", out_dir / "table3.json", out_dir / "table3.md",
             out_dir / "config.json"]
    atomic_write_text(paths[0], buffer.getvalue())
    atomic_write_json(paths[1], to_jsonable({"columns": header(preset), "rows": flat}))
    atomic_write_text(paths[2], to_markdown(rows, preset))
    atomic_write_json(paths[3], to_jsonable(resolved))
    return paths


def run_table3(
    preset: DidacticPreset,
    cvae_dir: Path,
    biaser_dir: Path,
    out_dir: Path,
    progress: bool = True,
    data: TrajectoryData | None = None,
) -> tuple[list[Table3Row], list[Path]]:
    """Load both checkpoints and the validation split, evaluate, write the outputs.

    Args:
        preset: resolved preset (``eval`` section, model config to check the checkpoints).
        cvae_dir: ``rap train cvae`` folder.
        biaser_dir: ``rap train biaser`` folder.
        out_dir: where the table files go.
        progress: progress bars.
        data: validation scenes to use instead of the simulator's cached split.
    """
    from models.didactic.checkpoints import load_biaser, load_cvae
    from models.didactic.data import head, load_splits
    from models.training.checkpoint import check_config

    torch.set_num_threads(preset.torch_threads)
    cvae, cvae_config, cvae_path = load_cvae(cvae_dir, expect_model=preset.model)
    biaser, biaser_config, biaser_path = load_biaser(biaser_dir, expect_model=preset.model)
    check_config(biaser_path, {"cvae": biaser_config["cvae_config"]}, {"cvae": cvae_config})
    if data is None:
        _, data = load_splits(preset.data)
    data = head(head(data, preset.data.val_size), preset.eval.val_size)
    rows = evaluate_table3(preset, cvae, biaser, data, progress=progress)
    resolved = {"phase": "eval", "preset": to_jsonable(preset), "cvae_checkpoint": str(cvae_path),
                "biaser_checkpoint": str(biaser_path), "n_scenes": len(data),
                "cost": cost_config_of(preset).to_dict()}
    return rows, write_table3(rows, preset, out_dir, resolved)
