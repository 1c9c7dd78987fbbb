"""Table 2 of the paper (section 5.4): forecasting and risk estimation on WOMD-format shards.

Rows: a constant-velocity baseline, the unbiased CVAE, and RAP (the biased encoder) at each
sigma; with re-simulated futures also the simulator itself as a forecaster (minFDE and FDE of
its first 16 futures, over the agents that have them). Columns, each a mean +- standard
error over the evaluated agents:
- minFDE(16): smallest final-step error of 16 samples;
- FDE(1): final-step error of one sample, averaged over those same 16 samples (an unbiased
  estimate of the single-sample FDE with less variance than one draw);
- risk error(4): mean cost of 4 biased samples minus the reference risk, the CVaR_sigma of
  ``reference_samples`` (256) unbiased samples; risk abs error(4) its absolute value.
With re-simulated futures (`--futures`), the truth columns: the true CVaR_sigma of the
futures' costs (same TTC cost against the ego's ground-truth future, in the batch frame),
the error of RAP's 4-sample estimate and of the unbiased CVAE's 4-sample Monte-Carlo CVaR
against it, with 95% intervals in the files, and the error of the reference itself (the
CVaR of the 256 unbiased samples, RAP's training target) against it.

Agents whose final ground-truth step is invalid are excluded from every column (WOMD's rule)
and counted. The scene context is encoded once per batch and reused by every draw.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Final, Protocol, cast

import numpy as np
import torch
from torch import Tensor

from models.evaluation import (
    MeanStderr,
    compute_fde,
    compute_min_fde,
    compute_risk_error,
    mean_and_stderr,
)
from models.latent.energy import energy_distance, energy_score, split_half_energy_distance
from models.latent.mixture import Generators
from models.risk import cvar
from models.womd.baselines import constant_velocity_batch
from models.womd.forecast_api import Forecaster
from models.womd.futures_truth import FuturesIndex, join_truth
from models.womd.metrics import (
    compute_mc_cvar_error,
    has_valid_final_step,
    intervals_apart,
    normal_interval,
    risk_error_curves,
    sample_counts,
    summarise_curve,
)
from preprocess.data.loader import PREDICTED_ROW, SampleBatch
from preprocess.womd.scenario import WOMD_NUM_PAST_STEPS
from rapio.errors import FieldError
from rapio.progress import progress_bar

BASE_COLUMNS: Final[tuple[str, ...]] = (
    "min_fde", "fde", "risk_error", "risk_abs_error", "energy_score", "energy_score_final",
)  # fmt: skip
TRUTH_COLUMNS: Final[tuple[str, ...]] = (
    "true_cvar", "rap_true_error", "rap_true_abs_error", "cvae_true_error",
    "cvae_true_abs_error", "reference_true_error", "reference_true_abs_error",
    "energy_distance", "energy_distance_final",
)  # fmt: skip
STREAM_UNBIASED: Final[int] = 1
"""Stream of the unbiased samples of minFDE, FDE(1), the energy score and energy distance."""
STREAM_REFERENCE: Final[int] = 2
"""Stream of the reference's unbiased samples."""
STREAM_CVAE_TRUTH: Final[int] = 3
"""Stream of the unbiased samples of the CVAE's Monte-Carlo CVaR against the truth."""
STREAM_RAP: Final[int] = 4
"""Stream of the biased samples, one per sigma (the sigma is part of the seed)."""
STREAM_CURVE: Final[int] = 5
"""Stream of the risk-vs-samples curves (`--plot`)."""
MODEL_CV: Final[str] = "constant velocity"
MODEL_CVAE: Final[str] = "unbiased CVAE"
MODEL_RAP: Final[str] = "RAP"
MODEL_TRUTH: Final[str] = "re-simulated futures"
EXCLUSION_RULE: Final[str] = (
    "agents whose final ground-truth step is invalid are excluded from every column "
    "(as WOMD's official motion metrics skip them)"
)


