"""The equilibrium atlas: every equilibrium over a grid of cases (docs/atlas.md).

:mod:`~eqscan.atlas.settings` (``[atlas]``), :mod:`~eqscan.atlas.core` (the generic
algorithm: multistart where needed, tracking to the neighbours, folds), and
:mod:`~eqscan.atlas.f16` (the F-16 family). The orchestrator, :mod:`eqscan.atlas_study`,
checkpoints the stages and writes ``/atlas``.
"""
