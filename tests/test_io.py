"""HDF5 results, provenance and checkpoints: the properties each test checks are in its name."""

import json

import h5py
import numpy as np
import pytest

from eqscan.io import (CheckpointError, ChunkStore, atomic_h5, flag_meanings, make_dimension,
                       partial_path, provenance, read_config, read_group, read_json_attr,
                       run_chunks, set_attrs, write_array, write_config, write_json_attr,
                       write_mask, write_provenance, write_table)
from eqscan.progress import Progress
from eqscan.config import config_to_toml


def _leftovers(directory):
    return sorted(p.name for p in directory.iterdir() if ".tmp" in p.name)


# ----------------------------------------------------------------------------- atomic writes

def test_atomic_write_success_moves_file_into_place(tmp_path):
    target = tmp_path / "out.h5"
    with atomic_h5(target) as h5:
        h5["x"] = np.arange(3)
        assert not target.exists()  # nothing visible before the block ends
    with h5py.File(target, "r") as h5:
        np.testing.assert_array_equal(h5["x"][()], np.arange(3))
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_atomic_write_exception_leaves_no_file(tmp_path, exc):
    target = tmp_path / "out.h5"
    with pytest.raises(exc):
        with atomic_h5(target) as h5:
            h5["x"] = np.arange(3)
            raise exc()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_atomic_write_exception_keeps_old_file(tmp_path, exc):
    target = tmp_path / "out.h5"
    with atomic_h5(target) as h5:
        h5["x"] = np.arange(3)
    with pytest.raises(exc):
        with atomic_h5(target, overwrite=True) as h5:
            h5["x"] = np.zeros(5)
            raise exc()
    with h5py.File(target, "r") as h5:
        np.testing.assert_array_equal(h5["x"][()], np.arange(3))
    assert _leftovers(tmp_path) == []


def test_atomic_write_refuses_existing_without_overwrite(tmp_path):
    target = tmp_path / "out.h5"
    target.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match=r"out\.h5.*--overwrite"):
        with atomic_h5(target):
            pass
    assert target.read_bytes() == b"precious"
    with atomic_h5(target, overwrite=True) as h5:
        h5["x"] = 1.0
    assert h5py.is_hdf5(target) and _leftovers(tmp_path) == []


# ----------------------------------------------------------------------------- writers

def _write_grid(path):
    alpha, beta = np.linspace(-10, 90, 6), np.linspace(-30, 30, 4)
    field = np.add.outer(alpha, beta)
    status = (field > 20).astype(np.uint8) + (field > 60)
    with atomic_h5(path) as h5:
        grid = h5.create_group("grid")
        make_dimension(grid, "alpha_deg", alpha, "deg", "angle of attack")
        make_dimension(grid, "beta_deg", beta, "deg", "sideslip angle")
        write_array(grid, "C_W", field, units="1", long_name="residual",
                    dims=("alpha_deg", "beta_deg"))
        write_mask(grid, "status", status, {0: "converged", 1: "max iterations", 2: "diverged"},
                   dims=("alpha_deg", "beta_deg"))
        write_mask(grid, "feasible", field > 0, {0: "no", 1: "yes"}, dims=("alpha_deg", "beta_deg"))
    return alpha, beta, field, status


def test_compressed_arrays_are_shuffled_deflated_and_exact(tmp_path):
    """compression="gzip" is HDF5's shuffle then deflate at level 1 (standard filters),
    lossless, and smaller than deflate alone on smooth float64 fields."""
    a = np.linspace(0.0, 1.0, 200_000).reshape(400, 500) ** 3
    with atomic_h5(tmp_path / "c.h5") as h5:
        ds = write_array(h5, "x", a, units="1", long_name="x", compression="gzip")
        assert (ds.compression, ds.compression_opts, ds.shuffle) == ("gzip", 1, True)
        h5.create_dataset("plain_deflate", data=a, compression="gzip", compression_opts=1)
    with h5py.File(tmp_path / "c.h5", "r") as h5:
        np.testing.assert_array_equal(h5["x"][()], a)
        assert h5["x"].id.get_storage_size() < h5["plain_deflate"].id.get_storage_size()


