"""Shareable results of a real (tiny) run of all three stages through the CLI: CF checks by
explicit assertions over every dataset, xarray selections by name, info (device, JSON),
CSV exports that round-trip against the HDF5 file, figures whose labels follow stability,
eigenvalues in 1/s, the log file, and the HTML report in a real headless Chromium.

One module fixture runs ``eqscan run`` once (compilation dominates: marked slow).
"""

import base64
import functools
import http.server
import json
import re
import stat
import threading

import h5py
import numpy as np
import pytest

from eqscan import cli

from _browser import chromium, chromium_path

pytestmark = pytest.mark.slow
CF_WORD = re.compile(r"^[A-Za-z0-9_.+@-]+$")
CONFIG = """stages = ["scan", "continuation", "multistart"]
[scan.grid]
alpha_min_deg = 30.0
alpha_max_deg = 40.0
beta_min_deg = -20.0
beta_max_deg = 16.0
step_deg = 0.25
chunk_rows = 8
[continuation.arclength]
max_steps = 12
[multistart.grid]
v_count = 2
alpha_count = 3
beta_count = 2
omega_count = 2
theta_count = 1
phi_count = 2
"""
MULTI_COLUMN = {"multistart/starts": "coordinate", "multistart/x": "unknown"}


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    d = tmp_path_factory.mktemp("share")
    cfg = d / "tiny.toml"
    cfg.write_text(CONFIG)
    out = d / "tiny.h5"
    assert cli.main(["run", str(cfg), "-o", str(out), "-q", "--no-figures",
                     "--log-level", "INFO"]) == 0
    return out


def _datasets(f):
    out = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset):
            out[name] = obj
    f.visititems(visit)
    return out


def test_every_dataset_is_cf_clean(result):
    with h5py.File(result) as f:
        assert f.attrs["Conventions"] == "CF-1.10" and f.attrs["eqscan_schema_version"]
        assert f.attrs["jax_devices"].startswith("cpu")
        datasets = _datasets(f)
        assert "scan/equilibria/label" in datasets and "multistart/x" in datasets
        for name, ds in datasets.items():
            a = dict(ds.attrs)
            assert a.get("long_name"), f"{name}: no long_name"
            if name in MULTI_COLUMN:      # one unit per column, through the string coordinate
                dim = MULTI_COLUMN[name]
                assert "units" not in a and a["coordinates"] == f"{dim}_units"
                assert len(f[f"multistart/{dim}_units"]) == ds.shape[1]
                continue
            units = a.get("units")
            assert isinstance(units, str) and units.strip(), f"{name}: units {units!r}"
            assert " " not in units, f"{name}: {units!r} reads as a product of units"
            if "flag_meanings" in a:
                words = a["flag_meanings"].split(" ")
                n = len(np.atleast_1d(a.get("flag_values", a.get("flag_masks"))))
                assert len(words) == n and all(CF_WORD.match(w) for w in words), (name, words)


def test_result_and_log_are_readable_by_others(result):
    assert stat.S_IMODE(result.stat().st_mode) == 0o666 & ~_umask()
    log = result.with_suffix(".h5.log").read_text()
    assert re.search(r"INFO eqscan\.study: wrote .*tiny\.h5", log)
    assert "scan: " in log and "continuation: " in log and "multistart: " in log


def _umask():
    import os
    m = os.umask(0)
    os.umask(m)
    return m


def test_xarray_selects_columns_by_name(result):
    xr = pytest.importorskip("xarray")
    with xr.open_dataset(result, group="multistart", engine="h5netcdf") as ds, \
            h5py.File(result) as f:
        np.testing.assert_array_equal(ds.x.sel(unknown="alpha_rad").values, f["multistart/x"][:, 1])
        assert ds.unknown_units.sel(unknown="alpha_rad").item() == "rad"
        assert ds.starts.sel(coordinate="v_ft_s").coordinate_units.item() == "ft/s"
        np.testing.assert_array_equal(ds.starts.sel(coordinate="v_ft_s").values,
                                      f["multistart/starts"][:, 0])
    with xr.open_dataset(result, group="scan/equilibria", engine="h5netcdf") as ds:
        assert ds.label.dims == ("equilibrium",) and ds.label.attrs["units"] == "1"


