"""The F-16 model written again without eqscan or JAX, for the baselines of the harness.

Two ports of the same mathematics, each the way a user would write it:

* :class:`NumpyGridModel` — NumPy, vectorised over the α–β grid: the C¹ Hermite fits of
  :mod:`eqscan.model.spline` (Bessel slopes, C¹ hold outside the axes) ported to NumPy,
  each table evaluated on the grid as W_α T W_βᵀ, the README build-up, Eqs. (13)–(22)
  in the paper's form, the flags and the crossing cells. It reproduces eqscan's σ fields
  (the harness records the largest difference), so it times the same algorithm.
* :class:`ScipyPointModel` — plain Python per point, the tables interpolated with
  ``scipy.interpolate`` (interpolating bicubic ``RectBivariateSpline`` on (α, β), cubic
  ``CubicSpline`` on 1-D tables, queries clipped to the axes, 3-D tables sliced at the
  fixed δe). Its values differ from eqscan's C¹ Hermite fit by the interpolation error;
  it is the model the SciPy-loop baselines (scan, ``least_squares`` multistart, ``root``
  continuation) evaluate.

Only data come from eqscan: the TP-1538 tables (:class:`eqscan.model.tables.TableSet`)
and the nondimensional groups as plain floats.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import CubicSpline, RectBivariateSpline

from eqscan.model.aero import derived_tables  # the node increments: plain NumPy, shared
from eqscan.model.tables import TABLE_SPECS     # data only: which axes a table has

X_CG_REF = 0.35
LEF_MAX_DEG = 25.0


# ------------------------------------------------------------------ C¹ Hermite fit (NumPy)
def bessel_slopes(x: np.ndarray) -> np.ndarray:
    """D (n, n): three-point slopes d = D y (one-sided three-point ones at the ends)."""
    x = np.asarray(x, float)
    n, h = x.size, np.diff(x)
    D = np.zeros((n, n))
    for k in range(1, n - 1):
        h0, h1 = h[k - 1], h[k]
        D[k, k - 1:k + 2] = (-h1 / (h0 * (h0 + h1)), (h1 / h0 - h0 / h1) / (h0 + h1),
                             h0 / (h1 * (h0 + h1)))
    h0, h1 = h[0], h[1]
    D[0, :3] = (-(2 * h0 + h1) / (h0 * (h0 + h1)), (h0 + h1) / (h0 * h1), -h0 / (h1 * (h0 + h1)))
    h0, h1 = h[-1], h[-2]
    D[-1, -3:] = (h0 / (h1 * (h0 + h1)), -(h0 + h1) / (h0 * h1), (2 * h0 + h1) / (h0 * (h0 + h1)))
    return D


def hermite_weights(knots: np.ndarray, D: np.ndarray, x) -> np.ndarray:
    """Cardinal weights (..., n) of the C¹ fit at x (table units), hold beyond the ends."""
    x = np.asarray(x, float)
    n = knots.size
    xc = np.clip(x, knots[0], knots[-1])
    k = np.clip(np.searchsorted(knots, xc, side="right") - 1, 0, n - 2)
    h = knots[k + 1] - knots[k]
    t = (xc - knots[k]) / h
    t2, t3 = t * t, t * t * t
    W = ((t3 - 2 * t2 + t) * h)[..., None] * D[k] + ((t3 - t2) * h)[..., None] * D[k + 1]
    rows = np.indices(x.shape)
    np.add.at(W, (*rows, k), 2 * t3 - 3 * t2 + 1)
    np.add.at(W, (*rows, k + 1), -2 * t3 + 3 * t2)
    ramp = lambda d, w: np.clip(d, 0.0, w) - np.clip(d, 0.0, w) ** 2 / (2 * w)
    lo = ramp(knots[0] - x, knots[1] - knots[0])
    hi = ramp(x - knots[-1], knots[-1] - knots[-2])
    return W + hi[..., None] * D[-1] - lo[..., None] * D[0]


def smooth_clip(x, lo, hi, blend):
    """The C¹ limiter of the flap (quadratic blends of half-width ``blend``)."""
    up = np.clip(x - hi + blend, 0.0, 2 * blend)
    down = np.clip(lo + blend - x, 0.0, 2 * blend)
    return np.clip(x, lo - blend, hi + blend) - up * up / (4 * blend) + down * down / (4 * blend)


def build_up(v, beta_deg, d_lef, d_a, d_r, x_cg, cbar_over_b) -> dict:
    """Eq. (9) coefficients from table values ``v`` (README build-up, written out)."""
    arm = X_CG_REF - x_cg
    Cz0 = v["cz"] + (v["cz_lef"] - v["cz_de0"]) * d_lef
    Czq = v["czq"] + v["dczq_lef"] * d_lef
    Cy0 = (v["cy"] + (v["cy_lef"] - v["cy"]) * d_lef
           + (v["dcy_a20"] + (v["cy_a20_lef"] - v["dcy_a20"]) * d_lef) * d_a + v["dcy_r30"] * d_r)
    Cyp = v["cyp"] + v["dcyp_lef"] * d_lef
    Cyr = v["cyr"] + v["dcyr_lef"] * d_lef
    out = {}
    for c in ("cl", "cn"):
        out[c] = (v[c] + (v[f"{c}_lef"] - v[f"{c}_de0"]) * d_lef
                  + (v[f"d{c}_a20"] + (v[f"{c}_a20_lef"] - v[f"d{c}_a20"]) * d_lef) * d_a
                  + v[f"d{c}_r30"] * d_r + v[f"d{c}b"] * beta_deg)
        out[c + "p"] = v[f"{c}p"] + v[f"d{c}p_lef"] * d_lef
        out[c + "r"] = v[f"{c}r"] + v[f"d{c}r_lef"] * d_lef
    yaw_arm = arm * cbar_over_b
    return dict(
        Cx0=v["cx"] + (v["cx_lef"] - v["cx_de0"]) * d_lef, Cy0=Cy0, Cz0=Cz0, Cl0=out["cl"],
        Cm0=v["cm"] * v["eta_el"] + Cz0 * arm + (v["cm_lef"] - v["cm_de0"]) * d_lef + v["dcm"],
        Cn0=out["cn"] - Cy0 * yaw_arm, Cxq=v["cxq"] + v["dcxq_lef"] * d_lef, Czq=Czq,
        Cmq=v["cmq"] + v["dcmq_lef"] * d_lef + Czq * arm, Cyp=Cyp, Cyr=Cyr,
        Clp=out["clp"], Clr=out["clr"], Cnp=out["cnp"] - Cyp * yaw_arm,
        Cnr=out["cnr"] - Cyr * yaw_arm)


# ------------------------------------------------------------------ reduced model (NumPy)
def reduced_sigma(c: dict, ca, sa, cb, sb, tb, P: dict):
    """Eqs. (13)–(22) in the paper's form: (p, q, r, σ_q, σ_r) (2, ...) and Δ, D, E, L1."""
    two_mu, two_mu_A = 2 * P["mu"], 2 * P["mu"] / P["A"]
    D = two_mu * ca * cb + c["Czq"]
    E = two_mu_A * ca * cb - c["Cyr"]
    R0 = c["Cy0"] / E
    Rp = (two_mu_A * sa * cb + c["Cyp"]) / E
    C = sa * tb * E / D
    Q0 = C * R0 - (c["Cz0"] + c["Cy0"] * sa * tb) / D
    Qp = (two_mu_A * ca**2 * sb - c["Cyp"] * sa * tb) / D + C * Rp
    A, Ixz = P["A"], P["Ixz"]
    K = P["Iy"] / A**3 - P["Iz"]
    L1 = K * Qp * Rp + Ixz * Qp
    L2 = K * (Q0 * Rp + Qp * R0) + Ixz * Q0 + (c["Clp"] + c["Clr"] * Rp) / A
    L3 = K * Q0 * R0 + (c["Cl0"] + c["Clr"] * R0) / A
    delta = L2 * L2 - 4 * L1 * L3
    with np.errstate(all="ignore"):
        sq_d = np.sqrt(np.maximum(delta, 0.0))
        s = np.where(L2 >= 0, 1.0, -1.0)
        big = -(L2 + s * sq_d) / 2
        big = np.where(big == 0, np.finfo(float).tiny, big)
        ra, rb = big / L1, L3 / big
        p = np.stack([np.where(s > 0, rb, ra), np.where(s > 0, ra, rb)])
        q, r = Q0 + Qp * p, R0 + Rp * p
        Cm = c["Cm0"] + c["Cmq"] * q
        Cn = c["Cn0"] + c["Cnp"] * p + c["Cnr"] * r
        sigma_q = (A * (P["Iz"] - P["Ix"]) * p * r + A * Ixz * (r**2 - p**2) + Cm) / P["Iy"]
        sigma_r = ((P["Ix"] - P["Iy"] / A**3) * p * q - Ixz * q * r + Cn / A) / P["Iz"]
    return dict(p=p, q=q, r=r, sigma_q=sigma_q, sigma_r=sigma_r, delta=delta, D=D, E=E, L1=L1)


