"""Figures drawn from eqscan result files (never from in-memory state)."""