class _RowSeeded(Protocol):
    """The forecaster's ``sample`` with one generator per scene (WomdForecaster's)."""

    def sample(self, ctx: Any, batch: Any, num_samples: int,
               sigma: float | Tensor | None = None, generator: Generators = None) -> Tensor:
        """(B, S, 80, 2) forecasts, row b's latents drawn from generator b."""
        ...


@dataclass
class Table2Config:
    """Settings of a Table 2 evaluation.

    Attributes:
        sigmas: risk levels of the RAP rows, each in [0, 1].
        min_fde_samples: samples of minFDE (and of the FDE(1) average).
        risk_samples: biased samples whose mean cost estimates the risk (4 in the paper).
        reference_samples: unbiased samples of the reference CVaR (256 by default).
        batch_size: scenes per forward pass.
        seed: seed of every latent draw. Each column group draws from its own stream, and
            every scene from its own generator in it, seeded from (seed, stream, sigma, the
            scene's position in the data): a cell depends only on the data, the pair, the
            seed and its own options, not on ``--futures``, ``--plot``, ``--batch-size`` or
            the other sigmas (:func:`scene_generators`).
        plot: also compute the risk-error-vs-number-of-samples curves and figure.
        curve_max_samples: largest number of samples of the curves.
        curve_max_scenes: the curves use the first this-many evaluated scenes.
    """

    sigmas: tuple[float, ...] = (0.0, 0.3, 0.5, 0.8, 0.95, 1.0)
    min_fde_samples: int = 16
    risk_samples: int = 4
    reference_samples: int = 256
    batch_size: int = 32
    seed: int = 0
    plot: bool = False
    curve_max_samples: int = 256
    curve_max_scenes: int = 1000

    def __post_init__(self) -> None:
        self.sigmas = tuple(float(s) for s in self.sigmas)
        if not self.sigmas:
            raise FieldError("Table2Config", "sigmas",
                             "Table2Config.sigmas: give at least one risk level")
        bad = [s for s in self.sigmas if not 0.0 <= s <= 1.0]
        if bad:
            raise FieldError("Table2Config", "sigmas",
                             f"Table2Config.sigmas: each must lie in [0, 1], got {bad}")
        if len(set(self.sigmas)) != len(self.sigmas):
            raise FieldError("Table2Config", "sigmas",
                             f"Table2Config.sigmas: repeated value in {self.sigmas}")
        for name in ("min_fde_samples", "risk_samples", "reference_samples", "batch_size",
                     "curve_max_samples", "curve_max_scenes"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise FieldError("Table2Config", name,
                                 f"Table2Config.{name} must be an int >= 1, got {value!r}")


@dataclass
class Table2Row:
    """One row: ``sigma`` None for the baseline and the unbiased CVAE.

    ``stats`` maps a column key (BASE_COLUMNS, TRUTH_COLUMNS) to its summary, None where
    the column does not apply to the row.
    """

    model: str
    sigma: float | None
    stats: dict[str, MeanStderr | None]

    def as_dict(self) -> dict[str, Any]:
        """Flat CSV/JSON row: mean, stderr and 95% interval of every column, and n."""
        out: dict[str, Any] = {"model": self.model, "sigma": self.sigma}
        for key, value in self.stats.items():
            lo, hi = normal_interval(value) if value is not None else (None, None)
            out[f"{key}_mean"] = None if value is None else value.mean
            out[f"{key}_stderr"] = None if value is None else value.stderr
            out[f"{key}_ci95_lo"] = lo
            out[f"{key}_ci95_hi"] = hi
            out[f"{key}_n"] = None if value is None else value.n
        return out


@dataclass
class Table2Counts:
    """How many scenes were read, excluded and evaluated (and had truth)."""

    scenes_read: int = 0
    excluded_no_final_step: int = 0
    evaluated: int = 0
    with_truth: int = 0
    truth_role_mismatch: int = 0
    truth_no_row: int = 0


@dataclass
class Table2Result:
    """Rows, counts and (with ``plot``) the risk-vs-samples curves."""

    rows: list[Table2Row]
    counts: Table2Counts
    with_truth: bool
    curves: dict[str, Any] | None = None
    truth_comparison: dict[str, Any] = field(default_factory=dict)


def column_titles(config: Table2Config, with_truth: bool) -> dict[str, str]:
    """Column key -> title, with the sample counts of the config."""
    k, r = config.min_fde_samples, config.risk_samples
    titles = {"min_fde": f"minFDE({k})", "fde": "FDE(1)", "risk_error": f"risk error({r})",
              "risk_abs_error": f"risk abs error({r})",
              "energy_score": f"energy score({k})",
              "energy_score_final": f"energy score final({k})"}
    if with_truth:
        titles |= {"true_cvar": "true CVaR", "rap_true_error": f"RAP error vs true({r})",
                   "rap_true_abs_error": f"RAP abs error vs true({r})",
                   "cvae_true_error": f"CVAE CVaR error vs true({r})",
                   "cvae_true_abs_error": f"CVAE CVaR abs error vs true({r})",
                   "reference_true_error": f"reference({config.reference_samples}) error vs true",
                   "reference_true_abs_error":
                       f"reference({config.reference_samples}) abs error vs true",
                   "energy_distance": f"energy distance({k})",
                   "energy_distance_final": f"energy distance final({k})"}
    return titles


def select(batch: SampleBatch, mask: np.ndarray) -> SampleBatch:
    """Keep the samples of ``batch`` where ``mask`` (B,) is True."""
    out: dict[str, Any] = {}
    for f in fields(SampleBatch):
        value = getattr(batch, f.name)
        out[f.name] = [v for v, m in zip(value, mask, strict=True) if m] if isinstance(
            value, list) else value[mask]
    return SampleBatch(**out)


class _Collector:
    """Per-scene values of every (row, column), concatenated at the end."""

    def __init__(self) -> None:
        self.values: dict[tuple[str, str], list[Tensor]] = {}

    def add(self, row: str, column: str, value: Tensor) -> None:
        self.values.setdefault((row, column), []).append(value.detach().double().cpu())

    def stat(self, row: str, column: str) -> MeanStderr | None:
        parts = self.values.get((row, column))
        if not parts:
            return None
        joined = torch.cat(parts)
        return mean_and_stderr(joined) if joined.numel() else None


def _rap_key(sigma: float) -> str:
    return f"{sigma:g}"


def scene_generators(seed: int, stream: int, first_index: int, n: int,
                     sigma: float | None = None) -> list[torch.Generator]:
    """One CPU generator per scene, seeded from (seed, stream, sigma, scene index).

    Args:
        seed: the evaluation's seed.
        stream: the column group (``STREAM_*``).
        first_index: position in the data (scenes read so far) of the batch's first scene.
        n: scenes in the batch.
        sigma: the RAP row's risk level (None for the unbiased streams).
    """
    sigma_code = 0 if sigma is None else 1 + int(round(float(sigma) * 1_000_000))
    out = []
    for i in range(first_index, first_index + n):
        state = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, stream, sigma_code, i]
                                       ).generate_state(2, np.uint32)
        out.append(torch.Generator().manual_seed(int(state[0]) << 31 ^ int(state[1])))
    return out


