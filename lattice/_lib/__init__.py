"""Plumbing shared by every layer of lattice: memory limits, worker processes, progress logging,
cache entries stored as checked data (store).
"""

