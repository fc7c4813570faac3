"""eqscan's benchmark harness: ``python -m benchmarks`` (see :mod:`benchmarks.__main__`).

Modules: :mod:`~benchmarks.machine` (machine, versions, devices, calibration kernels),
:mod:`~benchmarks.timing` (first call apart from warm repeats), :mod:`~benchmarks.scan_bench`
(σ-field scan), :mod:`~benchmarks.solve_bench` (multistart, continuation),
:mod:`~benchmarks.numpy_model` (the model again in NumPy / SciPy for the baselines).
"""