def test_info_shows_the_device_and_json_has_everything(result, capsys):
    assert cli.main(["info", str(result)]) == 0
    assert re.search(r"^jax_devices: cpu", capsys.readouterr().out, re.M)
    assert cli.main(["info", str(result), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["attributes"]["eqscan_schema_version"] == "1.0"
    assert info["attributes"]["config"]["continuation"]["arclength"]["max_steps"] == 12
    with h5py.File(result) as f:
        np.testing.assert_array_equal(info["tables"]["equilibria"]["alpha_deg"]["values"],
                                      f["scan/equilibria/alpha_deg"][()])
        assert info["tables"]["clusters"]["V_mps"]["units"] == "m/s"


def test_csv_export_round_trips_against_the_file(result, tmp_path):
    from eqscan.export import read_csv
    assert cli.main(["export", str(result), "--csv", str(tmp_path)]) == 0
    with h5py.File(result) as f:
        eq = read_csv(tmp_path / "equilibria.csv")
        for name in ("alpha_deg", "beta_deg", "C_T", "residual", "n_unstable"):
            np.testing.assert_array_equal(eq[name][0], f[f"scan/equilibria/{name}"][()])
            assert eq[name][1] == f[f"scan/equilibria/{name}"].attrs["units"]
        assert eq["label"][0].tolist() == f["scan/equilibria/label"].asstr()[()].tolist()
        br = read_csv(tmp_path / "branches.csv")
        for label in f["continuation/branches"]:
            g = f[f"continuation/branches/{label}"]
            on = br["branch"][0] == label
            for name in ("V_e_mps", "T_N", "alpha_rad", "C_W", "stable"):
                np.testing.assert_array_equal(br[name][0][on], g[name][()])
        assert br["T_N"][1] == "N"
        sp = read_csv(tmp_path / "special_points.csv")
        assert set(sp["kind"][0]) >= {"start"}
        cl = read_csv(tmp_path / "clusters.csv")
        np.testing.assert_array_equal(cl["V_mps"][0], f["multistart/clusters/V_mps"][()])
        assert cl["V_mps"][1] == "m/s"


def _label_colours(monkeypatch, draw):
    """Draw a figure and return {text: colour} of its annotations."""
    import matplotlib.colors as mcolors
    from matplotlib.figure import Figure
    seen = {}
    real = Figure.savefig

    def spy(fig, *a, **k):
        for ax in fig.get_axes():
            for t in ax.texts:
                seen[t.get_text()] = mcolors.to_hex(t.get_color())
        return real(fig, *a, **k)
    monkeypatch.setattr(Figure, "savefig", spy)
    draw()
    return seen


def test_labels_are_coloured_by_stability(result, tmp_path, monkeypatch):
    import matplotlib.colors as mcolors
    from eqscan.io.multistart_file import read_multistart
    from eqscan.io.scan_file import read_equilibria
    from eqscan.plot.multistart import plot_multistart
    from eqscan.plot.scan import plot_fig1
    green, red = mcolors.to_hex("tab:green"), mcolors.to_hex("tab:red")
    eq = read_equilibria(result)
    seen = _label_colours(monkeypatch, lambda: plot_fig1(result, tmp_path / "f1.png"))
    assert len(eq["label"]) > 0
    for label, stable in zip(eq["label"], eq["stable"]):
        assert seen[label] == (green if stable else red), label
    cl = read_multistart(result)["clusters"]
    seen = _label_colours(monkeypatch, lambda: plot_multistart(result, tmp_path / "f3.png"))
    for k, stable in enumerate(cl["stable"]):
        text = next(t for t in seen if t == str(k) or t.startswith(f"{k} ("))
        assert seen[text] == (green if stable else red)


def test_branch_eigenvalues_in_per_second_put_the_flap_lags_at_their_time_constants(result,
                                                                                    tmp_path):
    """In 1/s the two flap lags sit at −1/k3 and −1/k6 at every point, whatever V_e; a wrong
    conversion from 1/t̂ (which scales with V_e) would move them along the branch."""
    from eqscan.config.schema import StudyConfig
    from eqscan.plot.eigen import branch_spectrum, plot_all_branch_eigenvalues
    ac = StudyConfig().aircraft
    with h5py.File(result) as f:
        label = sorted(f["continuation/branches"])[0]
    s = branch_spectrum(result, label)
    assert s["unit"] == "1/s" and s["eig"].shape[0] > 2
    flaps = np.sort(np.where(s["names"] == "flap lag", s["eig"].real, np.nan), axis=1)[:, :2]
    np.testing.assert_allclose(flaps, np.tile([-1 / ac.lef_k6_s, -1 / ac.lef_k3_s],
                                              (len(flaps), 1)), rtol=1e-6)
    pngs = plot_all_branch_eigenvalues(result, tmp_path)
    assert len(pngs) == 8 and all(p.stat().st_size > 10_000 for p in pngs)


def test_report_loads_in_headless_chromium(result, tmp_path):
    """The page loads without console errors, every image decodes, a screenshot is taken;
    a deliberately broken page is caught by the same checks (they can fail)."""
    if chromium_path() is None:
        pytest.skip("chromium not installed: apt-get update && apt-get install -y chromium")
    html = tmp_path / "report.html"
    assert cli.main(["report", str(result), "-o", str(html)]) == 0
    text = html.read_text()
    assert re.search(r"<(script|link)[^>]*(src|href)=\"(?!data:)", text) is None  # loads nothing
    (tmp_path / "broken.html").write_text('<html><body><img src="missing.png">'
                                          '<script>console.error("boom")</script></body></html>')
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=tmp_path)
    handler.log_message = lambda *a: None
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    base = f"http://127.0.0.1:{server.server_address[1]}"
    images_js = ("JSON.stringify(Array.from(document.images).map("
                 "i => [i.alt, i.complete, i.naturalWidth]))")
    try:
        with chromium() as open_page:
            results = {}
            for name in ("report.html", "broken.html"):
                page = open_page()
                for domain in ("Page", "Runtime", "Log"):
                    page.call(f"{domain}.enable")
                page.call("Emulation.setDeviceMetricsOverride", width=1280, height=900,
                          deviceScaleFactor=1, mobile=False)
                page.call("Page.navigate", url=f"{base}/{name}")
                page.wait_event("Page.loadEventFired")
                images = json.loads(page.call("Runtime.evaluate", expression=images_js,
                                              returnByValue=True)["result"]["value"])
                shot = base64.b64decode(page.call("Page.captureScreenshot", format="png")["data"])
                results[name] = (images, page.console_errors(), shot)
    finally:
        server.shutdown()
        server.server_close()
    images, errors, shot = results["report.html"]
    assert errors == []
    assert len(images) >= 1 + 8 + 1 + 1          # Fig. 1, 8 eigenvalue figures, Fig. 2, Fig. 3
    assert all(ok and width > 0 for _, ok, width in images), images
    assert shot[:8] == b"\x89PNG\r\n\x1a\n" and len(shot) > 20_000
    (tmp_path / "report.png").write_bytes(shot)
    b_images, b_errors, _ = results["broken.html"]
    assert b_images[0][2] == 0 and any("boom" in e for e in b_errors)