def test_units_and_mask_flags_are_stored(tmp_path):
    path = tmp_path / "r.h5"
    _, _, field, status = _write_grid(path)
    with h5py.File(path, "r") as h5:
        g = h5["grid"]
        assert g["C_W"].attrs["units"] == "1" and g["alpha_deg"].attrs["units"] == "deg"
        assert g["status"].dtype == np.uint8 and g["feasible"].dtype == np.uint8
        np.testing.assert_array_equal(g["status"].attrs["flag_values"], [0, 1, 2])
        assert g["status"].attrs["flag_meanings"] == "converged max_iterations diverged"
        assert flag_meanings(g["status"].attrs) == {0: "converged", 1: "max_iterations",
                                                    2: "diverged"}
        np.testing.assert_array_equal(g["feasible"][()], field > 0)


def test_xarray_opens_grid_with_named_dims_and_coords(tmp_path):
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    path = tmp_path / "r.h5"
    alpha, beta, field, status = _write_grid(path)
    with xr.open_dataset(path, group="grid", engine="h5netcdf") as ds:
        assert ds["C_W"].dims == ("alpha_deg", "beta_deg")
        np.testing.assert_array_equal(ds["alpha_deg"].values, alpha)
        np.testing.assert_array_equal(ds["beta_deg"].values, beta)
        np.testing.assert_array_equal(ds["C_W"].values, field)
        assert ds["C_W"].attrs["units"] == "1"
        assert ds["status"].dims == ("alpha_deg", "beta_deg")
        np.testing.assert_array_equal(ds["status"].values, status)


def test_table_columns_share_row_dim_and_open_in_xarray(tmp_path):
    path = tmp_path / "t.h5"
    mu = np.linspace(0, 1, 5)
    with atomic_h5(path) as h5:
        write_table(h5.create_group("branches"), "branch_0", {
            "mu": (mu, "1", "continuation parameter"),
            "n_unstable": (np.arange(5), "1", "unstable eigenvalues"),
            "stable": (mu < 0.5, "1", "stable"),
            "kind": (np.array(["fold", "", "hopf", "", ""]), "1", "special point"),
        })
    data = read_group(path, "branches/branch_0")
    assert data["attrs"]["columns"] == ["mu", "n_unstable", "stable", "kind"]
    assert data["array_attrs"]["mu"]["dims"] == ("row",)
    assert list(data["arrays"]["kind"]) == ["fold", "", "hopf", "", ""]
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    with xr.open_dataset(path, group="branches/branch_0", engine="h5netcdf") as ds:
        assert ds["mu"].dims == ("row",) and ds.sizes["row"] == 5
        np.testing.assert_array_equal(ds["stable"].values, (mu < 0.5).astype(np.uint8))


def test_writer_errors_name_the_problem(tmp_path):
    with atomic_h5(tmp_path / "e.h5") as h5:
        make_dimension(h5, "alpha_deg", np.arange(3.0), "deg", "angle of attack")
        with pytest.raises(ValueError, match="length 4 but dimension 'alpha_deg' has length 3"):
            write_array(h5, "x", np.zeros(4), units="1", long_name="x", dims=("alpha_deg",))
        with pytest.raises(KeyError, match="no dimension scale named 'beta_deg'"):
            write_array(h5, "y", np.zeros(3), units="1", long_name="y", dims=("beta_deg",))
        with pytest.raises(TypeError, match="write_mask"):
            write_array(h5, "b", np.ones(3, bool), units="1", long_name="b")
        with pytest.raises(ValueError, match=r"values \[7\] have no meaning"):
            write_mask(h5, "m", np.array([0, 7]), {0: "ok"})
        with pytest.raises(ValueError, match="differ in length"):
            write_table(h5, "t", {"a": ([1, 2], "1", "a"), "b": ([1], "1", "b")})