def _truth_all_valid(batch: SampleBatch) -> np.ndarray:
    """(B,) True where every future step of the predicted agent is valid."""
    valid = np.asarray(batch.agent_valid[:, PREDICTED_ROW, WOMD_NUM_PAST_STEPS:])
    return np.asarray(valid.all(-1), bool)


@torch.no_grad()
def evaluate_table2(
    forecaster: Forecaster,
    batches: Iterable[SampleBatch],
    config: Table2Config,
    futures: FuturesIndex | None = None,
    progress: bool = True,
    total_batches: int | None = None,
) -> Table2Result:
    """Compute the rows of Table 2 over the batches.

    Args:
        forecaster: trained forecaster with a biased encoder.
        batches: loader batches in stored roles (row 0 predicted agent, row 1 ego).
        config: sigmas, sample counts, seed.
        futures: re-simulated futures for the truth columns, or None.
        progress: a progress bar over batches.
        total_batches: number of batches, for the progress bar (None: unknown).

    Returns:
        The table, the counts and (with ``config.plot``) the curves.
    """
    if not forecaster.has_biaser:
        raise FieldError("EvalRequest", "biaser",
                         "Table 2's RAP rows need a trained biased encoder")
    counts = Table2Counts()
    col = _Collector()
    curve_parts: dict[str, dict[str, list[Tensor]]] = {}
    counts_axis = sample_counts(config.curve_max_samples)
    sampler = cast(_RowSeeded, forecaster)
    for batch in progress_bar(batches, "table 2 (batches)", total=total_batches,
                              enabled=progress):
        first = counts.scenes_read
        counts.scenes_read += len(batch)
        keep = has_valid_final_step(
            torch.from_numpy(np.asarray(batch.agent_valid[:, PREDICTED_ROW, WOMD_NUM_PAST_STEPS:]))
        ).numpy()
        counts.excluded_no_final_step += int((~keep).sum())
        if not keep.any():
            continue
        positions = first + np.flatnonzero(keep)
        sub = select(batch, keep)
        counts.evaluated += len(sub)
        tb = sub.to(forecaster.device)
        gt = tb.agent_states[:, PREDICTED_ROW, WOMD_NUM_PAST_STEPS:, :2].float()
        whole = torch.from_numpy(_truth_all_valid(sub)).to(forecaster.device)
        ctx = forecaster.encode(tb)

        def gens(stream: int, sigma: float | None = None,
                 positions: np.ndarray = positions) -> list[torch.Generator]:
            return [scene_generators(config.seed, stream, int(i), 1, sigma)[0]
                    for i in positions]

        def draw(n: int, sigma: float | None, gen: list[torch.Generator], tb: Any = tb,
                 ctx: Any = ctx) -> Tensor:
            return sampler.sample(ctx, tb, n, sigma=sigma, generator=gen).float()

        def add_scores(row: str, samples: Tensor, gt: Tensor = gt,
                       whole: Tensor = whole) -> None:
            col.add(row, "energy_score_final", energy_score(samples[:, :, -1:], gt[:, -1:]))
            if bool(whole.any()):
                col.add(row, "energy_score", energy_score(samples[whole], gt[whole]))

        cv = constant_velocity_batch(tb)[:, None].float()
        col.add(MODEL_CV, "min_fde", compute_min_fde(cv, gt))
        col.add(MODEL_CV, "fde", compute_fde(cv, gt))
        add_scores(MODEL_CV, cv)
        unbiased = draw(config.min_fde_samples, None, gens(STREAM_UNBIASED))
        col.add(MODEL_CVAE, "min_fde", compute_min_fde(unbiased, gt))
        col.add(MODEL_CVAE, "fde", compute_fde(unbiased, gt))
        add_scores(MODEL_CVAE, unbiased)
        reference_costs = forecaster.cost(
            tb, draw(config.reference_samples, None, gens(STREAM_REFERENCE))).double()

        has_truth = None
        if futures is not None:
            join = join_truth(sub, futures)
            counts.with_truth += int(join.has_truth.sum())
            counts.truth_role_mismatch += int(join.role_mismatch.sum())
            counts.truth_no_row += int(join.no_row.sum())
            has_truth = torch.from_numpy(join.has_truth).to(forecaster.device)
            true_futures = torch.from_numpy(join.futures_xy_m).to(forecaster.device).float()
            true_costs = forecaster.cost(tb, true_futures).double()[has_truth]
            cvae_costs = forecaster.cost(
                tb, draw(config.risk_samples, None, gens(STREAM_CVAE_TRUTH))).double()[has_truth]
            # The simulator as a forecaster (its first 16 futures): the floor of minFDE and
            # FDE(1) on this data, which tells how far the CVAE's distribution is from the truth.
            if bool(has_truth.any()):
                truth = true_futures[has_truth]
                oracle = truth[:, : config.min_fde_samples]
                col.add(MODEL_TRUTH, "min_fde", compute_min_fde(oracle, gt[has_truth]))
                col.add(MODEL_TRUTH, "fde", compute_fde(oracle, gt[has_truth]))
                add_scores(MODEL_TRUTH, oracle, gt[has_truth], whole[has_truth])
                for row, samples in ((MODEL_CV, cv), (MODEL_CVAE, unbiased)):
                    col.add(row, "energy_distance",
                            energy_distance(samples[has_truth], truth))
                    col.add(row, "energy_distance_final",
                            energy_distance(samples[has_truth][:, :, -1:], truth[:, :, -1:]))
                # The floor: the simulator against itself, two disjoint halves of its futures.
                col.add(MODEL_TRUTH, "energy_distance", split_half_energy_distance(truth))
                col.add(MODEL_TRUTH, "energy_distance_final",
                        split_half_energy_distance(truth[:, :, -1:]))

        want_curve = config.plot and counts.evaluated - len(sub) < config.curve_max_scenes
        if want_curve:
            curve_gens = gens(STREAM_CURVE)
            curve_unbiased = forecaster.cost(
                tb, draw(config.curve_max_samples, None, curve_gens)).double()

        for sigma in config.sigmas:
            key = _rap_key(sigma)
            rap_gens = gens(STREAM_RAP, sigma)
            biased = draw(config.min_fde_samples, sigma, rap_gens)
            col.add(key, "min_fde", compute_min_fde(biased, gt))
            col.add(key, "fde", compute_fde(biased, gt))
            add_scores(key, biased)
            biased_costs = forecaster.cost(tb, draw(config.risk_samples, sigma, rap_gens)).double()
            reference = cvar(reference_costs, sigma)
            err = compute_risk_error(biased_costs, reference)
            col.add(key, "risk_error", err)
            col.add(key, "risk_abs_error", err.abs())
            if has_truth is not None and bool(has_truth.any()):
                true_risk = cvar(true_costs, sigma)
                col.add(key, "true_cvar", true_risk)
                rap_err = compute_risk_error(biased_costs[has_truth], true_risk)
                col.add(key, "rap_true_error", rap_err)
                col.add(key, "rap_true_abs_error", rap_err.abs())
                cvae_err = compute_mc_cvar_error(cvae_costs, sigma, true_risk)
                col.add(key, "cvae_true_error", cvae_err)
                col.add(key, "cvae_true_abs_error", cvae_err.abs())
                # What RAP is trained to match: its error against the truth is the floor of
                # RAP's, up to the noise of 4 samples (docs/womd-eval.md).
                ref_err = reference[has_truth] - true_risk
                col.add(key, "reference_true_error", ref_err)
                col.add(key, "reference_true_abs_error", ref_err.abs())
            if want_curve:
                curve_biased = forecaster.cost(
                    tb, draw(config.curve_max_samples, sigma, gens(STREAM_CURVE, sigma)))
                curves = risk_error_curves(curve_biased.double(), curve_unbiased, reference,
                                           sigma, counts_axis)
                for label, errors in curves.items():
                    curve_parts.setdefault(key, {}).setdefault(label, []).append(errors.cpu())
    if counts.evaluated == 0:
        raise FieldError(
            "EvalRequest", "data", f"no agent to evaluate ({counts.scenes_read} scenes read, "
            f"{counts.excluded_no_final_step} without a valid final ground-truth step)"
        )
    return _assemble(col, config, counts, futures is not None, curve_parts, counts_axis)


