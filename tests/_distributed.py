"""The tiny study (scan window of tests/_small.py, a 108-start multistart in two chunks)
that the executor, share and device tests run, and a dataset-by-dataset file comparison."""

import h5py
import numpy as np

TINY_STUDY = """stages = ["scan", "multistart"]
[scan.grid]
alpha_min_deg = 30.0
alpha_max_deg = 40.0
beta_min_deg = -20.0
beta_max_deg = 16.0
step_deg = 0.25
chunk_rows = 8
[multistart]
chunk_size = 64
[multistart.grid]
v_count = 2
alpha_count = 3
beta_count = 3
omega_count = 2
theta_count = 2
phi_count = 3
[multistart.solve]
pool_size = 64
"""
VARYING_ROOT_ATTRS = {"created_utc", "command_line", "jax_devices", "hostname"}
VARYING_ATTRS = {"timing"}                 # wall-clock seconds of the multistart


def datasets(path, varying_root=VARYING_ROOT_ATTRS) -> dict:
    """Every dataset of the file and every attribute that does not time or name the run
    (``/timings`` left out: the wall-clock time of each phase)."""
    out = {}
    with h5py.File(path, "r") as f:
        out["/attrs"] = {k: v for k, v in f.attrs.items() if k not in varying_root}

        def visit(name, obj):
            if name == "timings" or name.startswith("timings/"):   # wall-clock seconds
                return
            out[name + "/attrs"] = {k: v for k, v in obj.attrs.items() if k not in
                                    ("DIMENSION_LIST", "REFERENCE_LIST", *VARYING_ATTRS)}
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]
        f.visititems(visit)
    return out


def assert_same_file(a, b, varying_root=VARYING_ROOT_ATTRS, min_datasets: int = 11) -> None:
    """Same datasets (bitwise, NaN = NaN) and attributes, apart from ``varying_root`` (root
    attributes) and VARYING_ATTRS; at least ``min_datasets`` datasets."""
    ca, cb = datasets(a, varying_root), datasets(b, varying_root)
    assert ca.keys() == cb.keys()
    for key in ca:
        if key.endswith("attrs"):
            assert ca[key].keys() == cb[key].keys(), key
            for k in ca[key]:
                np.testing.assert_array_equal(ca[key][k], cb[key][k], err_msg=f"{key}:{k}")
        else:
            np.testing.assert_array_equal(ca[key], cb[key], err_msg=key)
    assert sum(not k.endswith("attrs") for k in ca) >= min_datasets    # the file holds the study
