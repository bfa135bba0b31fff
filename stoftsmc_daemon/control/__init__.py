"""The pure control core: laws, estimators, metrics and gain theory (no I/O, no clocks)."""
