"""Studies over many runs: the seed study, sweeps, Monte Carlo, sensitivity."""
