"""The speed benchmarks behind ``scripts/bench.py``."""
