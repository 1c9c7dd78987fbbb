"""Entry point of the `rap` console script: imports every command module once."""

from __future__ import annotations

# Registration order is the order of `rap --help`: `rap eval` and `rap train` come first.
from rapcli import family_cmds  # noqa: F401  (imported for its command registrations)

# isort: split
from rapcli import (  # noqa: F401  (imported for their command registrations)
    didactic_cmds,
    fixtures_cmds,
    planning_cmds,
    preprocess_cmds,
    sim_cmds,
    synth_cmds,
    view_cmds,
    womd_cmds,
    womd_eval_cmds,
)
from rapcli.apps import app

__all__ = ["app"]

if __name__ == "__main__":
    app()
