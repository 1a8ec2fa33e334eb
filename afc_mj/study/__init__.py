"""Studies: sweeps and Monte Carlo over specs (afc-mj study)."""
