"""eqscan's benchmark harness: ``eqscan bench``, ``python -m eqscan.bench`` or, from a
checkout, ``python -m benchmarks`` (see :mod:`eqscan.bench.__main__`). Installed with the
package, so it runs without the source tree on ``sys.path``.

Modules: :mod:`~eqscan.bench.machine` (machine, versions, devices, calibration kernels),
:mod:`~eqscan.bench.timing` (first call apart from warm repeats), :mod:`~eqscan.bench.scan_bench`
(σ-field scan), :mod:`~eqscan.bench.solve_bench` (multistart, continuation),
:mod:`~eqscan.bench.numpy_model` (the model again in NumPy / SciPy for the baselines),
:mod:`~eqscan.bench.baselines` (SciPy and vmapped optimistix multistarts on eqscan's residual).
"""
