"""The phase timings (eqscan.timings), their /timings table, traced kernels kept across
processes (eqscan._traced) and figures drawn by worker processes (eqscan.plot.parallel)."""

import operator
from typing import NamedTuple

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eqscan import _traced
from eqscan.io.hdf5 import atomic_h5
from eqscan.io.timings_file import read_timings, replace_timings, write_timings
from eqscan.timings import COLUMNS, Timings


def test_compilation_is_attributed_to_the_phase_that_waits_for_it():
    t = Timings()
    f = jax.jit(lambda x: jnp.sin(x) * 3.0 + jnp.cos(x) ** 2)
    x = jnp.arange(7.0)
    with t.phase("first call"):
        f(x).block_until_ready()
    with t.phase("second call"):
        f(x).block_until_ready()
    first, second = t.phases
    assert first.trace_s > 0 and first.compile_s > 0
    assert second.trace_s == 0 and second.compile_s == 0    # jit's in-memory cache
    assert all(p.wall_s > 0 for p in t.phases)
    assert "first call" in t.table() and list(t.columns()["phase"]) == ["first call",
                                                                       "second call"]


def test_timings_table_is_replaced_atomically_and_read_by_xarray(tmp_path):
    t = Timings()
    with t.phase("a"):
        pass
    path = tmp_path / "r.h5"
    with atomic_h5(path) as f:
        f.create_dataset("kept", data=np.arange(3))
        with t.phase("write"):
            write_timings(f, t.columns(), COLUMNS)     # an open phase: its time so far
    with t.phase("figures"):
        pass
    replace_timings(path, t.columns(), COLUMNS)
    got = read_timings(path)
    assert list(got["phase"]) == ["a", "write", "figures"]
    np.testing.assert_allclose(got["wall_s"], [p.wall_s for p in t.phases])
    with h5py.File(path, "r") as f:
        np.testing.assert_array_equal(f["kept"][()], np.arange(3))
    assert not list(tmp_path.glob(".r.h5.tmp*"))
    xr = pytest.importorskip("xarray")
    with xr.open_dataset(path, group="timings", engine="h5netcdf") as ds:
        assert ds["compile_s"].attrs["units"] == "s" and ds.sizes["row"] == 3


class _Out(NamedTuple):
    y: jax.Array
    n: jax.Array


def _kernel(counter):
    def f(x, params):
        counter.append(1)                       # runs only while tracing
        return _Out(x * params["scale"] + jnp.sum(x), jnp.argmax(x))
    return f


def test_persistent_jit_traces_once_across_processes_and_agrees_with_jit(tmp_path, monkeypatch):
    monkeypatch.setattr(_traced, "_directory", lambda: tmp_path / "eqscan_traced")
    x, params = jnp.linspace(0.0, 1.0, 5), {"scale": jnp.float64(2.5)}
    traced: list = []
    first = _traced.persistent_jit(_kernel(traced), "toy", ("v1",))(x, params)
    assert len(traced) >= 1 and len(list((tmp_path / "eqscan_traced").glob("toy-*.bin"))) == 1
    n_traced = len(traced)
    again = _traced.persistent_jit(_kernel(traced), "toy", ("v1",))(x, params)  # "new process"
    assert len(traced) == n_traced                    # loaded, not traced
    expected = jax.jit(_kernel([]))(x, params)
    for got in (first, again):
        assert isinstance(got, _Out)
        np.testing.assert_array_equal(got.y, expected.y)
        assert int(got.n) == int(expected.n)
    _traced.persistent_jit(_kernel(traced), "toy", ("v2",))(x, params)   # another key
    _traced.persistent_jit(_kernel(traced), "toy", ("v1",))(x[:3], params)  # another shape
    assert len(traced) == n_traced + 2
    assert len(list((tmp_path / "eqscan_traced").glob("toy-*.bin"))) == 3


@pytest.mark.parametrize("kept", [True, False])
def test_prepare_compiles_ahead_so_the_call_only_runs(tmp_path, monkeypatch, kept):
    """prepare() in another thread traces (or loads) and compiles; the later call with
    arguments of that signature neither traces nor compiles, and gives jit's answer."""
    from eqscan.background import Background
    monkeypatch.setattr(_traced, "_directory",
                        lambda: tmp_path / "eqscan_traced" if kept else None)
    x, params = jnp.linspace(0.0, 2.0, 6), {"scale": jnp.float64(0.5)}
    traced: list = []
    fn = _traced.persistent_jit(_kernel(traced), "toy_ahead", ("p",))
    t = Timings()
    with t.phase("ahead"):           # a thread in the phase's context (Background copies it)
        Background(lambda stop: _traced.prepare(fn, x, params), "test-prepare").result()
    with t.phase("call"):
        got = fn(x, params)
    ahead, call = t.phases
    assert traced and ahead.compile_s > 0
    assert call.trace_s == 0 and call.compile_s == 0 and len(traced) == 1
    np.testing.assert_array_equal(got.y, jax.jit(_kernel([]))(x, params).y)


