"""HDF5 layout of the zero-gravity scan (group ``/scan``), written and read back.

::

    /scan                       attrs: n_controls, sweep_keys (JSON), grid settings
      alpha_deg (alpha_deg)     dimension scale, deg
      beta_deg (beta_deg)       dimension scale, deg
      root (root)               1, 2: p₁ = (−L2 + √Δ)/2L1, p₂ = (−L2 − √Δ)/2L1
      case (case)               flat index of (sweep point, control vector), C order
      da_deg, de_deg, dr_deg (case)
      sweep_<key> (case)        value of each --sweep key for that case
      control (control)         index of the control vector within a sweep point
      sw_<key> (sw_<key>)       one dimension per --sweep key (dots become '_'), its values
      sigma_q, sigma_r, p_hat, q_hat, r_hat (sw_..., control, root, alpha_deg, beta_deg)
      delta (sw_..., control, alpha_deg, beta_deg)      L2² − 4 L1 L3
      flags (sw_..., control, root, alpha_deg, beta_deg) uint8 bit mask (flag_masks/meanings)
      equilibria/               one row per equilibrium, dimension ``equilibrium``
        control_index (= case), root, label, alpha_deg, beta_deg, p_hat, q_hat, r_hat,
        lef_cmd_deg, lef_deg, C_T, residual, delta, n_unstable, stable, symmetric,
        range_flags, eig_real (equilibrium, mode), eig_imag (equilibrium, mode)

Fields are NaN exactly where ``flags`` has an unusable bit (no real root, singular,
non-finite); the grid fields are absent when the scan ran with store_fields = false.
"""

from __future__ import annotations

import json

import h5py
import numpy as np

from eqscan.io.hdf5 import check_schema, make_dimension, write_array, write_mask
from eqscan.model.eom import STATE_COLUMNS
from eqscan.scan.grid import FLAG_MEANINGS
from eqscan.scan.labels import equilibrium_labels
from eqscan.scan.refine import Y_NAMES

def _in_degrees(name: str, units: str, long_name: str) -> tuple[str, str, str]:
    return (name[:-4] + "_deg", "deg", long_name) if units == "rad" else (name, units, long_name)


# the 7th-order state y (refine.Y_NAMES) as the file stores it: angles in degrees
_STATE_COLUMNS = tuple(_in_degrees(*{c[0]: c for c in STATE_COLUMNS}[name])
                       for name in Y_NAMES)


def sweep_dim(key: str) -> str:
    return "sw_" + key.replace(".", "_")


def write_scan(root: h5py.Group, alpha_deg, beta_deg, controls: np.ndarray,
               sweep: dict[str, np.ndarray], fields: dict[str, np.ndarray] | None,
               eq: dict, attrs: dict, sweep_axes: dict[str, np.ndarray] | None = None,
               sweep_units: dict[str, str] | None = None
               ) -> h5py.Group:
    """Write the scan group. controls (cases, 3); sweep key -> (cases,) values; fields
    stacked on cases, reshaped to (n_sweep_1, …, K, …) with ``sweep_axes`` (key -> values)."""
    g = root.create_group("scan")
    make_dimension(g, "alpha_deg", alpha_deg, "deg", "angle of attack")
    make_dimension(g, "beta_deg", beta_deg, "deg", "sideslip angle")
    make_dimension(g, "root", np.array([1, 2], np.int8), "1", "root of Eq. (18)")
    n_cases = controls.shape[0]
    sweep_axes = sweep_axes or {}
    n_points = int(np.prod([len(v) for v in sweep_axes.values()])) if sweep_axes else 1
    K = n_cases // n_points
    make_dimension(g, "case", np.arange(n_cases), "1", "case index (sweep point, control)")
    make_dimension(g, "control", np.arange(K), "1", "control vector index")
    for key, values in sweep_axes.items():
        make_dimension(g, sweep_dim(key), np.asarray(values, float), (sweep_units or {}).get(key, "1"),
                       f"swept {key}")
    for i, name in enumerate(("da_deg", "de_deg", "dr_deg")):
        write_array(g, name, controls[:, i], units="deg", long_name=name[:2] + " deflection",
                    dims=("case",))
    for key, values in sweep.items():
        write_array(g, f"sweep_{key}", np.asarray(values, float), units=(sweep_units or {}).get(key, "1"),
                    long_name=f"swept value of {key}", dims=("case",))
    g.attrs["sweep_keys"] = json.dumps(list(sweep))
    lead_shape = tuple(len(v) for v in sweep_axes.values()) + (K,)
    lead_dims = tuple(sweep_dim(k) for k in sweep_axes) + ("control",)
    for k, v in attrs.items():
        g.attrs[k] = v
    if fields:
        fields = {k: v.reshape(lead_shape + v.shape[1:]) for k, v in fields.items()}
        dims4 = lead_dims + ("root", "alpha_deg", "beta_deg")
        meta = {"sigma_q": ("1", "sigma_q = dq/dt (Eq. 5, Eq. 22)"),
                "sigma_r": ("1", "sigma_r = dr/dt (Eq. 6, Eq. 22)"),
                "p_hat": ("1", "root p of Eq. (18)"), "q_hat": ("1", "q from Eq. (12)"),
                "r_hat": ("1", "r from Eq. (12)")}
        for name, (units, long_name) in meta.items():
            write_array(g, name, fields[name], units=units, long_name=long_name, dims=dims4,
                        compression="gzip")
        write_array(g, "delta", fields["delta"], units="1",
                    long_name="discriminant L2^2 - 4 L1 L3",
                    dims=lead_dims + ("alpha_deg", "beta_deg"), compression="gzip")
        ds = write_array(g, "flags", fields["flags"], units="1", long_name="field flags (bit mask)",
                         dims=dims4, compression="gzip")
        masks = sorted(k for k in FLAG_MEANINGS if k)
        ds.attrs["flag_masks"] = np.asarray(masks, np.uint8)
        ds.attrs["flag_meanings"] = " ".join(FLAG_MEANINGS[m] for m in masks)
    _write_equilibria(g, eq)
    return g