def _assemble(
    col: _Collector,
    config: Table2Config,
    counts: Table2Counts,
    with_truth: bool,
    curve_parts: dict[str, dict[str, list[Tensor]]],
    counts_axis: list[int],
) -> Table2Result:
    columns = BASE_COLUMNS + (TRUTH_COLUMNS if with_truth else ())
    rows = [Table2Row(MODEL_CV, None, {c: col.stat(MODEL_CV, c) for c in columns}),
            Table2Row(MODEL_CVAE, None, {c: col.stat(MODEL_CVAE, c) for c in columns})]
    rows += [Table2Row(MODEL_RAP, s, {c: col.stat(_rap_key(s), c) for c in columns})
             for s in config.sigmas]
    if with_truth:  # last, so that the paper's rows keep their order
        rows.append(Table2Row(MODEL_TRUTH, None, {c: col.stat(MODEL_TRUTH, c) for c in columns}))
    result = Table2Result(rows=rows, counts=counts, with_truth=with_truth)
    if with_truth:
        result.truth_comparison = _truth_comparison(rows)
    if curve_parts:
        result.curves = {"counts": counts_axis, "reference_samples": config.reference_samples,
                         "n_scenes": 0, "sigmas": {}}
        for key, labels in curve_parts.items():
            joined = {label: torch.cat(parts, dim=-1)[:, : config.curve_max_scenes]
                      for label, parts in labels.items()}
            result.curves["n_scenes"] = int(next(iter(joined.values())).shape[-1])
            result.curves["sigmas"][key] = {label: summarise_curve(errors)
                                            for label, errors in joined.items()}
    return result


