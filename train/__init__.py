"""Training on demonstrations (thesis-system.md; the thesis' method in issue 5): the windows and the
phase-start rule (`data`), the networks (`models`: the thesis' two-phase flax LSTMs and baselines),
the training loop with checkpoints and resume (`loop`), one experiment -> both nets (`experiment`),
multi-host start-up (`distributed`) and the CLI (`python -m train`)."""
