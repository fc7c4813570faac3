"""Traced kernels kept across processes: a jitted function's StableHLO stored on disk.

JAX's persistent compilation cache saves XLA's compilation, but every new process still
traces the Python function into a jaxpr and lowers it to StableHLO before it can look
the compilation up. For the scan's refinement kernels (Newton on the 7th-order model
through the 43 spline tables, its Jacobian, the eigenvalues) tracing and lowering cost
more than the refinement itself. :func:`persistent_jit` stores the lowered function with
:mod:`jax.export` the first time and later calls the stored module (its compilation is
then found in the compilation cache), so a warm run neither traces nor lowers it.

The stored module is only valid for the exact code and data it was traced from, so its
key holds everything that can change the trace: the caller's ``key`` (for the kernels:
the table hash and fit settings of :func:`eqscan._cache.fit_key` and the solver
settings), a hash of eqscan's own source files, the versions of jax and jaxlib, the
backend, the x64 flag, and the structure, shapes and dtypes of the arguments. Closed-over
arrays must be determined by ``key`` (the fitted tables are, by their hash), and so must
any code outside eqscan that the function calls. Files live in
``<compilation cache dir>/eqscan_traced/``; without a compilation cache directory (e.g.
``EQSCAN_JAX_CACHE=off``) :func:`persistent_jit` is plain :func:`eqscan._compile.jit`
(``jax.jit`` with eqscan's compiler options, as every kernel here).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.util
import os
import pickle
import threading
import weakref
from collections.abc import Callable, Hashable
from pathlib import Path

import jax
import numpy as np

from eqscan._compile import jit

_SUBDIR = "eqscan_traced"


@functools.cache
def source_hash() -> str:
    """SHA-256 over eqscan's ``.py`` files (path and content), computed once a process."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def qualified_name(fn) -> str | None:
    """``module.qualname`` of a module-level function of eqscan (the same in every process,
    its code covered by :func:`source_hash`), else None (a lambda, a closure, a partial, a
    function outside eqscan): what may stand for a function in a ``key``."""
    qualname, module = getattr(fn, "__qualname__", None), getattr(fn, "__module__", None)
    if (not qualname or not module or "<" in qualname
            or not (module == "eqscan" or module.startswith("eqscan."))):
        return None
    return f"{module}.{qualname}"


def jit_of(impl: Callable, name: str, *fns: Callable | None) -> Callable:
    """``jit(partial(impl, *fns))`` (:func:`eqscan._compile.jit`), one per process for the
    same ``impl`` and ``fns`` (so callers may ask for it at every call), kept traced across
    processes (:func:`persistent_jit`, keyed by the functions' :func:`qualified_name`) when
    each of ``fns`` is a module-level function of eqscan or None and everything else
    ``impl`` needs is argument data."""
    return _jit_of(impl, name, fns)


@functools.lru_cache(maxsize=None)
def _jit_of(impl: Callable, name: str, fns: tuple) -> Callable:
    names = tuple("None" if fn is None else qualified_name(fn) for fn in fns)
    partial = functools.partial(impl, *fns)
    if None in names:
        return jit(partial)
    return persistent_jit(partial, name, names)


def _directory() -> Path | None:
    base = jax.config.jax_compilation_cache_dir
    return Path(base) / _SUBDIR if base else None


def _signature(leaves) -> tuple:
    """((shape, canonical dtype name, weak type), …) of the leaves."""
    x64 = bool(jax.config.jax_enable_x64)
    return tuple((np.shape(x), _dtype_name(x, x64), bool(getattr(x, "weak_type", False)))
                 for x in leaves)


def _dtype_name(x, x64: bool) -> str:
    """``str(jax.numpy.result_type(x))``, memoised per dtype for arrays (that costs ≈ 4 µs a
    leaf, and a kernel of the continuation is called hundreds of times with 23 leaves;
    even ``str(dtype)`` costs ≈ 5 µs: 18,000 leaves in a warm scan and continuation)."""
    if isinstance(x, jax.Array) and not x.weak_type:      # its dtype as it was made
        return _name(x.dtype)
    dtype = getattr(x, "dtype", None)
    return str(jax.numpy.result_type(x)) if dtype is None else _canonical_name(dtype, x64)


