"""The small MLP CVAE of the didactic experiment and its risk-biased encoder (paper supp. B)."""