def test_kept_modules_carry_no_source_locations_and_compute_the_same(tmp_path, monkeypatch):
    """The stored module has its locations stripped (no named location is left: XLA would
    copy them into the executable as op names), and it computes jit's bits."""
    import pickle
    monkeypatch.setattr(_traced, "_directory", lambda: tmp_path / "eqscan_traced")
    x, params = jnp.linspace(-1.0, 3.0, 7), {"scale": jnp.float64(1.5)}
    got = _traced.persistent_jit(_kernel([]), "toy_strip", ())(x, params)
    (stored,) = (tmp_path / "eqscan_traced").glob("toy_strip-*.bin")
    text = jax.export.deserialize(bytearray(pickle.loads(stored.read_bytes())[0])).mlir_module()
    plain = jax.export.export(jax.jit(_kernel([])))(x, params).mlir_module()
    assert 'loc("' in plain and 'loc("' not in text and "stablehlo.add" in text
    np.testing.assert_array_equal(got.y, jax.jit(_kernel([]))(x, params).y)


def test_persistent_jit_survives_a_damaged_file(tmp_path, monkeypatch):
    monkeypatch.setattr(_traced, "_directory", lambda: tmp_path / "eqscan_traced")
    x, params = jnp.arange(4.0), {"scale": jnp.float64(1.0)}
    _traced.persistent_jit(_kernel([]), "toy", ()).__call__(x, params)
    (stored,) = (tmp_path / "eqscan_traced").glob("toy-*.bin")
    stored.write_bytes(stored.read_bytes()[:100])      # truncated by a crash or a full disk
    traced: list = []
    out = _traced.persistent_jit(_kernel(traced), "toy", ())(x, params)
    assert traced and float(out.y[0]) == float(jnp.sum(x))   # traced again, right answer


def test_kept_value_is_computed_once_across_processes(tmp_path, monkeypatch):
    """kept_value computes once per (name, key), reads the kept value later (a "new
    process": nothing in memory), computes again for a damaged file, and without a
    cache directory computes every time."""
    monkeypatch.setattr(_traced, "_directory", lambda: tmp_path / "eqscan_traced")
    calls: list = []
    compute = lambda: calls.append(1) or {"shape": (3, 2)}
    assert _traced.kept_value("toy_value", ("k", 1), compute) == {"shape": (3, 2)}
    assert _traced.kept_value("toy_value", ("k", 1), compute) == {"shape": (3, 2)}
    assert len(calls) == 1
    _traced.kept_value("toy_value", ("k", 2), compute)                  # another key
    assert len(calls) == 2
    for kept in (tmp_path / "eqscan_traced").glob("toy_value-*.pkl"):
        kept.write_bytes(kept.read_bytes()[:3])
    assert _traced.kept_value("toy_value", ("k", 1), compute) == {"shape": (3, 2)}
    assert len(calls) == 3
    monkeypatch.setattr(_traced, "_directory", lambda: None)
    _traced.kept_value("toy_value", ("k", 1), compute)
    assert len(calls) == 4


def test_a_module_level_residuals_shape_check_is_kept(tmp_path, monkeypatch):
    """solve_batch's shape check of a module-level residual of eqscan is traced once
    across processes (kept_value), and still rejects a residual of the wrong shape."""
    from eqscan.scan.refine import in_search_box
    from eqscan.solve import batched
    monkeypatch.setattr(_traced, "_directory", lambda: tmp_path / "eqscan_traced")
    real_name = batched.qualified_name
    monkeypatch.setattr(batched, "qualified_name",      # as if _shape_probe were eqscan's
                        lambda fn: "tests._shape_probe" if fn is _shape_probe else real_name(fn))
    abstract = batched._abstract(((jnp.zeros(3),), ()))
    batched._output_shape.cache_clear()
    shape = batched._output_shape(_shape_probe, 2, *abstract)
    assert shape == (2,) and len(list((tmp_path / "eqscan_traced").glob("output_shape-*"))) == 1
    batched._output_shape.cache_clear()
    assert batched._output_shape(_shape_probe, 2, *abstract) == (2,)      # read back
    assert batched._output_shape(_shape_probe, 3, *batched._abstract(((jnp.zeros(3),), ()))) \
        == (3,)
    with pytest.raises(ValueError, match=r"must return shape \(3,\)"):     # kept: ()
        batched.solve_batch(in_search_box, np.zeros((2, 3)), (jnp.zeros(4),))
    with pytest.raises(ValueError, match=r"must return shape \(3,\)"):     # read back
        batched.solve_batch(in_search_box, np.zeros((2, 3)), (jnp.zeros(4),))
    batched._output_shape.cache_clear()


