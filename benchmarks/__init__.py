"""``python -m benchmarks`` from a checkout: the harness lives in :mod:`eqscan.bench`
(installed with the package; ``eqscan bench`` runs the same)."""