@functools.cache
def _canonical_name(dtype, x64: bool) -> str:      # x64: the key of the memo only
    return str(jax.numpy.result_type(dtype))


@functools.cache
def _name(dtype) -> str:
    return str(dtype)


def _committed(leaves, device) -> list:
    """The leaves, each a jax.Array committed to ``device``. Those already there are kept;
    an uncommitted jax.Array (immutable: the fitted tables, a kernel's context) is put
    there once, its committed twin remembered while it lives (:data:`_PLACED`); the rest
    go in one ``device_put`` (which costs ≈ 15 µs a leaf, placed already or not: a
    continuation kernel is called hundreds of times with 23 such leaves)."""
    sharding = _single_device(device)
    out, todo = list(leaves), []
    for i, x in enumerate(leaves):
        if isinstance(x, jax.Array):
            if x.committed and x.sharding == sharding:
                continue
            ref, twin = _PLACED.get((id(x), device), (None, None))
            if ref is not None and ref() is x:
                out[i] = twin
                continue
        todo.append(i)
    for i, y in zip(todo, jax.device_put([leaves[i] for i in todo], device) if todo else ()):
        out[i] = y
        if isinstance(leaves[i], jax.Array):
            _remember(leaves[i], device, y)
    return out


#: (id of an uncommitted jax.Array, device) -> (weak reference to it, its committed twin)
_PLACED: dict[tuple[int, object], tuple[weakref.ref, jax.Array]] = {}


def _remember(x: jax.Array, device, twin: jax.Array) -> None:
    key = (id(x), device)

    def forget(ref, key=key):           # only our own entry: the id may be taken again
        if _PLACED.get(key, (None,))[0] is ref:
            _PLACED.pop(key, None)
    _PLACED[key] = (weakref.ref(x, forget), twin)


@functools.cache
def _single_device(device) -> jax.sharding.SingleDeviceSharding:
    return jax.sharding.SingleDeviceSharding(device)


def persistent_jit(fn: Callable, name: str, key: tuple[Hashable, ...] | None) -> Callable:
    """``jit(fn)`` (:func:`eqscan._compile.jit`), traced once per argument signature across
    processes (module docstring). ``fn`` takes and returns PyTrees of arrays; ``name`` and ``key`` identify
    it and everything it closes over (``key = None``: nothing does; plain ``jit``)."""
    jitted = jit(fn)
    if key is None or importlib.util.find_spec("flatbuffers") is None:  # jax.export needs it
        return jitted
    loaded: dict[tuple, Callable] = {}
    lock = threading.Lock()         # host threads (one lane pool each) may call it at once

    def flat(args):
        """(jitted flat call, output tree, committed leaves) of the stored module."""
        leaves, in_tree = jax.tree_util.tree_flatten(args)
        sig = (in_tree, _signature(leaves))
        with lock:
            if sig not in loaded:
                loaded[sig] = _load_or_export(jitted, _directory(), name, key, in_tree, leaves)
        # all on the device, committed: the jitted call of an exported module is compiled
        # again for every new mix of committed and uncommitted arguments (measured: a lane
        # pool fed its own outputs compiled twice)
        return (*loaded[sig], _committed(leaves, jax.config.jax_default_device or jax.devices()[0]))

    def call(*args):
        if _directory() is None:
            return jitted(*args)
        flat_call, out_tree, leaves = flat(args)
        return jax.tree_util.tree_unflatten(out_tree, flat_call(*leaves))

    def prepare(*args) -> None:
        """Trace (or load) and compile for the signature of ``args`` without running: a
        later ``call`` with arguments of that signature only runs."""
        if _directory() is None:
            jitted.lower(*args).compile()
        else:
            flat_call, _, leaves = flat(args)
            flat_call.lower(*leaves).compile()

    call.jitted = jitted            # the plain jit, for lower()/cost analysis
    call.prepare = prepare
    return call