def test_read_group_roundtrips_arrays_attrs_and_config(tmp_path):
    path = tmp_path / "r.h5"
    _write_grid(path)
    cfg = {"scan": {"step_deg": 0.5, "name": "c1", "alphas": [1.0, 2.0]}, "seed": 3}
    with h5py.File(path, "a") as h5:
        set_attrs(h5, {"title": "grid scan", "n": 3, "ok": True, "missing": None,
                       "axes": ["a", "b"], "meta": {"k": 1}})
        write_json_attr(h5, "extra", {"a": [1, 2]})
        write_config(h5, config_to_toml(cfg), cfg)
    data = read_group(path)
    assert data["attrs"]["title"] == "grid scan" and data["attrs"]["n"] == 3
    assert data["attrs"]["ok"] == 1 and data["attrs"]["missing"] == "none"
    assert data["attrs"]["axes"] == ["a", "b"] and json.loads(data["attrs"]["meta"]) == {"k": 1}
    grid = data["groups"]["grid"]
    assert grid["arrays"]["C_W"].shape == (6, 4)
    assert grid["array_attrs"]["C_W"]["dims"] == ("alpha_deg", "beta_deg")
    assert "DIMENSION_LIST" not in grid["array_attrs"]["C_W"]
    assert read_config(path) == cfg
    assert 'name = "c1"' in data["attrs"]["config_toml"]
    with h5py.File(path, "r") as h5:
        assert read_json_attr(h5, "extra") == {"a": [1, 2]}


def test_read_group_without_array_attrs_reads_the_same_data(tmp_path):
    """array_attrs=False: the same arrays (bits), group attributes and subgroups, and no
    dataset attributes or dimensions."""
    path = tmp_path / "r.h5"
    _write_grid(path)
    full, lean = read_group(path), read_group(path, array_attrs=False)

    def same(a, b):
        assert a["attrs"] == b["attrs"] and a["arrays"].keys() == b["arrays"].keys()
        for k in a["arrays"]:
            np.testing.assert_array_equal(a["arrays"][k], b["arrays"][k])
        assert b["array_attrs"] == {} and a["groups"].keys() == b["groups"].keys()
        for k in a["groups"]:
            same(a["groups"][k], b["groups"][k])
    same(full, lean)
    assert full["groups"]["grid"]["array_attrs"]["C_W"]["dims"] == ("alpha_deg", "beta_deg")


def test_provenance_is_complete_and_stored_on_root(tmp_path):
    prov = provenance("abc123")
    for key in ("eqscan_version", "git_commit", "python_version", "jax_version",
                "jaxlib_version", "numpy_version", "h5py_version", "jax_devices", "platform",
                "hostname", "created_utc"):
        assert isinstance(prov[key], str) and prov[key], key
    assert prov["table_hash"] == "abc123" and provenance(None)["table_hash"] == "none"
    with atomic_h5(tmp_path / "p.h5") as h5:
        write_provenance(h5.create_group("sub"), prov)  # always lands on the root
    assert read_group(tmp_path / "p.h5")["attrs"]["jax_version"] == prov["jax_version"]


