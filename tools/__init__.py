"""Benchmarks and reproduction of the thesis figures and tables."""
