"""The WOMD model family: MCG-based CVAE and risk-biased encoder (paper section 5.4)."""
