"""/certify in HDF5: written from a certificate (of the manufactured problem, so no F-16
compilation), read back, opened by xarray, drawn, summarised."""

from __future__ import annotations

import h5py
import numpy as np

from eqscan.certify.prune import UNIQUE, PruneSettings, branch_and_prune
from eqscan.certify.run import CertifyResult, match_equilibria
from eqscan.io.certify_file import read_certify, write_certify
from eqscan.plot.certify import plot_certify
from eqscan.certify.manufactured import ROOTS, STEP
from eqscan.certify.manufactured import tiling as _tiling


def _result():
    lo, hi, label = _tiling()
    boxes = branch_and_prune(STEP, None, lo, hi, label, PruneSettings(min_width=1e-2, chunk=256))
    return CertifyResult(np.zeros(3), (-3.0, 3.0, -3.0, 3.0), boxes, 0.0, 0.0)


def test_certify_group_round_trip_xarray_plot_info(tmp_path):
    res = _result()
    pts = np.array([r for lab in (0, 1) for r in ROOTS[lab]])
    roots = np.array([lab + 1 for lab in (0, 1) for _ in ROOTS[lab]])
    m = match_equilibria(res, pts[:, 0], pts[:, 1], roots)
    assert m["complete"] and m["contradiction"].size == 0
    path = tmp_path / "c.h5"
    with h5py.File(path, "w") as f:
        write_certify(f, [res], [m], {"min_width_deg": 1e-2})
    c = read_certify(path)
    assert c["cases"]["n_unique"][0] == 4 == np.sum(c["boxes"]["status"] == UNIQUE)
    assert np.all(c["equilibria"]["scan_index"] >= 0)
    assert np.all(c["scan_match"]["unique_row"] >= 0)
    assert c["status_meanings"][UNIQUE] == "unique"
    np.testing.assert_array_equal(c["boxes"]["alpha_lo_deg"], res.boxes.lo[:, 0])
    import xarray as xr
    ds = xr.open_dataset(path, group="certify/boxes", engine="h5netcdf")
    assert ds["status"].dims == ("row",) and ds.sizes["row"] == len(res.boxes.status)
    ds.close()
    png = plot_certify(path, tmp_path / "fig.png")
    assert png.stat().st_size > 10_000
    from eqscan.info import summary
    assert "interval certificate" in summary(path) and "unique p1" in summary(path)
