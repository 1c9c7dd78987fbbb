"""The TTC cost, as seen from ``models``: defined in :mod:`riskcore.cost` (one implementation).

It lives below both ``models`` and ``sim`` so that the simulator's scene cost
(``sim.kinematics``) needs no import of ``models``; this module keeps the names importable
where the model families and the docs expect them.
"""

from __future__ import annotations

from riskcore.cost import (
    CostReduction,
    TTCCostConfig,
    finite_difference_velocity,
    reduce_over_time,
    ttc_cost,
    ttc_cost_per_step,
)

__all__ = [
    "CostReduction",
    "TTCCostConfig",
    "finite_difference_velocity",
    "reduce_over_time",
    "ttc_cost",
    "ttc_cost_per_step",
]
