"""Scene families: each module has NAME, OUTCOMES and `plan(rng) -> ScenePlan`.

To add a family, write a module like `left_turn.py` and list it in `FAMILIES` below
(docs/synth.md, "How to add a family").
"""

from __future__ import annotations

from collections.abc import Callable
from types import ModuleType

import numpy as np

from synth.families import all_way_stop, cut_in, left_turn, merge, pedestrian
from synth.scene import ScenePlan

_MODULES: tuple[ModuleType, ...] = (left_turn, pedestrian, merge, cut_in, all_way_stop)

FAMILIES: dict[str, Callable[[np.random.Generator], ScenePlan]] = {m.NAME: m.plan for m in _MODULES}
"""Family name -> planner, in the order scenes cycle through them."""

OUTCOMES: dict[str, tuple[str, ...]] = {m.NAME: tuple(m.OUTCOMES) for m in _MODULES}
"""Family name -> names of its decision's outcomes."""
