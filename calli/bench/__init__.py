"""Benchmark: ground truth, metrics and baselines."""