def crossing_cells(sq, sr, ok):
    """Cells crossed by both zero contours (≥ 2 usable corners with both signs)."""
    def change(s):
        corners = [(s[:-1, :-1], ok[:-1, :-1]), (s[1:, :-1], ok[1:, :-1]),
                   (s[:-1, 1:], ok[:-1, 1:]), (s[1:, 1:], ok[1:, 1:])]
        lo = np.min([np.where(o, v, np.inf) for v, o in corners], axis=0)
        hi = np.max([np.where(o, v, -np.inf) for v, o in corners], axis=0)
        return (lo <= 0) & (hi >= 0) & (sum(o.astype(int) for _, o in corners) >= 2)
    return change(sq) & change(sr)


class NumpyGridModel:
    """σ fields on a tensor α–β grid, vectorised NumPy (the eqscan algorithm, no JAX)."""

    def __init__(self, tables, P: dict, lef_blend_deg: float = 1.0):
        self.ax = {k: np.asarray(v, float) for k, v in tables.axes.items()}
        self.D = {k: bessel_slopes(v) for k, v in self.ax.items()}
        self.t = derived_tables(tables)
        self.P, self.blend = P, lef_blend_deg

    def _w(self, axis, x):
        return hermite_weights(self.ax[axis], self.D[axis], x)

    def coefficients(self, alpha_deg, beta_deg, da_deg=0.0, de_deg=0.0, dr_deg=0.0):
        """Eq. (9) coefficients on the grid alpha_deg (Na,) × beta_deg (Nb,), flap scheduled."""
        W = {"ALPHA1": self._w("ALPHA1", alpha_deg), "ALPHA2": self._w("ALPHA2", alpha_deg),
             "BETA1": self._w("BETA1", beta_deg), "DH1": self._w("DH1", de_deg),
             "DH2": self._w("DH2", de_deg)}
        axes_of = derived_axes()
        v = {}
        for key, T in self.t.items():
            names = axes_of[key]
            if len(names) == 3:
                T = T @ W[names[2]]
            if len(names) >= 2:
                v[key] = W[names[0]] @ T @ W["BETA1"].T
            elif names[0] == "DH1":
                v[key] = W["DH1"] @ T
            else:
                v[key] = (W[names[0]] @ T)[:, None]
        lef = smooth_clip(self.P["k5"] + self.P["k2"] * np.asarray(alpha_deg), 0.0, LEF_MAX_DEG,
                          self.blend)
        d_lef = (1.0 - lef / LEF_MAX_DEG)[:, None]
        return build_up(v, np.asarray(beta_deg)[None, :], d_lef, da_deg / 21.5, dr_deg / 30.0,
                        self.P["x_cg"], 1.0 / self.P["A"])

    def fields(self, alpha_deg, beta_deg, controls=(0.0, 0.0, 0.0)) -> dict:
        """σ_q, σ_r, p, q, r (2, Na, Nb) NaN where unusable, Δ, flags and crossing cells."""
        a, b = np.deg2rad(alpha_deg)[:, None], np.deg2rad(beta_deg)[None, :]
        c = self.coefficients(alpha_deg, beta_deg, *controls)
        f = reduced_sigma(c, np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.tan(b), self.P)
        P = self.P
        sing = ((np.abs(f["D"]) < 1e-10 * 2 * P["mu"]) | (np.abs(f["E"]) < 1e-10 * 2 * P["mu"] / P["A"])
                | (np.abs(f["L1"]) < 1e-300))
        a1, b1 = self.ax["ALPHA1"], self.ax["BETA1"]
        al, be = np.asarray(alpha_deg)[:, None], np.asarray(beta_deg)[None, :]
        out = (al < a1[0]) | (al > a1[-1]) | (be < b1[0]) | (be > b1[-1])
        base = (np.where(f["delta"] < 0, 1, 0) | np.where(sing, 2, 0)
                | np.where(np.abs(np.cos(a)) < 1e-3, 4, 0) | np.where(out, 8, 0))
        with np.errstate(invalid="ignore"):
            finite = np.isfinite(f["sigma_q"]) & np.isfinite(f["sigma_r"]) & np.isfinite(f["p"])
        flags = (base[None] | np.where(finite, 0, 16)).astype(np.uint8)
        usable = (flags & (1 | 2 | 16)) == 0
        res = {k: np.where(usable, f[k], np.nan) for k in ("sigma_q", "sigma_r", "p", "q", "r")}
        res["cells"] = np.stack([crossing_cells(res["sigma_q"][k], res["sigma_r"][k], usable[k])
                                 for k in range(2)])
        res.update(delta=np.broadcast_to(f["delta"], flags.shape[1:]), flags=flags)
        return res


