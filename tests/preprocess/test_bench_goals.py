"""`rap bench preprocess`: the goals it checks and the extrapolation it prints (known answers)."""

import io

import pytest
from rich.console import Console

from preprocess.bench import (
    RATIO_GOALS,
    BenchTotals,
    FileBench,
    check_goals,
    extrapolated_hours,
    render_bench,
)
from preprocess.config import PairMode


def test_ratio_bounds_per_pair_mode():
    assert RATIO_GOALS == {PairMode.SDC: 8.0, PairMode.INTERACTIVE: 5.0}


@pytest.mark.parametrize(
    ("pairs", "e2e_ms", "met"),
    [
        (PairMode.SDC, 8.0, True),  # exactly 8x the 1 ms parse
        (PairMode.SDC, 8.01, False),
        (PairMode.INTERACTIVE, 5.0, True),
        (PairMode.INTERACTIVE, 6.0, False),  # 6x: met for sdc, not for interactive
    ],
    ids=["sdc-at-bound", "sdc-over", "interactive-at-bound", "interactive-over"],
)
def test_ratio_goal_met_only_within_the_mode_bound(pairs, e2e_ms, met):
    checks = check_goals(BenchTotals(3, 1.0, e2e_ms), pairs, kb_per_sample=50.0)
    ratio = checks[1]
    assert ratio.bound == RATIO_GOALS[pairs]
    assert ratio.value == pytest.approx(e2e_ms)
    assert ratio.met is met
    assert ratio.line().endswith(": met" if met else ": NOT met")


def test_time_and_size_goals():
    checks = check_goals(BenchTotals(3, 2.0, 16.0), PairMode.SDC, kb_per_sample=100.5)
    time_goal, ratio, size = checks
    assert (time_goal.bound, time_goal.met) == (15.0, False)
    assert (ratio.value, ratio.met) == (8.0, True)
    assert (size.bound, size.met) == (100.0, False)
    assert len(check_goals(BenchTotals(3, 2.0, 10.0), PairMode.SDC, None)) == 2


def test_nan_ratio_meets_nothing():
    (_, ratio) = check_goals(BenchTotals(0, 0.0, 1.0), PairMode.SDC, None)
    assert not ratio.met


def test_extrapolation_known_answer():
    # 36 ms x 1000 scenarios = 36 s of CPU, over 10 cores 3.6 s = 0.001 h.
    assert extrapolated_hours(36.0, scenarios=1000, cores=10) == pytest.approx(0.001)
    # WOMD training split on 16 cores: 486 995 x 10 ms / 16 = 304.37 s.
    assert extrapolated_hours(10.0) * 3600 == pytest.approx(304.371875)
    with pytest.raises(ValueError, match="cores"):
        extrapolated_hours(1.0, cores=0)


def test_render_prints_both_bounds_and_verdicts():
    result = FileBench(
        path="x.tfrecord", format="scenario", records=2, samples=6, parse_ms=2.0,
        end_to_end_ms=14.0, decode_ms=5.0, build_ms=4.0, write_ms=3.0, shard_bytes=300_000,
        data_bytes=280_000, data_bytes_no_bss=290_000, size_samples=6,
        end_to_end_runs_ms=[14.0], read_ms=0.5, pairs="sdc",
    )  # fmt: skip
    out = io.StringIO()
    render_bench([result], Console(file=out, width=120))
    text = out.getvalue()
    assert "ratio goals: <= 8x with --pairs sdc, <= 5x with --pairs interactive" in text
    assert "end to end / parse, --pairs sdc: 7.00x (goal <= 8x): met" in text
    assert "end to end per scenario, one core: 14.00 ms (goal <= 15 ms): met" in text
    assert "shard size per sample: 50.00 KB (goal <= 100 KB): met" in text
    # 486 995 x 14 ms = 1.894 CPU hours, 7.1 min on 16 cores.
    assert "1.89 CPU hours: 7.1 min on 16 cores" in text