def _shape_probe(x, v):
    return x * jnp.sum(v)


def _reference_signature(leaves) -> tuple:
    """The signature by its definition: JAX's result type of every leaf."""
    return tuple((np.shape(x), str(jnp.result_type(x)), bool(getattr(x, "weak_type", False)))
                 for x in leaves)


@pytest.mark.filterwarnings("ignore:Explicitly requested dtype")
def test_the_fast_signature_is_jax_result_type_in_both_precisions():
    leaves = [1.0, 2, True, np.float32(1), np.int64(3), np.zeros(3), np.zeros((2, 3), np.int32),
              np.array(5, np.int8), jnp.zeros(4), jnp.asarray(1.0), jnp.zeros(2, jnp.bool_),
              jnp.array(3) * 1.0, jnp.zeros(3, jnp.uint8), jnp.float32(1.0)]
    assert _traced._signature(leaves) == _reference_signature(leaves)
    assert _traced._signature(leaves) != _traced._signature(leaves[:-1] + [np.float64(1.0)])
    try:
        jax.config.update("jax_enable_x64", False)     # float64 data seen in float32 mode
        assert _traced._signature(leaves) == _reference_signature(leaves)
    finally:
        jax.config.update("jax_enable_x64", True)


def test_leaves_are_committed_to_the_device_and_placed_ones_kept_as_they_are():
    device = jax.devices()[0]
    placed = jax.device_put(jnp.arange(3.0), device)
    leaves = [placed, jnp.arange(2.0), np.ones(4), 2.5]
    out = _traced._committed(leaves, device)
    assert out[0] is placed and leaves[1] is not out[1]
    for x, y in zip(leaves, out):
        assert isinstance(y, jax.Array) and y.committed and y.devices() == {device}
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert all(a is b for a, b in zip(_traced._committed(out, device), out))
    again = _traced._committed(leaves, device)     # the uncommitted jax.Arrays: put once
    assert again[1] is out[1] and again[2] is not out[2]    # numpy may change: put again


def test_a_remembered_placement_goes_with_its_array():
    device = jax.devices()[0]
    x = jnp.arange(5.0) * 2.0
    key = (id(x), device)
    (twin,) = _traced._committed([x], device)
    assert key in _traced._PLACED and _traced._committed([x], device)[0] is twin
    del x
    assert key not in _traced._PLACED


def _max_abs_impl(f, x):
    return jnp.max(jnp.abs(f(x)))


def test_jit_of_keeps_eqscan_functions_traced_and_others_plainly_jitted(tmp_path, monkeypatch):
    """jit_of(impl, name, f) is kept traced (stored under ``name``) for a module-level
    function of eqscan, a plain jit for anything else; both give jit's answer."""
    from eqscan.multistart.equilibrium import in_range
    monkeypatch.setattr(_traced, "_directory", lambda: tmp_path / "eqscan_traced")
    x = jnp.array([1.0, 0.3, -0.1, 0.0, 0.0, 0.0, 0.1, 0.2])
    kept = _traced.jit_of(_max_abs_impl, "toy_max", in_range)
    plain = _traced.jit_of(_max_abs_impl, "toy_max", lambda y: jnp.sin(y))
    assert float(kept(x)) == float(jax.jit(lambda y: _max_abs_impl(in_range, y))(x)) == 1.0
    assert len(list((tmp_path / "eqscan_traced").glob("toy_max-*.bin"))) == 1
    assert float(plain(x)) == float(jnp.max(jnp.abs(jnp.sin(x))))
    assert len(list((tmp_path / "eqscan_traced").glob("toy_max-*.bin"))) == 1  # not stored


def test_figure_jobs_run_in_worker_processes_in_order(capfd):
    from eqscan.plot.parallel import run_jobs
    jobs = [(operator.add, (i, 10)) for i in range(5)]
    assert run_jobs(jobs, workers=2) == run_jobs(jobs, workers=1) == [10, 11, 12, 13, 14]
    # the fork server imported eqscan.plot.all without starting JAX's backend (whose
    # threads would make every fork a fork of a multithreaded process: JAX warns)
    assert "os.fork() was called" not in capfd.readouterr().err


