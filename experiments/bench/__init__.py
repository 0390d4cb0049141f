"""Benchmarks behind `make bench`; each module writes runs/bench/<name>.json."""
