"""Benchmarks: each prints a table and writes JSON; none runs inside the test suite."""
