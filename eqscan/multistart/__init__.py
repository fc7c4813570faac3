"""Multistart search for equilibria: start generation, batched solves and clustering.

Model-independent parts live in :mod:`eqscan.multistart.starts` (grid and Sobol' starts in
a named box, the vertical-rate mapping of the aircraft starts) and
:mod:`eqscan.multistart.cluster` (grouping converged states into distinct equilibria).
"""
