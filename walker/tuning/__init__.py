"""Parameter tuning (CMA-ES): search space, evaluation backends, the run loop, objectives, CLI."""