def prepare(fn: Callable, *args) -> None:
    """Compile ``fn`` (a :func:`persistent_jit` or :func:`eqscan._compile.jit` function) for the
    signature of ``args`` without running it (e.g. in another thread, ahead of the call)."""
    if hasattr(fn, "prepare"):
        fn.prepare(*args)
    else:
        fn.lower(*args).compile()


def _digest(name: str, key: tuple, in_tree, leaves) -> str:
    return _hash(name, repr(key), str(in_tree), repr(_signature(leaves)))


def _hash(*parts) -> str:
    """SHA-256 of ``parts`` with what any kept trace depends on: eqscan's sources, the
    versions of jax and jaxlib, the backend and the x64 flag."""
    parts = (*parts, source_hash(), jax.__version__, _jaxlib_version(), jax.default_backend(),
             bool(jax.config.jax_enable_x64))
    return hashlib.sha256(repr(parts).encode()).hexdigest()


def kept_value(name: str, key: tuple, compute: Callable[[], object]):
    """``compute()`` (a picklable value that costs a trace, such as a residual's output
    shape), kept across processes beside the kept kernels under ``name`` and ``key``,
    which must determine it as :func:`persistent_jit`'s key does (module docstring);
    without a compilation cache directory, computed every time."""
    directory = _directory()
    if directory is None:
        return compute()
    path = directory / f"{name}-{_hash(name, repr(key))}.pkl"
    try:
        return pickle.loads(path.read_bytes())
    except Exception:           # none kept, or unreadable: compute and keep
        value = compute()
        _store(path, pickle.dumps(value))
        return value


@functools.cache
def _jaxlib_version() -> str:
    from importlib.metadata import version
    return version("jaxlib")


def _load_or_export(jitted, directory: Path, name: str, key: tuple, in_tree, leaves):
    """(jitted flat call, output tree) from the stored module, exporting it first if
    there is none (or it cannot be read)."""
    path = directory / f"{name}-{_digest(name, key, in_tree, leaves)}.bin"
    try:
        exported_bytes, out_tree = pickle.loads(path.read_bytes())
        exported = jax.export.deserialize(bytearray(exported_bytes))
    except Exception:           # none stored, or unreadable (truncated, other jax): export
        exported, out_tree = _export(jitted, in_tree, leaves)
        _store(path, pickle.dumps((bytes(exported.serialize()), out_tree)))
    return jit(exported.call), out_tree


def _export(jitted, in_tree, leaves):
    """Trace and lower ``jitted`` once on flat arguments: (Exported, output tree)."""
    out_tree = []

    def flat(*flat_args):
        out = jitted(*jax.tree_util.tree_unflatten(in_tree, flat_args))
        out_leaves, tree = jax.tree_util.tree_flatten(out)
        out_tree.append(tree)
        return out_leaves

    shapes = [jax.ShapeDtypeStruct(np.shape(x), jax.numpy.result_type(x)) for x in leaves]
    exported = jax.export.export(jax.jit(flat))(*shapes)
    return _without_locations(exported), out_tree[0]


def _without_locations(exported):
    """``exported`` with the source locations of its module removed (MLIR's
    ``strip-debuginfo`` pass). XLA copies every operation's location into the executable
    as its ``op_name``, 30-40 % of a kernel's serialized size here, and loading an
    executable from the compilation cache costs 0.1-0.2 s per MB (docs/performance.md);
    the program is the same. This uses JAX's own serialiser of a module (private), so where
    it is missing or fails the module is kept as it is."""
    try:
        from jax._src.export._export import _module_to_bytecode
        from jax._src.interpreters import mlir
        from jax._src.lib.mlir import ir, passmanager
        with mlir.make_ir_context():
            module = ir.Module.parse(exported.mlir_module())
            passmanager.PassManager.parse("builtin.module(strip-debuginfo)").run(module.operation)
            return dataclasses.replace(exported, mlir_module_serialized=_module_to_bytecode(module))
    except Exception:           # another jaxlib: the module with its locations
        return exported


def _store(path: Path, data: bytes) -> None:
    """Write atomically (temporary file + rename): concurrent processes never read half."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError:             # a read-only cache: the module is simply not kept
        pass