def test_the_fork_server_imports_the_module_of_a_console_scripts_main(monkeypatch):
    """Each worker runs the parent's main module again; for a console script (``from
    eqscan.cli import entry``, or ``main``) or ``python -m eqscan.cli`` the server imports eqscan.cli
    once, so the worker finds it imported; a script with a main of its own, a package's
    ``__main__`` or an interactive session adds nothing."""
    import types
    from eqscan import cli
    from eqscan.plot.parallel import _main_entry_module
    script = types.ModuleType("__main__")
    script.__file__, script.__spec__, script.entry = "/venv/bin/eqscan", None, cli.entry
    monkeypatch.setitem(__import__("sys").modules, "__main__", script)
    assert _main_entry_module() == ["eqscan.cli"]           # eqscan's console script
    del script.entry
    script.main = cli.main
    assert _main_entry_module() == ["eqscan.cli"]
    script.__spec__ = cli.__spec__          # python -m eqscan.cli: workers re-run eqscan.cli
    assert _main_entry_module() == ["eqscan.cli"]
    script.__spec__ = types.SimpleNamespace(name="eqscan.__main__")   # python -m eqscan
    assert _main_entry_module() == []
    script.__spec__ = None
    exec("def main():\n    pass", script.__dict__)
    assert _main_entry_module() == []
    del script.main
    assert _main_entry_module() == []
    del script.__file__                     # an interactive session
    script.main = cli.main
    assert _main_entry_module() == []


def _started_at(i):
    import time
    t = time.time()
    time.sleep(0.3)
    return i, t


def test_the_long_figures_are_started_first_and_returned_in_order():
    import functools
    from eqscan.plot.all import long_jobs
    from eqscan.plot.multistart import plot_multistart
    from eqscan.plot.branches import plot_fig2
    from eqscan.plot.parallel import run_jobs
    from eqscan.plot.scan import plot_fig1
    assert long_jobs([(plot_fig1, ()), (functools.partial(plot_multistart, parent="/"), ()),
                      (plot_fig1, ()), (plot_fig2, ())]) == [1, 3]
    out = run_jobs([(_started_at, (i,)) for i in range(5)], workers=2, first=[4, 3])
    assert [i for i, _ in out] == [0, 1, 2, 3, 4]
    starts = {i: t for i, t in out}
    assert set(sorted(starts, key=starts.get)[:2]) == {3, 4}      # the queue is FIFO



def _dies_in_a_worker(x):
    import multiprocessing
    import os
    if multiprocessing.parent_process() is not None:
        os._exit(3)                   # as a worker that cannot import eqscan would
    return x


def test_a_dying_worker_falls_back_to_drawing_in_this_process():
    """A worker that dies breaks the pool; run_jobs then draws every job here instead of
    waiting for replacement workers (multiprocessing.Pool would wait for ever)."""
    from eqscan.plot.parallel import run_jobs
    jobs = [(_dies_in_a_worker, (i,)) for i in range(3)]
    assert run_jobs(jobs, workers=2) == [0, 1, 2]


def test_figures_are_written_deflated_at_level_1_with_the_same_pixels(tmp_path):
    """save_png deflates at zlib level 1 (the IDAT stream's header says so: 78 01) and
    decodes to the pixels of matplotlib's default (level 6, 78 9C)."""
    import matplotlib.image as mpimg
    from eqscan.plot.figure import PNG_COMPRESS_LEVEL, new_figure, save_png

    fig, ax = new_figure(1, 1, figsize=(3, 2))
    ax.plot(np.linspace(0, 1, 50), np.sin(np.linspace(0, 6, 50)), label="sin")
    ax.legend()
    fig.savefig(tmp_path / "first.png", dpi=80)   # the first save settles the layout
    fast = save_png(fig, tmp_path / "fast.png", dpi=80)
    fig.savefig(tmp_path / "default.png", dpi=80)

    def idat_header(path):
        data = path.read_bytes()
        return data[data.index(b"IDAT") + 4:][:2]
    assert PNG_COMPRESS_LEVEL == 1
    assert idat_header(fast) == b"\x78\x01" and idat_header(tmp_path / "default.png") == b"\x78\x9c"
    np.testing.assert_array_equal(mpimg.imread(fast), mpimg.imread(tmp_path / "default.png"))
