"""IR-LPS hardware/noise model, DPOA estimator, coverage maps and the ceiling receivers node."""
