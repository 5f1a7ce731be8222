"""Benchmarks: run time against error, printed as ratios measured in one run.

Each module has ``main(quick=False)``; ``eelenv bench`` runs them. They time
things; the test suite never asserts on wall-clock time.
"""
