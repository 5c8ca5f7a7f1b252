"""Benchmark suites and studies of ``nsim bench`` (lattice, scenes, probes, sweep) and the decay study.

Nothing in the library imports this package.
"""

