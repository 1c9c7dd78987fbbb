"""Closed-loop planning on synth scenes: the CEM planner drives the ego, the humans react.

`scenes` (episodes' scenes, the scene so far as a shard sample, the behaviour shift),
`planner` (the route planner on `planning.cem.cem_search`), `forecast` (learned and oracle
forecasts), `episode` (rows and the lockstep episode loop), `metrics`, `table` (rows, summaries,
CSV / JSON / Markdown / LaTeX), `plots` (an episode's figure), `run` (`rap plan closed-loop`).
See docs/closed-loop.md.
"""