def test_provenance_reads_versions_without_importing_the_packages():
    """The installed metadata gives the version a module not imported yet would report
    (matplotlib is not imported for it), and an imported module reports its own."""
    import subprocess
    import sys
    code = ("import importlib.metadata, sys\n"
            "from eqscan.io.provenance import provenance\n"
            "p = provenance(None)\n"
            "assert 'matplotlib' not in sys.modules, 'imported for its version'\n"
            "import matplotlib, numpy, h5py\n"
            "assert p['matplotlib_version'] == matplotlib.__version__, p\n"
            "assert (p['numpy_version'], p['h5py_version']) == "
            "(numpy.__version__, h5py.__version__), p\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr


def test_provenance_never_fails_without_git(tmp_path, monkeypatch):
    import importlib
    prov_mod = importlib.import_module("eqscan.io.provenance")  # the name is also a function
    monkeypatch.setattr(prov_mod, "_PACKAGE_DIR", tmp_path)    # not a git checkout
    assert prov_mod.git_commit() == ("unknown", "unknown")
    monkeypatch.setenv("PATH", str(tmp_path))                  # no git executable at all
    assert provenance(None)["git_commit"] == "unknown"


# ----------------------------------------------------------------------------- checkpoints

def _compute(i):
    rng = np.random.default_rng(i)
    return {"x": rng.normal(size=(3, 2)), "status": np.full(3, i, np.int32),
            "meta": {"label": np.array([f"chunk{i}"] * 2)}}


def _same(a, b):
    assert len(a) == len(b)
    for ca, cb in zip(a, b):
        for key in ("x", "status"):
            assert ca[key].dtype == cb[key].dtype
            np.testing.assert_array_equal(ca[key], cb[key])
        assert list(ca["meta"]["label"]) == list(cb["meta"]["label"])


def test_resume_after_crash_equals_uninterrupted_run(tmp_path):
    reference = run_chunks("scan", 6, _compute, ChunkStore(tmp_path / "ref", {"a": 1}), False)
    store = ChunkStore(partial_path(tmp_path / "out.h5"), {"a": 1})
    calls = []

    def crashing(i):
        if i == 3:
            raise KeyboardInterrupt
        calls.append(i)
        return _compute(i)

    with pytest.raises(KeyboardInterrupt):
        run_chunks("scan", 6, crashing, store, resume=False)
    calls.clear()
    resumed = run_chunks("scan", 6, lambda i: calls.append(i) or _compute(i),
                         ChunkStore(store.path, {"a": 1}), resume=True)
    assert calls == [3, 4, 5]  # chunks 0..2 came from the checkpoint
    _same(resumed, reference)


def test_resume_with_other_config_is_refused(tmp_path):
    run_chunks("scan", 2, _compute, ChunkStore(tmp_path / "ck", {"a": 1}), False)
    with pytest.raises(CheckpointError, match="different configuration.*without --resume"):
        run_chunks("scan", 2, _compute, ChunkStore(tmp_path / "ck", {"a": 2}), True)
    with pytest.raises(CheckpointError, match="2 chunks, now 3"):
        run_chunks("scan", 3, _compute, ChunkStore(tmp_path / "ck", {"a": 1}), True)
    # without resume the old chunks are discarded and the run starts over
    calls = []
    run_chunks("scan", 2, lambda i: calls.append(i) or _compute(i),
               ChunkStore(tmp_path / "ck", {"a": 2}), False)
    assert calls == [0, 1]


def test_resume_of_an_earlier_chunk_layout_is_refused(tmp_path, monkeypatch):
    """A checkpoint whose chunks an earlier eqscan laid out otherwise (checkpoint.LAYOUT)
    is refused on resume, though its configuration is the same."""
    import eqscan.io.checkpoint as checkpoint
    with monkeypatch.context() as m:
        m.setattr(checkpoint, "LAYOUT", checkpoint.LAYOUT - 1)
        run_chunks("scan", 2, _compute, ChunkStore(tmp_path / "ck", {"a": 1}), False)
    with pytest.raises(CheckpointError, match="chunk layout.*without --resume"):
        run_chunks("scan", 2, _compute, ChunkStore(tmp_path / "ck", {"a": 1}), True)


def test_half_written_or_corrupt_chunk_is_recomputed(tmp_path):
    store = ChunkStore(tmp_path / "ck", "cfg")
    run_chunks("scan", 3, _compute, store, False)
    with h5py.File(store._chunk_path("scan", 1), "a") as h5:
        del h5.attrs["complete"]               # as if killed before the last attribute
    store._chunk_path("scan", 2).write_bytes(b"\x89HDF\r\n garbage")  # torn file
    assert [store.done("scan", i) for i in range(3)] == [True, False, False]
    calls = []
    out = run_chunks("scan", 3, lambda i: calls.append(i) or _compute(i), store, True)
    assert calls == [1, 2]
    _same(out, [_compute(i) for i in range(3)])


def test_store_remove_and_foreign_directory(tmp_path):
    store = ChunkStore(tmp_path / "ck", "cfg")
    run_chunks("scan", 2, _compute, store, False)
    run_chunks("newton", 1, _compute, store, False)
    store.remove()
    assert not (tmp_path / "ck").exists()
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.txt").write_text("keep")
    with pytest.raises(CheckpointError, match="not an eqscan checkpoint"):
        ChunkStore(tmp_path / "mine")
    with pytest.raises(CheckpointError, match="not done"):
        store.load("scan", 0)


def test_run_chunks_reports_progress_excluding_resumed(tmp_path):
    import io
    store = ChunkStore(tmp_path / "ck", "cfg")

    def fail_at_2(i):
        if i == 2:
            raise RuntimeError("simulated crash")
        return _compute(i)

    with pytest.raises(RuntimeError):
        run_chunks("scan", 4, fail_at_2, store, False)
    now = [0.0]

    def slow(i):  # each computed chunk takes 2 s of fake time
        now[0] += 2.0
        return _compute(i)

    buf = io.StringIO()
    prog = Progress(4, "scan", stream=buf, clock=lambda: now[0], min_interval_s=0)
    run_chunks("scan", 4, slow, store, True, prog)
    assert buf.getvalue().splitlines() == [
        "scan: 2/4 chunks",
        "scan: 3/4 chunks  2.0 s/chunk  ETA 2 s",
        "scan: 4/4 chunks  2.0 s/chunk  done in 4 s",
    ]
    seen = []
    run_chunks("scan", 4, _compute, store, True, lambda d, n: seen.append((d, n)))
    assert seen == [(4, 4)]


@pytest.mark.parametrize("dtype", ["<f8", ">f8", "<i4", "<u2"])
def test_chunks_deflated_in_threads_are_the_dataset_hdf5_would_write(tmp_path, dtype,
                                                                    monkeypatch):
    """Above PARALLEL_DEFLATE_BYTES a gzip array's chunks are shuffled and deflated in
    threads and stored directly: the same chunks and filters as HDF5's own pipeline, the
    same values read back by HDF5 (h5py) and by xarray, edge chunks included."""
    from eqscan.io import hdf5
    rng = np.random.default_rng(7)
    data = np.abs(np.round(rng.normal(size=(2, 3, 301, 157)) * 1000)).astype(dtype)  # edges
    assert data.nbytes < hdf5.PARALLEL_DEFLATE_BYTES
    path = tmp_path / "deflate.h5"
    threaded, deflate = [], hdf5._create_deflated
    monkeypatch.setattr(hdf5, "_create_deflated", lambda *a: threaded.append(a[1]) or deflate(*a))
    with h5py.File(path, "w") as f:
        for name, threshold in (("threads", 1), ("hdf5", 1 << 40)):
            monkeypatch.setattr(hdf5, "PARALLEL_DEFLATE_BYTES", threshold)
            hdf5.write_array(f, name, data, units="1", long_name=name, compression="gzip")
    assert threaded == ["threads"]
    with h5py.File(path, "r") as f:
        a, b = f["threads"], f["hdf5"]
        assert (a.chunks, a.compression, a.compression_opts, a.shuffle, a.dtype) == \
            (b.chunks, "gzip", 1, True, b.dtype) and a.dtype == np.dtype(dtype)
        assert data.shape[2] % a.chunks[2] or data.shape[3] % a.chunks[3]
        np.testing.assert_array_equal(a[()], data)
        np.testing.assert_array_equal(b[()], data)
        size_a, size_b = a.id.get_storage_size(), b.id.get_storage_size()
        assert size_b < 0.9 * data.nbytes and abs(size_a - size_b) <= 0.02 * size_b
    xr = pytest.importorskip("xarray")
    with xr.open_dataset(path, engine="h5netcdf", phony_dims="sort") as ds:
        np.testing.assert_array_equal(ds["threads"].values, data)
