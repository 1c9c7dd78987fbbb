"""Named choices of the planning commands.

In a module without torch: the CLI types its options with them and `rap --help` stays fast.
"""

from __future__ import annotations

from enum import Enum


class RowSet(str, Enum):
    """Named sets of rows for `rap plan`."""

    TABLE1 = "table1"  # the paper's six rows (needs trained checkpoints)
    ORACLE = "oracle"  # reference rows with the simulator's model
    ALL = "all"  # table1 + oracle
    SWEEP = "sweep"  # cost vs number of samples (figure), CVAE / RAP
    ORACLE_SWEEP = "oracle-sweep"  # cost vs number of samples with the oracles
    NONE = "none"  # only the --row rows


class LoopRowSet(str, Enum):
    """Named sets of rows for `rap plan-closed-loop`."""

    TABLE = "table"  # unbiased risk-neutral / CVaR, RAP, oracle, route; nominal and shifted
    NONE = "none"  # only the --row rows
