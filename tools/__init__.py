"""Benchmarks, quality tools and the docs' figures, run as ``python -m tools.NAME`` from the repository root."""