def _truth_comparison(rows: list[Table2Row]) -> dict[str, Any]:
    """Per sigma: is RAP's |error| vs the truth below the CVAE's, with the 95% intervals apart."""
    out: dict[str, Any] = {}
    for row in rows:
        rap, cvae = row.stats.get("rap_true_abs_error"), row.stats.get("cvae_true_abs_error")
        if row.sigma is None or rap is None or cvae is None:
            continue
        rap_ci, cvae_ci = normal_interval(rap), normal_interval(cvae)
        out[_rap_key(row.sigma)] = {
            "rap_abs_error_ci95": list(rap_ci), "cvae_abs_error_ci95": list(cvae_ci),
            "rap_closer": rap.mean < cvae.mean, "intervals_apart": intervals_apart(rap_ci, cvae_ci),
        }
    return out


def _cell(value: MeanStderr | None) -> str:
    return "-" if value is None else value.format()


def table_cells(
    result: Table2Result, config: Table2Config, keys: tuple[str, ...] | None = None
) -> tuple[list[str], list[list[str]]]:
    """Header and body cells (strings) of the table, shared by screen, Markdown and LaTeX.

    Args:
        result: the evaluated table.
        config: gives the sample counts of the titles.
        keys: the columns to show (default: all of the result); rows with none of them are
            left out.
    """
    titles = column_titles(config, result.with_truth)
    if keys is not None:
        titles = {k: v for k, v in titles.items() if k in keys}
    header = ["model", "sigma", *titles.values()]
    body = [[row.model, "-" if row.sigma is None else f"{row.sigma:g}",
             *(_cell(row.stats.get(key)) for key in titles)] for row in result.rows
            if any(row.stats.get(key) is not None for key in titles)]
    return header, body


