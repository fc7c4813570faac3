"""F-16 aircraft data (TP-1538), the ISA atmosphere, and the paper's nondimensional groups.

Imperial source values (README of the tables) converted exactly to SI. The paper leaves
the c.g., the air density and T_max open; here they are inputs with documented defaults:
c.g. at the tables' reference 0.35 c̄, sea-level ISA, T_max = 20,000 lbf (88.96 kN, the
sea-level maximum static thrust of the F100 model used with these data).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from eqscan._settings import ConfigError, check_settings, setting

SLUG_KG = 14.59390294
FT_M = 0.3048
SLUGFT2_KGM2 = SLUG_KG * FT_M**2
LBF_N = 4.4482216152605
G0 = 9.80665

ISA_RHO0 = 1.225          # kg/m³
ISA_T0 = 288.15           # K
ISA_LAPSE = 0.0065        # K/m
ISA_EXP = G0 / (287.05287 * ISA_LAPSE) - 1.0   # 4.2559


def isa_density(altitude_m: float) -> float:
    """ISA troposphere density ρ(h) = ρ₀ (1 − L h/T₀)^(g/(R L) − 1), kg/m³, 0 ≤ h ≤ 11 km."""
    return ISA_RHO0 * (1.0 - ISA_LAPSE * altitude_m / ISA_T0) ** ISA_EXP


@dataclasses.dataclass(frozen=True)
class Aircraft:
    """Mass, geometry, inertia, engine and atmosphere (SI units; the LEF law in s and deg).

    ``density_kgm3 = 0`` means: ISA density at ``altitude_m``. LEF law (Eq. 7, TP-1538):
    δ_lc' = (k1 α̇ + k2 α − δ_lc)/k3, δ_l' = (δ_lc + k5 − δ_l)/k6 with α in degrees; the
    Mach term k4 M² is neglected, as in the paper.
    """

    mass_kg: float = setting(636.94 * SLUG_KG, lo=1.0, unit="kg")
    S_m2: float = setting(300.0 * FT_M**2, lo=1e-3, unit="m^2")
    b_m: float = setting(30.0 * FT_M, lo=1e-3, unit="m")
    cbar_m: float = setting(11.32 * FT_M, lo=1e-3, unit="m")
    Ix_kgm2: float = setting(9496.0 * SLUGFT2_KGM2, lo=1e-3, unit="kg m^2")
    Iy_kgm2: float = setting(55814.0 * SLUGFT2_KGM2, lo=1e-3, unit="kg m^2")
    Iz_kgm2: float = setting(63100.0 * SLUGFT2_KGM2, lo=1e-3, unit="kg m^2")
    Ixz_kgm2: float = setting(982.0 * SLUGFT2_KGM2, unit="kg m^2")
    H_engine_kgm2s: float = setting(160.0 * SLUGFT2_KGM2, unit="kg m^2/s")
    x_cg: float = setting(0.35, lo=0.1, hi=0.6, unit="cbar", doc="c.g. position, fraction of c̄")
    altitude_m: float = setting(0.0, lo=0.0, hi=11000.0, unit="m", doc="ISA altitude")
    density_kgm3: float = setting(0.0, lo=0.0, hi=2.0, unit="kg/m^3",
                                  doc="air density; 0 = ISA at altitude_m")
    T_max_N: float = setting(20000.0 * LBF_N, lo=0.0, unit="N", doc="maximum thrust")
    g_mps2: float = setting(G0, lo=0.0, unit="m/s^2")
    lef_k1_s: float = setting(2 * 1.38 / 7.25, unit="s")
    lef_k2: float = setting(1.38, unit="deg/deg")
    lef_k3_s: float = setting(1 / 7.25, lo=1e-6, unit="s")
    lef_k5_deg: float = setting(1.45, unit="deg")
    lef_k6_s: float = setting(0.136, lo=1e-6, unit="s")

    def __post_init__(self):
        check_settings(self, "aircraft.")
        if self.Ix_kgm2 * self.Iz_kgm2 <= self.Ixz_kgm2**2:
            raise ConfigError(f"aircraft.Ixz_kgm2 = {self.Ixz_kgm2}: need Ix Iz > Ixz^2")

    @property
    def rho_kgm3(self) -> float:
        return self.density_kgm3 if self.density_kgm3 > 0 else isa_density(self.altitude_m)

    @property
    def weight_N(self) -> float:
        return self.mass_kg * self.g_mps2

    def speed_from_CW(self, C_W):
        """V_e = √(m g / (½ ρ S C_W)), m/s."""
        return jnp.sqrt(self.weight_N / (0.5 * self.rho_kgm3 * self.S_m2 * C_W))

    def CW_from_speed(self, V_e_mps):
        """C_W = m g / (½ ρ V_e² S)."""
        return self.weight_N / (0.5 * self.rho_kgm3 * V_e_mps**2 * self.S_m2)

    def nondim(self, C_W=0.0) -> "NondimParams":
        """The paper's groups at weight coefficient C_W (C_W = 0: V_e → ∞, h = 0).

        h = 4H √C_W / (b² √(2 ρ S m g)) and the LEF time constants k̂ = k·2V_e/c̄ follow
        V_e; k̂ is +inf at C_W = 0 (equilibria do not depend on it).
        """
        rho, S, b, c = self.rho_kgm3, self.S_m2, self.b_m, self.cbar_m
        C_W = jnp.asarray(C_W, dtype=jnp.float64)
        h = 4 * self.H_engine_kgm2s * jnp.sqrt(C_W) / (b**2 * jnp.sqrt(2 * rho * S * self.weight_N))
        t_ref = jnp.where(C_W > 0, 2 * self.speed_from_CW(jnp.where(C_W > 0, C_W, 1.0)) / c, jnp.inf)
        lat, lon = rho * S * (b / 2) ** 3, rho * S * (c / 2) ** 3
        return NondimParams(
            A=b / c, mu=2 * self.mass_kg / (rho * S * c),
            Ix=self.Ix_kgm2 / lat, Iy=self.Iy_kgm2 / lon, Iz=self.Iz_kgm2 / lat,
            Ixz=self.Ixz_kgm2 / lat, h=h, C_W=C_W,
            k1=self.lef_k1_s * t_ref, k2=self.lef_k2, k3=self.lef_k3_s * t_ref,
            k5=self.lef_k5_deg, k6=self.lef_k6_s * t_ref, x_cg=self.x_cg)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class NondimParams:
    """Nondimensional groups of Eqs. (1)–(8) (nomenclature of the paper).

    A = b/c̄; μ = 2m/(ρSc̄); I_x, I_z, I_xz over ρS(b/2)³, I_y over ρS(c̄/2)³;
    h = 4H/(ρSb²V_e); C_W = mg/(½ρV_e²S); k1, k3, k6 LEF times in units of c̄/(2V_e);
    k2 (deg/deg), k5 (deg); x_cg (fraction of c̄). All leaves are JAX scalars, so C_W can
    vary inside jitted code.
    """

    A: jax.Array
    mu: jax.Array
    Ix: jax.Array
    Iy: jax.Array
    Iz: jax.Array
    Ixz: jax.Array
    h: jax.Array
    C_W: jax.Array
    k1: jax.Array
    k2: jax.Array
    k3: jax.Array
    k5: jax.Array
    k6: jax.Array
    x_cg: jax.Array

