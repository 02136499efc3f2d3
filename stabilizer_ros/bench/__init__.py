"""Benchmarks that print numbers: the core per frame, a long flight, the node end to end, soak."""