def _write_equilibria(g: h5py.Group, eq: dict) -> None:
    e = g.create_group("equilibria")
    n = len(eq["root"])
    make_dimension(e, "equilibrium", np.arange(n), "1", "equilibrium index")
    make_dimension(e, "mode", np.arange(eq["eigenvalues"].shape[1]), "1", "eigenvalue index")
    write_array(e, "control_index", eq["control_index"], units="1",
                long_name="control vector index", dims=("equilibrium",))
    write_array(e, "root", eq["root"], units="1", long_name="root of Eq. (18), 1 or 2",
                dims=("equilibrium",))
    write_array(e, "label", equilibrium_labels(eq).astype(str), units="1", dims=("equilibrium",),
                long_name="equilibrium label: A, B, ... by increasing alpha per case, S1, ... symmetric")
    y = eq["y"].copy()
    y[:, :2] = np.rad2deg(y[:, :2])
    for j, (name, units, long_name) in enumerate(_STATE_COLUMNS):
        write_array(e, name, y[:, j], units=units, long_name=long_name, dims=("equilibrium",))
    cols = {"C_T": ("1", "thrust coefficient T/(0.5 rho V_e^2 S)"),
            "residual": ("1", "max residual of the 7th-order system"),
            "delta": ("1", "discriminant of Eq. (18)"),
            "n_unstable": ("1", "eigenvalues with positive real part"),
            "range_flags": ("1", "eqscan.model.aero range flags (bit mask)")}
    for name, (units, long_name) in cols.items():
        write_array(e, name, eq[name], units=units, long_name=long_name, dims=("equilibrium",))
    for name in ("stable", "symmetric"):
        write_mask(e, name, eq[name], {0: "false", 1: "true"}, dims=("equilibrium",))
    for part in ("real", "imag"):
        write_array(e, f"eig_{part}", getattr(eq["eigenvalues"], part), units="1/t_hat",
                    long_name=f"{part} part of the 7th-order eigenvalues (time c/2V_ref)",
                    dims=("equilibrium", "mode"))


def case_index(g: h5py.Group, case: int) -> tuple:
    """Index of a flat case into the (sweep..., control) leading axes of the fields."""
    lead = g["sigma_q"].shape[:-3]
    return np.unravel_index(case, lead)


def read_equilibria(path_or_group) -> dict[str, np.ndarray]:
    """The /scan/equilibria table as a dict of arrays (labels decoded)."""
    def read(g):
        check_schema(g)
        e = g["scan/equilibria"] if "scan" in g else g["equilibria"]
        out = {k: e[k][()] for k in e.keys()}
        out["label"] = np.array([s.decode() if isinstance(s, bytes) else s for s in out["label"]])
        return out
    if isinstance(path_or_group, h5py.Group):
        return read(path_or_group)
    with h5py.File(path_or_group, "r") as f:
        return read(f)


def read_seeds(path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(controls (cases, 3), equilibria with ``y`` (N, 7) in rad/1/deg and labels) from a
    scan file, as seeds for the continuation."""
    eq = read_equilibria(path)
    with h5py.File(path, "r") as f:
        g = f["scan"]
        controls = np.stack([g[n][()] for n in ("da_deg", "de_deg", "dr_deg")], axis=1)
    y = np.stack([eq[name] for name, _, _ in _STATE_COLUMNS], axis=1)
    y[:, :2] = np.deg2rad(y[:, :2])
    eq["y"] = y
    return controls, eq
