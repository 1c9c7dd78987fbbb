"""Closed-loop batches in worker processes: the same numbers whatever the worker count."""

from __future__ import annotations

from pathlib import Path

import pytest

from planning.closed_loop.episode import ClosedLoopConfig, LoopRow
from planning.closed_loop.forecast import OracleForecasts
from planning.closed_loop.planner import RoutePlannerConfig
from planning.closed_loop.pool import SourceSpec
from planning.closed_loop.table import EPISODES_KEY, episodes_from_folder, run_rows

CONFIG = ClosedLoopConfig(
    planner=RoutePlannerConfig(max_others=1), episode_steps=15, batch_scenes=2, seed=4
)
ROWS = [
    LoopRow.parse("oracle,3,risk-sensitive,0.9,shifted"),
    LoopRow.parse("route,1,reference,-,nominal"),
    LoopRow.parse("oracle,1,risk-sensitive,0.9,shifted"),  # a copy of the next one's plans
    LoopRow.parse("oracle,1,risk-neutral,-,shifted"),
]


@pytest.fixture(scope="module")
def synth_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Five synth scenes with 4 re-simulated futures each (the oracle's)."""
    from synth.generate import SynthConfig, run_generate

    out = tmp_path_factory.mktemp("pool_synth") / "val"
    run_generate(SynthConfig(scenes=5, seed=0, start=0, resample=4), out, show_progress=False)
    return out


def _records(summaries: list[dict]) -> list[list[str]]:  # type: ignore[type-arg]
    """Every episode's metrics but its time, as text (NaN equals NaN there, bits kept)."""
    return [
        [repr({k: v for k, v in r.items() if k != "plan_time_ms"}) for r in s[EPISODES_KEY]]
        for s in summaries
    ]


@pytest.mark.slow  # about 15 s: two spawned workers start (torch imports) and the rows run twice
def test_two_workers_give_the_numbers_of_one_process(synth_dir: Path) -> None:
    from preprocess.shards.futures import read_futures

    episodes = episodes_from_folder(synth_dir, 5)
    assert episodes.futures_path is not None
    oracle = OracleForecasts(read_futures(episodes.futures_path))
    spec = SourceSpec(None, None, episodes.futures_path)
    ticks: list[int] = []
    one, kept1 = run_rows(ROWS, episodes, CONFIG, None, oracle, figure_row=ROWS[0])
    two, kept2 = run_rows(ROWS, episodes, CONFIG, None, oracle, on_episodes=ticks.append,
                          figure_row=ROWS[0], workers=2, spec=spec)  # fmt: skip
    assert sum(ticks) == len(ROWS) * 5  # every row's episodes reported, copies included
    assert _records(two) == _records(one)
    assert [s.get("same_as") for s in two] == [None, None, None, ROWS[2].label()]
    assert _records(two)[2] == _records(two)[3]
    # the figure's batch comes back with its steps, beside the parent's scenes
    assert len(kept1) == len(kept2) == 2 and kept2[0].scene.generated is not None
    for a, b in zip(kept1, kept2, strict=True):
        assert len(a.steps) == len(b.steps) == 3
        for x, y in zip(a.steps, b.steps, strict=True):
            assert x.t == y.t and (x.plan_xy_m == y.plan_xy_m).all()
    # the episodes differ between rows (the test compares something)
    assert _records(one)[0] != _records(one)[1]


def test_workers_without_a_source_spec_or_below_one_are_refused(synth_dir: Path) -> None:
    episodes = episodes_from_folder(synth_dir, 2)
    with pytest.raises(ValueError, match="workers"):
        run_rows(ROWS[1:2], episodes, CONFIG, None, None, workers=0)
    with pytest.raises(ValueError, match="SourceSpec"):
        run_rows(ROWS[1:2], episodes, CONFIG, None, None, workers=2)
