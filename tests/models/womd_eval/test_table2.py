"""Table 2 on a deterministic stub forecaster: every cell has a closed form (see stub.py)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from models.womd.futures_truth import read_futures
from models.womd.table2 import (
    MODEL_CV,
    MODEL_CVAE,
    MODEL_RAP,
    MODEL_TRUTH,
    Table2Config,
    Table2Result,
    evaluate_table2,
    select,
    write_table2,
)
from tests.models.womd_eval.stub import StubForecaster, make_batch, write_futures_file

SIGMAS = (0.0, 0.5, 1.0)
# CVaR_sigma of the unbiased costs 1..256: the mean of the top (1 - sigma) share.
REFERENCE = {0.0: 128.5, 0.5: 192.5, 1.0: 256.0}
TRUE_CVAR = {0.0: 3.0, 0.5: 5.0, 1.0: 6.0}  # futures costs 0, 2, 4, 6
MC_CVAR_4 = {0.0: 2.5, 0.5: 3.5, 1.0: 4.0}  # unbiased costs 1, 2, 3, 4


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Table2Result, StubForecaster]:
    batch = make_batch(5, invalid_final=(1, 3))
    path = tmp_path_factory.mktemp("t2") / "futures.parquet"
    write_futures_file(path, batch, [0.0, 2.0, 4.0, 6.0], skip=(0,), wrong_track=(2,))
    halves = [select(batch, np.arange(5) < 3), select(batch, np.arange(5) >= 3)]
    stub = StubForecaster()
    config = Table2Config(sigmas=SIGMAS, plot=True, curve_max_samples=8, batch_size=3)
    return evaluate_table2(stub, halves, config, read_futures(path), progress=False), stub


def _row(result: Table2Result, model: str, sigma: float | None = None):  # type: ignore[no-untyped-def]
    return next(r for r in result.rows if r.model == model and r.sigma == sigma)


def test_counts_and_exclusion(evaluated: tuple[Table2Result, StubForecaster]) -> None:
    result, stub = evaluated
    c = result.counts
    assert (c.scenes_read, c.excluded_no_final_step, c.evaluated) == (5, 2, 3)
    # Evaluated rows 0, 2, 4: 0 has no futures row, 2's futures are for another agent.
    assert (c.with_truth, c.truth_no_row, c.truth_role_mismatch) == (1, 1, 1)
    assert stub.encode_calls == 2  # once per batch, whatever the number of draws
    models = [r.model for r in result.rows]
    assert models == [MODEL_CV, MODEL_CVAE] + [MODEL_RAP] * 3 + [MODEL_TRUTH]


def test_truth_row(evaluated: tuple[Table2Result, StubForecaster]) -> None:
    """The simulator as a forecaster: futures are the truth shifted by 0, 2, 4 and 6 m."""
    result, _ = evaluated
    truth = _row(result, MODEL_TRUTH)
    assert truth.stats["min_fde"].mean == pytest.approx(0.0, abs=1e-4)
    assert truth.stats["fde"].mean == pytest.approx(3.0, abs=1e-4)
    assert truth.stats["fde"].n == 1  # the one evaluated agent with its own futures
    assert truth.stats["risk_error"] is None and truth.stats["true_cvar"] is None


def test_displacement_columns(evaluated: tuple[Table2Result, StubForecaster]) -> None:
    result, _ = evaluated
    cv = _row(result, MODEL_CV)
    assert cv.stats["min_fde"].mean == pytest.approx(0.0, abs=1e-4)  # exact straight line
    assert cv.stats["risk_error"] is None
    cvae = _row(result, MODEL_CVAE)
    assert cvae.stats["min_fde"].mean == pytest.approx(1.0)
    assert cvae.stats["fde"].mean == pytest.approx(8.5)  # mean of 1..16
    assert cvae.stats["min_fde"].n == 3 and cvae.stats["min_fde"].stderr == 0.0
    for sigma in SIGMAS:
        scale = 1.0 + 100.0 * sigma
        rap = _row(result, MODEL_RAP, sigma)
        assert rap.stats["min_fde"].mean == pytest.approx(scale)
        assert rap.stats["fde"].mean == pytest.approx(8.5 * scale)


@pytest.mark.parametrize("sigma", SIGMAS, ids=["sigma0", "sigma0.5", "sigma1"])
def test_risk_columns(evaluated: tuple[Table2Result, StubForecaster], sigma: float) -> None:
    result, _ = evaluated
    rap = _row(result, MODEL_RAP, sigma)
    biased_mean = 2.5 * (1.0 + 100.0 * sigma)
    assert rap.stats["risk_error"].mean == pytest.approx(biased_mean - REFERENCE[sigma])
    assert rap.stats["risk_abs_error"].mean == pytest.approx(abs(biased_mean - REFERENCE[sigma]))
    assert rap.stats["true_cvar"].mean == pytest.approx(TRUE_CVAR[sigma])
    assert rap.stats["true_cvar"].n == 1
    assert rap.stats["rap_true_error"].mean == pytest.approx(biased_mean - TRUE_CVAR[sigma])
    assert rap.stats["cvae_true_error"].mean == pytest.approx(MC_CVAR_4[sigma] - TRUE_CVAR[sigma])
    # The 256-sample reference against the truth, on the one agent with futures.
    assert rap.stats["reference_true_error"].mean == pytest.approx(REFERENCE[sigma]
                                                                   - TRUE_CVAR[sigma])
    assert rap.stats["reference_true_abs_error"].n == 1
    verdict = result.truth_comparison[f"{sigma:g}"]
    assert verdict["rap_closer"] is (abs(biased_mean - TRUE_CVAR[sigma])
                                     < abs(MC_CVAR_4[sigma] - TRUE_CVAR[sigma]))


def test_curves(evaluated: tuple[Table2Result, StubForecaster]) -> None:
    result, _ = evaluated
    assert result.curves is not None
    assert result.curves["counts"] == [1, 2, 4, 8] and result.curves["n_scenes"] == 3
    rap = result.curves["sigmas"]["0.5"]["biased (RAP)"]["mean"]
    # Mean of the first n biased costs 51 * (1..n) minus 192.5.
    assert rap == pytest.approx([51 * (n + 1) / 2 - 192.5 for n in (1, 2, 4, 8)])


def test_files(evaluated: tuple[Table2Result, StubForecaster], tmp_path: Path) -> None:
    result, _ = evaluated
    config = Table2Config(sigmas=SIGMAS)
    paths = write_table2(result, config, tmp_path, {"phase": "eval", "eval": config})
    assert [p.name for p in paths] == ["table2.csv", "table2.json", "table2.md", "table2.tex",
                                       "config.json"]
    with open(tmp_path / "table2.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6
    for key in ("min_fde_mean", "fde_stderr", "risk_error_ci95_lo", "true_cvar_mean",
                "cvae_true_abs_error_ci95_hi"):
        assert key in rows[0]
    payload = json.loads((tmp_path / "table2.json").read_text())
    assert list(payload["columns"].values())[:4] == [
        "minFDE(16)", "FDE(1)", "risk error(4)", "risk abs error(4)"]
    assert "true CVaR" in payload["columns"].values()
    assert payload["counts"]["excluded_no_final_step"] == 2
    for row in payload["rows"]:
        for key, value in row.items():
            if key.endswith("_mean") and value is not None:
                assert math.isfinite(value), key
    md = (tmp_path / "table2.md").read_text()
    assert md.count("\n| RAP |") == 3 and "2 excluded" in md
    tex = (tmp_path / "table2.tex").read_text()
    assert "\\begin{tabular}" in tex and "$\\pm$" in tex and "\\bottomrule" in tex
    assert json.loads((tmp_path / "config.json").read_text())["eval"]["sigmas"] == list(SIGMAS)


def test_config_rejects_bad_sigma() -> None:
    from rapio.errors import FieldError

    with pytest.raises(FieldError, match=r"Table2Config\.sigmas") as info:
        Table2Config(sigmas=(0.5, 1.5))
    assert info.value.field == "sigmas"
    with pytest.raises(FieldError, match="reference_samples") as info:
        Table2Config(reference_samples=0)
    assert info.value.field == "reference_samples"


def test_needs_biaser() -> None:
    from rapio.errors import FieldError

    with pytest.raises(FieldError, match="biased encoder") as info:
        evaluate_table2(StubForecaster(has_biaser=False), [make_batch(1)], Table2Config(),
                        progress=False)
    assert info.value.field == "biaser"


def test_all_excluded_is_an_error() -> None:
    with pytest.raises(ValueError, match="no agent to evaluate"):
        evaluate_table2(StubForecaster(), [make_batch(2, invalid_final=(0, 1))], Table2Config(),
                        progress=False)


def test_energy_columns(evaluated: tuple[Table2Result, StubForecaster]) -> None:
    """Stub samples are the truth shifted by 1..16 m at every step, the futures by 0, 2, 4, 6."""
    result, _ = evaluated
    within_16 = 1360 / 240  # mean |i - j| over the ordered pairs i != j of 1..16
    cvae = _row(result, MODEL_CVAE)
    for key in ("energy_score", "energy_score_final"):
        assert cvae.stats[key].mean == pytest.approx(8.5 - within_16 / 2)
        assert _row(result, MODEL_CV).stats[key].mean == pytest.approx(0.0, abs=1e-4)
    cross = sum(abs(s - f) for s in range(1, 17) for f in (0, 2, 4, 6)) / 64
    expected = 2 * cross - within_16 - 40 / 12
    assert cvae.stats["energy_distance"].mean == pytest.approx(expected)
    assert cvae.stats["energy_distance_final"].mean == pytest.approx(expected)
    assert cvae.stats["energy_distance"].n == 1
    truth = _row(result, MODEL_TRUTH)
    # split halves {0, 2} and {4, 6}: 2 * 4 - 2 - 2
    assert truth.stats["energy_distance"].mean == pytest.approx(4.0)
    # its 4 futures against the recorded one: mean 3, spread 40 / 12
    assert truth.stats["energy_score"].mean == pytest.approx(3.0 - 20 / 12)
    assert _row(result, MODEL_RAP, 0.0).stats["energy_distance"] is None