def derived_axes() -> dict[str, tuple[str, ...]]:
    """Axis names of every table of :func:`eqscan.model.aero.derived_tables`: those of
    TP-1538 (``TABLE_SPECS``), the δe = 0 slices and the rudder/aileron increments."""
    axes_of = {k: TABLE_SPECS[k][1] for k in TABLE_SPECS}
    for c in ("cx", "cz", "cm", "cn", "cl"):
        axes_of[f"{c}_de0"] = axes_of[c][:2]
    for c in ("cy", "cn", "cl"):
        axes_of[f"d{c}_r30"] = axes_of[f"d{c}_a20"] = ("ALPHA1", "BETA1")
    return axes_of


# ------------------------------------------------------------------ SciPy per point
class ScipyPointModel:
    """Per-point model on ``scipy.interpolate`` splines at fixed controls (module docstring)."""

    def __init__(self, tables, controls_deg=(0.0, 0.0, 0.0), lef_blend_deg: float = 1.0):
        ax = {k: np.asarray(v, float) for k, v in tables.axes.items()}
        da, de, dr = (float(u) for u in controls_deg)
        t = derived_tables(tables)
        axes_of = derived_axes()
        self.lo_hi = {k: (v[0], v[-1]) for k, v in ax.items()}
        self.s2, self.s1, self.const = {}, {}, {}
        for key, T in t.items():
            names = axes_of[key]
            if len(names) == 3:            # slice at δe, linear in δe (exact at the nodes)
                T = np.stack([np.interp(de, ax[names[2]], T[i, j]) for i in range(T.shape[0])
                              for j in range(T.shape[1])]).reshape(T.shape[:2])
            if len(names) >= 2:
                self.s2[key] = (RectBivariateSpline(ax[names[0]], ax["BETA1"], T, kx=3, ky=3, s=0),
                                names[0])
            elif names[0] == "DH1":
                self.const[key] = float(np.interp(de, ax["DH1"], T))
            else:
                self.s1[key] = (CubicSpline(ax[names[0]], T), names[0])
        self.d_a, self.d_r, self.blend = da / 21.5, dr / 30.0, lef_blend_deg

    def _clip(self, axis, x):
        lo, hi = self.lo_hi[axis]
        return min(max(x, lo), hi)

    def coefficients(self, alpha_deg: float, beta_deg: float, lef_deg: float, x_cg: float,
                     cbar_over_b: float) -> dict:
        b = self._clip("BETA1", beta_deg)
        v = dict(self.const)
        for key, (spl, axis) in self.s2.items():
            v[key] = float(spl.ev(self._clip(axis, alpha_deg), b))
        for key, (spl, axis) in self.s1.items():
            v[key] = float(spl(self._clip(axis, alpha_deg)))
        lef = float(smooth_clip(lef_deg, 0.0, LEF_MAX_DEG, self.blend))
        return build_up(v, beta_deg, 1.0 - lef / LEF_MAX_DEG, self.d_a, self.d_r, x_cg, cbar_over_b)

    # --- the scan: σ at one grid point
    def sigma(self, alpha_rad: float, beta_rad: float, P: dict):
        """(σ_q, σ_r) of both roots at one (α, β) (zero gravity, flap scheduled)."""
        a_deg, b_deg = math.degrees(alpha_rad), math.degrees(beta_rad)
        c = self.coefficients(a_deg, b_deg, P["k5"] + P["k2"] * a_deg, P["x_cg"], 1.0 / P["A"])
        f = reduced_sigma(c, math.cos(alpha_rad), math.sin(alpha_rad), math.cos(beta_rad),
                          math.sin(beta_rad), math.tan(beta_rad), P)
        return f["sigma_q"], f["sigma_r"]

    # --- the complete model, Eqs. (1)–(8), at unit LEF times (equilibrium residuals)
    def rhs(self, x, C_T: float | None, C_W: float, P: dict, return_thrust: bool = False):
        """dx/dt̂ (10,); C_T None: the thrust that makes v̇ = 0 (then row 0 is zero).
        ``return_thrust``: (dx/dt̂, C_T)."""
        v, al, be, p, q, r, lef_cmd, lef, th, ph = x
        c = self.coefficients(math.degrees(al), math.degrees(be), lef, P["x_cg"], 1.0 / P["A"])
        Cx = c["Cx0"] + c["Cxq"] * q / v
        Cy = c["Cy0"] + (c["Cyp"] * p + c["Cyr"] * r) / v
        Cz = c["Cz0"] + c["Czq"] * q / v
        Cl = c["Cl0"] + (c["Clp"] * p + c["Clr"] * r) / v
        Cm = c["Cm0"] + c["Cmq"] * q / v
        Cn = c["Cn0"] + (c["Cnp"] * p + c["Cnr"] * r) / v
        ca, sa, cb, sb, tb = math.cos(al), math.sin(al), math.cos(be), math.sin(be), math.tan(be)
        gx, gy, gz = -math.sin(th), math.cos(th) * math.sin(ph), math.cos(th) * math.cos(ph)

        def proj(fx, fy, fz):
            return (fx * ca * cb + fy * sb + fz * sa * cb, fz * ca - fx * sa,
                    -fx * ca * sb + fy * cb - fz * sa * sb)
        aV, an, a_s = proj(Cx, Cy, Cz)
        gV, gn, gs = proj(gx, gy, gz)
        if C_T is None:
            C_T = -(v**2 * aV + C_W * gV) / (ca * cb)
        tV, tn, ts = proj(C_T, 0.0, 0.0)
        A, mu, Ix, Iy, Iz, Ixz, h = (P[k] for k in ("A", "mu", "Ix", "Iy", "Iz", "Ixz", "h"))
        v_dot = (v**2 * aV + tV + C_W * gV) / (2 * mu)
        a_dot = q - (r * sa + p * ca) * tb / A + (v * an + (tn + C_W * gn) / v) / (2 * mu * cb)
        b_dot = (p * sa - r * ca) / A + (v * a_s + (ts + C_W * gs) / v) / (2 * mu)
        roll = (Iy / A**3 - Iz) * q * r + Ixz * p * q + v**2 * Cl / A
        yaw = (Ix - Iy / A**3) * p * q - Ixz * q * r + h * q + v**2 * Cn / A
        det = Ix * Iz - Ixz**2
        p_dot, r_dot = (Iz * roll + Ixz * yaw) / det, (Ix * yaw + Ixz * roll) / det
        q_dot = (A * (Iz - Ix) * p * r + A * Ixz * (r**2 - p**2) - A * h * r + v**2 * Cm) / Iy
        lc_dot = P["k2"] * math.degrees(al) - lef_cmd          # k1 = 0, k3 = k6 = 1
        l_dot = lef_cmd + P["k5"] - lef
        th_dot = q * math.cos(ph) - r * math.sin(ph) / A
        ph_dot = (p + (A * q * math.sin(ph) + r * math.cos(ph)) * math.tan(th)) / A
        f = np.array([v_dot, a_dot, b_dot, p_dot, q_dot, r_dot, lc_dot, l_dot, th_dot, ph_dot])
        return (f, C_T) if return_thrust else f
