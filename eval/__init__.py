"""Evaluation: vectorised MJX reproductions, sweeps, metrics, reports; and the benchmarks (`eval.bench`)."""
