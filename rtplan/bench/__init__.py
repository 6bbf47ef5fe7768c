"""Benchmark harness (python -m rtplan.bench)."""
