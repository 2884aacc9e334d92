"""Benchmark: task format helpers, synthetic scene rendering and task generation, metrics, runner."""