def to_markdown(result: Table2Result, config: Table2Config) -> str:
    """GitHub Markdown table plus a line on the counts."""
    header, body = table_cells(result, config)
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    lines += ["| " + " | ".join(cells) + " |" for cells in body]
    return "\n".join(lines) + "\n\n" + counts_sentence(result) + "\n"


def to_latex(result: Table2Result, config: Table2Config) -> str:
    """Render a LaTeX ``tabular`` (booktabs), cells mean and standard error."""
    header, body = table_cells(result, config)

    def tex(cell: str) -> str:
        return cell.replace("+-", "$\\pm$").replace("_", "\\_")

    lines = ["\\begin{tabular}{ll" + "r" * (len(header) - 2) + "}", "\\toprule",
             " & ".join(tex(h) for h in header) + " \\\\", "\\midrule"]
    lines += [" & ".join(tex(c) for c in cells) + " \\\\" for cells in body]
    lines += ["\\bottomrule", "\\end{tabular}", f"% {counts_sentence(result)}"]
    return "\n".join(lines) + "\n"


def counts_sentence(result: Table2Result) -> str:
    """One sentence stating how many agents were read, excluded (and why) and evaluated."""
    c = result.counts
    text = (f"{c.evaluated} agents evaluated of {c.scenes_read} read; "
            f"{c.excluded_no_final_step} excluded: {EXCLUSION_RULE}.")
    if result.with_truth:
        text += (f" Truth columns over the {c.with_truth} agents with re-simulated futures "
                 f"({c.truth_role_mismatch} rows whose futures belong to another agent and "
                 f"{c.truth_no_row} without a futures row left out).")
    return text


