"""Benchmarks of gridjax (not part of the installed package)."""
