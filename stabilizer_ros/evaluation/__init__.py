"""Scoring: the paper's metrics, generated sequences with their truth, evaluate, sweep, compare."""
