"""Runnable benchmark scripts: ``python -m benchmarks.NAME`` (tables in docs/benchmarks.md)."""
