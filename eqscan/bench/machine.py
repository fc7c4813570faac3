"""What the numbers were measured on: CPU, cores, memory, load, versions, JAX devices,
and two calibration kernels (dense matmul FLOP/s, memory bandwidth) that put the
scan's FLOP/s and bytes/s beside what this machine can do."""

from __future__ import annotations

import os
import platform
import resource
import sys
import time

import numpy as np


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _cpu_flags() -> set[str]:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def _cpu_mhz() -> float | None:
    try:
        with open("/proc/cpuinfo") as f:
            mhz = [float(line.split(":")[1]) for line in f if line.startswith("cpu MHz")]
        return max(mhz) if mhz else None
    except (OSError, ValueError):
        return None


def _memory_gb() -> float | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 1e9
    except (ValueError, OSError, AttributeError):
        return None


def peak_flops_f64(cores: int, mhz: float | None, flags: set[str]) -> float | None:
    """Nominal float64 peak: cores × clock × FMA lanes (2 FMA ports assumed)."""
    if mhz is None:
        return None
    lanes = 8 if "avx512f" in flags else 4 if "avx2" in flags else 2
    fma = 2 if ("fma" in flags or "avx512f" in flags) else 1
    return cores * mhz * 1e6 * 2 * lanes * fma      # 2 ports × lanes × (2 if FMA)


def machine_info() -> dict:
    """CPU model, cores, memory, load average, nominal f64 peak (CPU only)."""
    flags = _cpu_flags()
    cores = os.cpu_count() or 1
    mhz = _cpu_mhz()
    return {"cpu_model": _cpu_model(), "cpu_cores": cores, "cpu_mhz": mhz,
            "simd": "avx512" if "avx512f" in flags else "avx2" if "avx2" in flags else "other",
            "memory_gb": _memory_gb(), "platform": platform.platform(),
            "load_average_1_5_15": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
            "nominal_peak_f64_flops": peak_flops_f64(cores, mhz, flags)}


def versions() -> dict:
    import jax
    import jaxlib
    import scipy

    import eqscan
    return {"python": sys.version.split()[0], "jax": jax.__version__,
            "jaxlib": jaxlib.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
            "eqscan": eqscan.__version__}


def device_info() -> dict:
    import jax
    devs = jax.devices()
    return {"backend": jax.default_backend(), "devices": [str(d) for d in devs],
            "device_kind": devs[0].device_kind, "x64": bool(jax.config.jax_enable_x64)}


def max_rss_mb() -> float:
    """High-water resident set size of this process so far (MB)."""
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / 1024.0 if sys.platform != "darwin" else r / 2**20


def device_memory() -> dict:
    """Peak memory of the default device: ``memory_stats()["peak_bytes_in_use"]`` where the
    backend reports it (GPU, TPU), else (CPU) this process's high-water RSS; the source
    is named, so a CPU number is never read as device memory."""
    import jax
    dev = jax.devices()[0]
    stats = dev.memory_stats() or {}
    if "peak_bytes_in_use" in stats:
        return {"device_kind": dev.device_kind, "device_peak_bytes": int(stats["peak_bytes_in_use"]),
                "device_bytes_limit": stats.get("bytes_limit"), "device_memory_source": "memory_stats"}
    return {"device_kind": dev.device_kind, "device_peak_bytes": int(max_rss_mb() * 2**20),
            "device_bytes_limit": None, "device_memory_source": "process_max_rss"}


def calibrate(n: int = 1024, reps: int = 5, mem_mb: int = 256) -> dict:
    """Achieved f64 matmul FLOP/s (JAX, n×n) and memory bandwidth (JAX a·x + y, bytes/s)."""
    import jax
    import jax.numpy as jnp
    a = jnp.asarray(np.random.default_rng(0).normal(size=(n, n)))
    mm = jax.jit(lambda x: x @ x)
    jax.block_until_ready(mm(a))
    t = min(_timed(lambda: jax.block_until_ready(mm(a))) for _ in range(reps))
    m = mem_mb * 2**20 // 8
    x, y = jnp.ones(m), jnp.ones(m)
    triad = jax.jit(lambda x, y: 2.5 * x + y)
    jax.block_until_ready(triad(x, y))
    tb = min(_timed(lambda: jax.block_until_ready(triad(x, y))) for _ in range(reps))
    return {"matmul_n": n, "matmul_f64_flops": 2 * n**3 / t,
            "triad_bytes_per_s": 3 * 8 * m / tb, "triad_mb": mem_mb,
            **elementwise_rates(reps=reps)}


ELEMENTWISE_CHAIN = 32      # dependent operations per element in each elementwise kernel
TRIAD_LOOP = 32             # cache-resident triads per timed call


def elementwise_rates(n: int = 1 << 16, reps: int = 5) -> dict:
    """What one XLA loop fusion achieves per second on (n,) f64 in cache: FMA pairs
    (Horner steps, 2 flop each), divisions and square roots (``ELEMENTWISE_CHAIN`` per
    element, independent across elements, so vector throughput, not latency, is timed),
    and the triad's bytes/s with cache-resident arrays. These are the roofs of the scan's
    grid stage, which is elementwise, not matmul, and whose intermediates live in cache.
    XLA:CPU runs each such fusion on all the cores (CPU/wall 1.8 on 2 cores, measured),
    as it runs the scan's."""
    import jax
    import jax.numpy as jnp
    x = jnp.linspace(0.5, 1.5, n)
    k = ELEMENTWISE_CHAIN

    def chain(step):
        def f(x):
            y = x
            for i in range(k):
                y = step(y, x, 1.0 + i / k)
            return y
        return jax.jit(f)
    kernels = {"elementwise_fma_flops": (chain(lambda y, x, c: y * x + c), 2 * k),
               "divide_per_s": (chain(lambda y, x, c: c / (y + x)), k),
               "sqrt_per_s": (chain(lambda y, x, c: jnp.sqrt(y + c)), k)}
    out = {"elementwise_n": n}
    for name, (fn, per_elem) in kernels.items():
        jax.block_until_ready(fn(x))
        t = min(_timed(lambda: jax.block_until_ready(fn(x))) for _ in range(3 * reps))
        out[name] = per_elem * n / t
    # the same triad as calibrate()'s, on arrays that stay in L2 (3 × n × 8 bytes = 1.5 MB):
    # the bandwidth between XLA fusions whose operands are cache-resident. TRIAD_LOOP
    # triads in one program (a loop: one fusion per pass, y read and written each time), so
    # that the ≈ 20 µs of a dispatch, as long as one pass, is not counted as traffic
    y = x + 1.0
    triad = jax.jit(lambda x, y: jax.lax.fori_loop(0, TRIAD_LOOP,
                                                   lambda i, y: 2.5 * x + 0.5 * y, y))
    jax.block_until_ready(triad(x, y))
    t = min(_timed(lambda: jax.block_until_ready(triad(x, y))) for _ in range(5 * reps))
    out["triad_cache_bytes_per_s"] = TRIAD_LOOP * 3 * 8 * n / t
    return out


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0
