"""`aura bench NAME`: the benchmarks (see `cli.py` for the list)."""