def write_table2(
    result: Table2Result, config: Table2Config, out_dir: Path, resolved: dict[str, Any]
) -> list[Path]:
    """Write table2.csv/.json/.md/.tex and config.json atomically; return the paths."""
    from models.training.config_io import to_jsonable
    from rapio.atomic import atomic_write_json, atomic_write_text

    out_dir.mkdir(parents=True, exist_ok=True)
    flat = [row.as_dict() for row in result.rows]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(flat[0]))
    writer.writeheader()
    writer.writerows(flat)
    paths = [out_dir / name for name in
             ("table2.csv", "table2.json", "table2.md", "table2.tex", "config.json")]
    atomic_write_text(paths[0], buffer.getvalue())
    atomic_write_json(paths[1], to_jsonable({
        "columns": column_titles(config, result.with_truth), "rows": flat,
        "counts": result.counts, "exclusion_rule": EXCLUSION_RULE,
        "truth_comparison": result.truth_comparison or None,
    }))
    atomic_write_text(paths[2], to_markdown(result, config))
    atomic_write_text(paths[3], to_latex(result, config))
    atomic_write_json(paths[4], to_jsonable(resolved))
    return paths


EVAL_OUTPUTS: Final[tuple[str, ...]] = (
    "table2.csv", "table2.json", "table2.md", "table2.tex", "config.json",
    "risk_vs_samples.png", "risk_vs_samples.json")
"""Every file `rap eval` may write into its --out folder (the figure only with --plot)."""


