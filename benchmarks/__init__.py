"""Benchmarks run from a source checkout (may import SymPy and derive; never installed)."""
