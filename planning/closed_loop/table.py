"""The closed-loop table: rows like the paper's Table 1, run on synth scenes, written out.

`run_closed_loop` runs every row on the same episodes (the first N scenes of a synth folder,
or of a seed), batch by batch, and writes `<name>.csv / .json / .md / .tex`, the resolved
configuration with the checkpoints' fingerprints (`<name>.config.json`) and a figure of one
episode at a few replanning steps (`<name>-episode.png`).

Per row and per family: mean and 95% interval (normal approximation, 1.96 standard errors
over the episodes) of every metric of `planning.closed_loop.metrics`; the time to clear over
the episodes with a crossing that the ego cleared, with that count.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numpy as np

from planning.cem import PlannerKind
from planning.closed_loop.episode import (
    Behaviour,
    ClosedLoopConfig,
    EpisodeResult,
    LoopPredictor,
    LoopRow,
    run_batch,
)
from planning.closed_loop.forecast import (
    ForecastSource,
    LearnedForecasts,
    MissingFuturesError,
    OracleForecasts,
)
from planning.closed_loop.scenes import (
    EpisodeScene,
    check_families,
    fresh_streams,
    load_episode_scenes,
)
from rapio.atomic import atomic_write_text

if TYPE_CHECKING:
    from planning.closed_loop.pool import SourceSpec

TABLE_SIGMA: Final[float] = 0.95
"""Risk level of the default rows (the paper's Table 1)."""


def default_rows(sigma: float = TABLE_SIGMA, samples: Sequence[int] = (1, 16)) -> list[LoopRow]:
    """Return the rows, nominal then shifted: CVAE risk-neutral and CVaR, RAP, oracle, route."""
    rows: list[LoopRow] = []
    for behaviour in (Behaviour.NOMINAL, Behaviour.SHIFTED):
        for n in samples:
            rows.append(LoopRow(LoopPredictor.CVAE, n, PlannerKind.RISK_NEUTRAL, None, behaviour))
        for n in samples:
            rows.append(
                LoopRow(LoopPredictor.CVAE, n, PlannerKind.RISK_SENSITIVE, sigma, behaviour)
            )
        for n in samples:
            rows.append(LoopRow(LoopPredictor.RAP, n, PlannerKind.RISK_NEUTRAL, sigma, behaviour))
        rows.append(
            LoopRow(LoopPredictor.ORACLE, max(samples), PlannerKind.RISK_NEUTRAL, None, behaviour)
        )
        rows.append(LoopRow(LoopPredictor.ROUTE, 1, PlannerKind.REFERENCE, None, behaviour))
    return rows


class ScenesSourceError(ValueError):
    """A synth folder that cannot serve the episodes (message names the path)."""


@dataclass(frozen=True)
class EpisodeSet:
    """Which scenes the episodes are.

    Attributes:
        seed: the synth seed.
        indices: scene indices (families cycled as in the generator).
        families: the generator's family cycle.
        futures_path: futures.parquet of those scenes, or None.
        source: where they come from (a folder, or "seed").
    """

    seed: int
    indices: tuple[int, ...]
    families: tuple[str, ...]
    futures_path: Path | None
    source: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dictionary."""
        return {
            "seed": self.seed,
            "first_index": self.indices[0] if self.indices else None,
            "episodes": len(self.indices),
            "families": list(self.families),
            "futures": None if self.futures_path is None else str(self.futures_path),
            "source": self.source,
        }


def episodes_from_folder(
    folder: Path, episodes: int, families: Sequence[str] | None = None
) -> EpisodeSet:
    """Select the first `episodes` scenes of a `rap synth generate` folder (of `families` only).

    Raises:
        ScenesSourceError: no synth_config.json / scenes.parquet, or too few scenes.
        UnknownFamilyError: a family synth does not have.
    """
    from synth.generate import CONFIG_NAME, FUTURES_NAME

    cfg_path = folder / CONFIG_NAME
    if not cfg_path.is_file():
        raise ScenesSourceError(f"--scenes {folder}: no {CONFIG_NAME} (not a `rap synth` folder)")
    try:
        cfg = json.loads(cfg_path.read_text())
        seed, start, count = int(cfg["seed"]), int(cfg["start"]), int(cfg["scenes"])
        cycle = tuple(str(f) for f in cfg["families"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ScenesSourceError(f"--scenes {cfg_path}: unreadable synth config ({exc})") from exc
    check_families(cycle)
    wanted = check_families(families) if families else cycle
    indices = [i for i in range(start, start + count) if cycle[i % len(cycle)] in wanted]
    if len(indices) < episodes:
        raise ScenesSourceError(
            f"--episodes {episodes}: {folder} holds {len(indices)} scenes of the chosen families"
        )
    fut = folder / FUTURES_NAME
    return EpisodeSet(
        seed, tuple(indices[:episodes]), cycle, fut if fut.is_file() else None, str(folder)
    )


def episodes_from_seed(
    seed: int, start: int, episodes: int, families: Sequence[str] | None = None
) -> EpisodeSet:
    """Scenes start.. of a seed, cycling through `families` (all five by default)."""
    from synth.families import FAMILIES

    cycle = check_families(families) if families else tuple(FAMILIES)
    return EpisodeSet(seed, tuple(range(start, start + episodes)), cycle, None, "seed")


def fresh_scene(scene: EpisodeScene, seed: int) -> EpisodeScene:
    """Return the scene with a fresh plan and streams (each run uses its own)."""
    plan, streams = fresh_streams(seed, scene.index, scene.family)
    return replace(scene, plan=plan, streams=streams)


def _stats(values: np.ndarray) -> tuple[float, float, int]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return float("nan"), float("nan"), 0
    mean = float(v.mean())
    ci = 1.96 * float(v.std(ddof=1)) / math.sqrt(v.size) if v.size > 1 else float("nan")
    return mean, ci, int(v.size)


METRICS: Final[tuple[str, ...]] = (
    "collision",
    "collision_any",
    "ttc_cost",
    "min_distance_m",
    "progress",
    "time_to_clear_s",
    "peak_decel_mps2",
    "peak_jerk_mps3",
    "plan_time_ms",
    "forecast_time_ms",
)


def summarise(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """Mean, 95% interval and count of every metric over episodes."""
    out: dict[str, Any] = {"episodes": len(results)}
    for name in METRICS:
        if name == "plan_time_ms":
            vals = np.array([1e3 * r.plan_time_s for r in results])
        elif name == "forecast_time_ms":
            vals = np.array([1e3 * r.forecast_time_s for r in results])
        else:
            vals = np.array([getattr(r.metrics, name) for r in results], dtype=np.float64)
        mean, ci, n = _stats(vals)
        out[name] = mean
        out[f"{name}_ci95"] = ci
        if name == "time_to_clear_s":
            out["cleared"] = n
    out["regapped"] = int(sum(r.regapped for r in results))
    return out


def summarise_row(row: LoopRow, results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """Summarise a row, with a per-family breakdown."""
    s = {**row.to_dict(), "row": row.label(), **summarise(results)}
    fams: dict[str, list[EpisodeResult]] = {}
    for r in results:
        fams.setdefault(r.scene.family, []).append(r)
    s["families"] = {f: summarise(rs) for f, rs in sorted(fams.items())}
    s[EPISODES_KEY] = episode_records(results)
    return s


EPISODES_KEY: Final[str] = "per_episode"
"""Key of a row summary's per-episode records (written to `<name>-episodes.csv` only)."""
EPISODE_FIELDS: Final[tuple[str, ...]] = (
    "collision", "collision_any", "ttc_cost", "min_distance_m", "progress", "time_to_clear_s",
    "peak_decel_mps2", "peak_jerk_mps3",
)  # fmt: skip


def episode_records(results: Sequence[EpisodeResult]) -> list[dict[str, Any]]:
    """One dict per episode: its scene index, family, decision and metrics."""
    out = []
    for r in results:
        m = r.metrics.to_dict()
        out.append(
            {"index": r.scene.index, "family": r.scene.family, "decision": r.decision,
             "regapped": int(r.regapped), **{k: m[k] for k in EPISODE_FIELDS},
             "plan_time_ms": 1e3 * r.plan_time_s}
        )  # fmt: skip
    return out


PAIRED_METRICS: Final[tuple[str, ...]] = ("collision", "ttc_cost", "progress")


def paired_difference(
    a: Sequence[dict[str, Any]], b: Sequence[dict[str, Any]], metric: str
) -> dict[str, Any]:
    """Mean and 95% interval of a - b over the episodes both rows ran (matched by index).

    Every row meets the same humans on the same scenes (common random numbers), so the
    per-episode difference removes the scenes' own spread (e.g. the all-way stops where
    nothing happens in any row). Per family too.
    """
    by_b = {int(r["index"]): r for r in b}
    pairs = [(r, by_b[int(r["index"])]) for r in a if int(r["index"]) in by_b]

    def stats(ps: list[tuple[dict[str, Any], dict[str, Any]]]) -> dict[str, Any]:
        d = np.array([float(x[metric]) - float(y[metric]) for x, y in ps], dtype=np.float64)
        mean, ci, n = _stats(d)
        return {"mean": mean, "ci95": ci, "episodes": n}

    out = stats(pairs)
    fams: dict[str, list[tuple[dict[str, Any], dict[str, Any]]]] = {}
    for x, y in pairs:
        fams.setdefault(str(x["family"]), []).append((x, y))
    out["families"] = {f: stats(ps) for f, ps in sorted(fams.items())}
    return out


def paired_section(summaries: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """RAP @1 risk-neutral against every other row of its behaviour, paired by episode."""
    out = []
    for s in summaries:
        if not (s["predictor"] == "rap" and s["n_samples"] == 1 and EPISODES_KEY in s):
            continue
        for o in summaries:
            if o is s or o["behaviour"] != s["behaviour"] or EPISODES_KEY not in o:
                continue
            if o.get("same_as"):
                continue
            out.append(
                {"row": s["row"], "against": o["row"],
                 **{m: paired_difference(s[EPISODES_KEY], o[EPISODES_KEY], m)
                    for m in PAIRED_METRICS}}
            )  # fmt: skip
    return out


def paired_markdown(paired: Sequence[dict[str, Any]]) -> str:
    """Markdown of `paired_section`: mean difference +- 95% interval, overall and per family."""
    if not paired:
        return ""
    fams = sorted({f for p in paired for f in p["collision"]["families"]})
    head = ["row - against", "metric", "all"] + fams
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def cell(d: dict[str, Any], digits: int = 3) -> str:
        if not math.isfinite(d["mean"]):
            return "-"
        ci = d["ci95"]
        return f"{d['mean']:+.{digits}f} +- {ci:.{digits}f}" if math.isfinite(ci) else (
            f"{d['mean']:+.{digits}f}"
        )

    for p in paired:
        for m in PAIRED_METRICS:
            d = p[m]
            cells = [f"{p['row']} - {p['against']}", m, cell(d)]
            cells += [cell(d["families"][f]) if f in d["families"] else "-" for f in fams]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def read_episodes_csv(path: Path) -> dict[str, list[dict[str, Any]]]:
    """Per-episode records of `<name>-episodes.csv`, by row label (numbers as floats).

    Raises:
        ScenesSourceError: a file that is missing or lacks the columns (names the file).
    """
    if not path.is_file():
        raise ScenesSourceError(f"{path}: no such episodes file")
    out: dict[str, list[dict[str, Any]]] = {}
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = {"row", "index", "family", *PAIRED_METRICS} - set(reader.fieldnames or [])
        if missing:
            raise ScenesSourceError(f"{path}: not an episodes file (no {sorted(missing)})")
        for rec in reader:
            row = rec.pop("row")
            fam = rec.pop("family")
            vals = {k: float(v) if v not in ("", None) else float("nan") for k, v in rec.items()}
            out.setdefault(row, []).append({**vals, "family": fam})
    return out


def episodes_csv(summaries: Sequence[dict[str, Any]]) -> str:
    """CSV: one line per row and episode (the per-episode records)."""
    keys = ["row", "index", "family", "decision", "regapped", *EPISODE_FIELDS, "plan_time_ms"]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore")
    w.writeheader()
    for s in summaries:
        for r in s.get(EPISODES_KEY, []):
            w.writerow({"row": s["row"], **r})
    return buf.getvalue()


LearnedFactory = Callable[[float | None], ForecastSource]


def _source(
    row: LoopRow,
    learned: LearnedFactory | None,
    oracle: OracleForecasts | None,
) -> ForecastSource | None:
    if row.predictor is LoopPredictor.ROUTE:
        return None
    if row.predictor is LoopPredictor.ORACLE:
        if oracle is None:
            raise MissingFuturesError(
                f"row {row.label()}: the oracle needs the scenes' futures.parquet "
                "(a `rap synth generate --resample K` folder as --scenes)"
            )
        return oracle
    if learned is None:
        raise ValueError(f"row {row.label()}: no trained forecaster given (--cvae / --biaser)")
    return learned(row.predictor_sigma)


def run_rows(
    rows: Sequence[LoopRow],
    episodes: EpisodeSet,
    config: ClosedLoopConfig,
    learned: LearnedFactory | None,
    oracle: OracleForecasts | None,
    on_episodes: Callable[[int], None] | None = None,
    figure_row: LoopRow | None = None,
    workers: int = 1,
    spec: SourceSpec | None = None,
) -> tuple[list[dict[str, Any]], list[EpisodeResult]]:
    """Run every row on the same episodes.

    With `workers` > 1 the (row, batch) jobs run in that many processes, which load the
    forecasts from `spec` (`planning.closed_loop.pool`); each batch has the seed of its
    index either way, so the numbers are the same whatever the worker count.

    Returns:
        Row summaries, and the first batch of `figure_row` with its replanning steps kept.
        A row that plans exactly as an earlier one (`same_planner_key`) reuses its episodes
        and says so (`same_as`).
    """
    if workers < 1:
        raise ValueError(f"workers: must be >= 1, got {workers}")
    base = load_episode_scenes(episodes.seed, list(episodes.indices), list(episodes.families))
    if oracle is not None and any(r.predictor is LoopPredictor.ORACLE for r in rows):
        oracle.check(base)
    sources = [_source(r, learned, oracle) for r in rows]  # every row checked before running
    bs = config.batch_scenes
    starts = list(range(0, len(base), bs))
    firsts: dict[tuple[Any, ...], int] = {}
    for i, row in enumerate(rows):
        firsts.setdefault(same_planner_key(row), i)
    distinct = sorted(set(firsts.values()))
    results: dict[int, list[list[EpisodeResult]]] = {i: [[] for _ in starts] for i in distinct}

    def keep(i: int, b: int) -> bool:
        return figure_row is not None and rows[i] == figure_row and b == 0

    if workers > 1:
        from planning.closed_loop.pool import BatchJob, run_jobs

        if spec is None:
            raise ValueError("workers > 1 need the forecasts' paths (a SourceSpec)")
        jobs = [
            BatchJob(rows[i], episodes.seed, tuple(episodes.indices[lo : lo + bs]),
                     tuple(episodes.families), b, keep(i, b))
            for i in distinct for b, lo in enumerate(starts)
        ]  # fmt: skip
        where = [(i, b) for i in distinct for b in range(len(starts))]

        def done(key: int, out: list[EpisodeResult]) -> None:
            i, b = where[key]
            lo = starts[b]
            results[i][b] = [replace(r, scene=base[lo + j]) for j, r in enumerate(out)]
            if on_episodes is not None:
                on_episodes(len(out))

        run_jobs(jobs, config, spec, workers, done)
    else:
        for i in distinct:
            for b, lo in enumerate(starts):
                batch = [fresh_scene(s, episodes.seed) for s in base[lo : lo + bs]]
                seed = config.seed * 1_000_003 + b
                results[i][b] = run_batch(batch, rows[i], sources[i], config, seed, keep(i, b))
                if on_episodes is not None:
                    on_episodes(len(batch))
    summaries = []
    kept: list[EpisodeResult] = []
    for i, row in enumerate(rows):
        first = firsts[same_planner_key(row)]
        flat = [r for part in results[first] for r in part]
        if figure_row is not None and row == figure_row and first == i:
            kept = results[i][0]
        if first != i:  # the same planner on the same episodes and seeds: the same numbers
            summaries.append({**summarise_row(row, flat), "same_as": rows[first].label()})
            if on_episodes is not None:
                on_episodes(len(base))
            continue
        summaries.append(summarise_row(row, flat))
    return summaries, kept


def same_planner_key(row: LoopRow) -> tuple[Any, ...]:
    """Rows with equal keys plan identically: CVaR of one sample is that sample's cost.

    (`models.risk.compute_risk` of a single sample returns it at every sigma, tested), so a
    risk-sensitive row with one sample is the risk-neutral row with one sample.
    """
    planner = row.planner
    if row.n_samples == 1 and planner is PlannerKind.RISK_SENSITIVE:
        planner = PlannerKind.RISK_NEUTRAL
    sigma = row.planner_sigma if planner is PlannerKind.RISK_SENSITIVE else None
    return (row.predictor, row.n_samples, planner, row.predictor_sigma, sigma, row.behaviour)


# Output ------------------------------------------------------------------------------------

TABLE_COLUMNS: Final[list[tuple[str, str, int]]] = [
    ("collision", "collision rate", 3),
    ("collision_any", "any collision", 3),
    ("ttc_cost", "TTC cost", 3),
    ("min_distance_m", "min dist (m)", 2),
    ("progress", "progress", 2),
    ("time_to_clear_s", "time to clear (s)", 2),
    ("peak_decel_mps2", "peak decel (m/s2)", 2),
    ("peak_jerk_mps3", "peak jerk (m/s3)", 1),
    ("plan_time_ms", "plan ms/step", 1),
    ("forecast_time_ms", "of which forecast", 1),
]


def _cell(s: dict[str, Any], key: str, digits: int, pm: str = " +- ") -> str:
    mean, ci = s.get(key), s.get(f"{key}_ci95")
    if mean is None or not math.isfinite(mean):
        return "-"
    text = f"{mean:.{digits}f}"
    if ci is not None and math.isfinite(ci):
        text += f"{pm}{ci:.{digits}f}"
    return text


def markdown(summaries: Sequence[dict[str, Any]], families: bool = True) -> str:
    """Markdown table of the rows (and one per family)."""
    head = ["row", "episodes"] + [c[1] for c in TABLE_COLUMNS]

    def table(rows: list[tuple[str, dict[str, Any]]]) -> str:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for label, s in rows:
            cells = [label, str(s["episodes"])] + [_cell(s, k, d) for k, _, d in TABLE_COLUMNS]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    text = table([(s["row"], s) for s in summaries])
    if families:
        names = sorted({f for s in summaries for f in s["families"]})
        for fam in names:
            text += f"\n## {fam}\n\n" + table(
                [(s["row"], s["families"][fam]) for s in summaries if fam in s["families"]]
            )
    return text


def latex(summaries: Sequence[dict[str, Any]]) -> str:
    """LaTeX tabular of the rows (booktabs)."""
    head = ["row", "n"] + [c[1].replace("%", r"\%") for c in TABLE_COLUMNS]
    lines = [
        r"\begin{tabular}{l" + "r" * (len(head) - 1) + "}",
        r"\toprule",
        " & ".join(head) + r" \\",
        r"\midrule",
    ]
    for s in summaries:
        cells = [s["row"].replace("_", r"\_"), str(s["episodes"])]
        cells += [_cell(s, k, d, r" $\pm$ ") for k, _, d in TABLE_COLUMNS]
        lines.append(" & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", ""]
    return "\n".join(lines)


def csv_text(summaries: Sequence[dict[str, Any]]) -> str:
    """CSV: one line per row and per (row, family)."""
    keys = ["row", "family", "predictor", "n_samples", "planner", "sigma", "behaviour",
            "episodes", "cleared", "regapped"]  # fmt: skip
    for name in METRICS:
        keys += [name, f"{name}_ci95"]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore")
    w.writeheader()
    for s in summaries:
        w.writerow({**s, "family": "all"})
        for fam, fs in s["families"].items():
            w.writerow({**{k: s[k] for k in keys[:7] if k in s}, **fs, "family": fam})
    return buf.getvalue()


def write_tables(
    out_dir: Path, name: str, summaries: Sequence[dict[str, Any]], config: dict[str, Any]
) -> list[Path]:
    """Write `<name>.csv/.json/.md/.tex` and `<name>.config.json`, each atomically."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paired = paired_section(summaries)
    rows = [{k: v for k, v in s.items() if k != EPISODES_KEY} for s in summaries]
    md = "# Closed-loop planning on synth scenes\n\n" + markdown(rows)
    if paired:
        md += (
            "\n## Paired differences (same episodes, mean +- 95% interval)\n\n"
            + paired_markdown(paired)
        )
    files = {
        f"{name}.csv": csv_text(rows),
        f"{name}-episodes.csv": episodes_csv(summaries),
        f"{name}.json": json.dumps(
            {"rows": rows, "paired": paired, "config": config}, indent=2
        ) + "\n",
        f"{name}.md": md,
        f"{name}.tex": latex(rows),
        f"{name}.config.json": json.dumps(config, indent=2) + "\n",
    }
    paths = []
    for fname, text in files.items():
        atomic_write_text(out_dir / fname, text)
        paths.append(out_dir / fname)
    return paths


def learned_factory(
    cvae_dir: Path | None, biaser_dir: Path | None, device: str | None = "cpu"
) -> LearnedFactory | None:
    """Forecast sources of the CVAE / RAP rows from one loaded pair, or None without one.

    Raises:
        CheckpointError: a folder that is not a trained WOMD run (a didactic one, say).
    """
    if cvae_dir is None:
        return None
    from models.womd.forecast_api import load_forecaster

    forecaster = load_forecaster(cvae_dir, biaser_dir, device=device)

    def make(sigma: float | None) -> ForecastSource:
        if sigma is not None and not forecaster.has_biaser:
            raise ValueError("RAP rows need a trained biased encoder: give --biaser")
        return LearnedForecasts(forecaster, sigma)

    return make