def run_table2(
    cvae_dir: Path,
    biaser_dir: Path,
    data: Path | list[Path],
    out_dir: Path,
    config: Table2Config,
    futures_path: Path | None = None,
    device: str | None = None,
    progress: bool = True,
    forecaster: Forecaster | None = None,
) -> tuple[Table2Result, list[Path]]:
    """`rap eval` on WOMD shards: check inputs, load the pair, evaluate, write the files.

    Inputs are checked before anything is loaded or written (a bad --data or --futures
    leaves ``out_dir`` untouched).

    Args:
        cvae_dir: `rap train cvae` folder (womd preset).
        biaser_dir: `rap train biaser` folder trained on that CVAE.
        data: shard folder or files.
        out_dir: where table2.* and config.json (and with --plot risk_vs_samples.png) go.
        config: evaluation settings.
        futures_path: `futures.parquet` of `rap synth` for the truth columns, or None.
        device: torch device, None for CUDA when available.
        progress: progress bars.
        forecaster: an already loaded forecaster (tests); the folders are then only recorded.

    Returns:
        The result and the written paths.
    """
    import pyarrow.parquet as pq

    from models.womd.forecast_api import check_data_source, load_forecaster
    from models.womd.futures_truth import check_futures_match, read_futures
    from preprocess.data.loader import RoleAssignment, iter_batches

    shards = check_data_source(data)
    if out_dir.exists() and not out_dir.is_dir():
        raise FieldError("EvalRequest", "out", f"{out_dir} exists and is not a folder")
    futures = read_futures(futures_path) if futures_path is not None else None
    if futures is not None:
        check_futures_match(futures, shards)  # a file of another set: an error, not no truth
    if forecaster is None:
        forecaster = load_forecaster(cvae_dir, biaser_dir, device=device)
    batches = iter_batches(shards, batch_size=config.batch_size, roles=RoleAssignment.STORED)
    # Batches do not cross shard files (preprocess.data.loader.iter_batches).
    total = sum(-(-pq.ParquetFile(p).metadata.num_rows // config.batch_size) for p in shards)
    result = evaluate_table2(forecaster, batches, config, futures, progress=progress,
                             total_batches=total)
    resolved = {
        "phase": "eval", "family": "womd", "eval": config, "cvae": str(cvae_dir),
        "biaser": str(biaser_dir), "data": [str(p) for p in shards],
        "futures": None if futures_path is None else str(futures_path),
        "futures_resamples": None if futures is None else futures.num_resamples,
        "device": str(forecaster.device), "model_config": getattr(forecaster, "config", None),
        "counts": result.counts, "exclusion_rule": EXCLUSION_RULE,
    }  # fmt: skip
    paths = write_table2(result, config, out_dir, resolved)
    if result.curves is not None:
        from models.womd.plots import plot_risk_vs_samples
        from rapio.atomic import atomic_write_json

        png = out_dir / "risk_vs_samples.png"
        plot_risk_vs_samples(result.curves, png)
        atomic_write_json(png.with_suffix(".json"), result.curves)
        paths += [png, png.with_suffix(".json")]
    from rapio.atomic import remove_stale_outputs

    remove_stale_outputs(out_dir, EVAL_OUTPUTS, paths)  # one run's set, no earlier figure
    return result, paths


def evaluate_request(
    request: Any, batch_size: int = 32, seed: int = 0, device: str | None = None
) -> Any:
    """Run the womd family's `rap eval`: `models.registry.EvalRequest` -> EvalSummary.

    The family's ``FAMILY.evaluate(preset, request)`` delegates here (the pair's checkpoints
    carry their config, so the preset only picked the family). Input errors stay typed:
    `rapio.errors.FieldError` (the Table2Config or request field), `DataSourceError`,
    `SchemaVersionError` (the shards), `FuturesFileError` (the futures file),
    `CheckpointError`, `CorruptShardError`; the CLI names the option of each.

    Args:
        request: the `rap eval` options (cvae, biaser, out, sigmas, data, val_size,
            reference_samples, futures, plot, progress).
        batch_size: scenes per forward pass.
        seed: seed of the latent draws.
        device: torch device, None for CUDA when available.

    Returns:
        `models.registry.EvalSummary` (title, columns, rows, written paths).
    """
    from models.registry import EvalSummary, OptionError, UnsupportedOption

    if request.data is None:
        raise OptionError("--data", "--data: the womd family evaluates on shards; give the "
                                    "shard folder")
    if request.val_size is not None:
        raise UnsupportedOption("--val-size", "womd", "evaluate a smaller shard folder instead")
    batch_size = batch_size if getattr(request, "batch_size", None) is None \
        else request.batch_size
    seed = seed if getattr(request, "seed", None) is None else request.seed
    config = Table2Config(
        sigmas=tuple(request.sigmas) or Table2Config.sigmas,
        reference_samples=request.reference_samples or Table2Config.reference_samples,
        plot=bool(request.plot), batch_size=batch_size, seed=seed,
    )
    result, paths = run_table2(Path(request.cvae), Path(request.biaser), Path(request.data),
                               Path(request.out), config, futures_path=request.futures,
                               device=device, progress=request.progress)
    header, body = table_cells(result, config, BASE_COLUMNS)
    c = result.counts
    title = (f"Table 2 ({c.evaluated} agents; {c.excluded_no_final_step} excluded: no valid "
             "final ground-truth step)")
    more = []
    if result.with_truth:
        truth_header, truth_body = table_cells(result, config, TRUTH_COLUMNS)
        more.append((f"Against the re-simulated truth ({c.with_truth} agents)", truth_header,
                     truth_body))
    notes = [counts_sentence(result)] + [
        f"sigma {sigma}: RAP closer to the truth than the CVAE's MC CVaR: "
        f"{verdict['rap_closer']}; 95% intervals apart: {verdict['intervals_apart']}"
        for sigma, verdict in result.truth_comparison.items()]
    return EvalSummary(title, header[:], body, paths, notes, more)


def evaluate_womd(preset: Any, request: Any) -> Any:
    """Evaluate for the womd family's `FAMILY.evaluate(preset, request)` (family.py).

    The pair's checkpoints carry the model config; of the preset only ``torch_threads`` is
    used here (CPU threads of the evaluation).

    Args:
        preset: the resolved `WomdPreset` named by --preset.
        request: `models.registry.EvalRequest`.

    Returns:
        `models.registry.EvalSummary`.
    """
    threads = getattr(preset, "torch_threads", None)
    if threads is not None:
        torch.set_num_threads(int(threads))
    return evaluate_request(request)
