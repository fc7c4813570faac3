#!/usr/bin/env bash
# The benchmark harness on a GPU, in a few minutes: scan, multistart and the baselines
# (SciPy least_squares, vmapped optimistix) with GPU-sized blocks and solver pools.
#
#   pip install -e ".[cuda,bench]"        # jax[cuda12] + optimistix (docs/performance.md)
#   benchmarks/gpu.sh [OUT_DIR]            # default benchmarks/gpu
#
# Writes OUT_DIR/results.json (every number, device kind and peak device memory),
# OUT_DIR/results.md (the table and the targets) and OUT_DIR/performance.png.
# Environment: EQSCAN_GPU_BENCH_TIMEOUT (s, default 900), EQSCAN_GPU_BENCH_BUDGET
# (s per case, default 60), PYTHON (default python).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-benchmarks/gpu}"
py="${PYTHON:-python}"
mkdir -p "$out"
backend="$("$py" -c 'import jax; print(jax.default_backend())')"
if [ "$backend" = "cpu" ]; then
    echo "benchmarks/gpu.sh: JAX sees no GPU (backend cpu); install eqscan[cuda] on a GPU machine" >&2
    exit 2
fi
timeout "${EQSCAN_GPU_BENCH_TIMEOUT:-900}" "$py" -m eqscan.bench \
    --sections scan,multistart,baselines --budget "${EQSCAN_GPU_BENCH_BUDGET:-60}" \
    --scan-chunk-rows 1100 --pool-size 65536 \
    -o "$out/results.json" --plot "$out/performance.png" | tee "$out/results.md"
