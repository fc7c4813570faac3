"""The study configuration: one TOML file, one frozen dataclass per table.

``configs/paper.toml`` is the paper's case. Every key, its type, range and unit is
declared here or in the settings class it embeds; ``eqscan run --help`` and
docs/cli.md list them.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from eqscan._settings import ConfigError, check_settings, setting
from eqscan.certify.prune import PruneSettings
from eqscan.continuation.equilibrium import EquilibriumContinuationSettings
from eqscan.model.aircraft import Aircraft
from eqscan.multistart.run import MultistartSettings
from eqscan.scan.driver import ScanSettings

STAGES = ("scan", "continuation", "multistart", "certify")


@dataclasses.dataclass(frozen=True)
class AeroSettings:
    """Where the TP-1538 tables are and how they are fitted."""

    data_dir: str = setting("", doc="table directory; empty: $EQSCAN_AERODATA, else "
                                    "../shared/aerodata/f16_tp1538 beside the repository")
    method: str = setting("c1", choices=("c1", "linear"),
                          doc="c1: C¹ cubic Hermite (default); linear: simulators' lookup")
    lef_blend_deg: float = setting(1.0, lo=0.0, hi=5.0, unit="deg",
                                   doc="half-width of the C¹ limit of the flap at 0 and 25°")

    def __post_init__(self):
        check_settings(self, "aero.")


@dataclasses.dataclass(frozen=True)
class ControlSettings:
    """Control vectors u = (δa, δe, δr) in deg: the product (or zip) of the three lists."""

    da_deg: tuple[float, ...] = setting((0.0,), lo=-21.5, hi=21.5, unit="deg")
    de_deg: tuple[float, ...] = setting((0.0,), lo=-25.0, hi=25.0, unit="deg")
    dr_deg: tuple[float, ...] = setting((0.0,), lo=-30.0, hi=30.0, unit="deg")
    combine: str = setting("product", choices=("product", "zip"))

    def __post_init__(self):
        check_settings(self, "controls.")
        lists = (self.da_deg, self.de_deg, self.dr_deg)
        if any(len(v) == 0 for v in lists):
            raise ConfigError("controls: da_deg, de_deg and dr_deg need at least one value each")
        if self.combine == "zip" and len({len(v) for v in lists}) != 1:
            raise ConfigError(f"controls.combine = 'zip': da_deg, de_deg, dr_deg must have equal "
                              f"lengths, got {[len(v) for v in lists]}")

    def vectors(self) -> np.ndarray:
        """(K, 3) control vectors."""
        lists = (self.da_deg, self.de_deg, self.dr_deg)
        rows = zip(*lists) if self.combine == "zip" else itertools.product(*lists)
        return np.array(list(rows), dtype=float)


@dataclasses.dataclass(frozen=True)
class CertifySettings:
    """Interval certificate of the zero-gravity equilibria (eqscan certify, docs/certify.md)."""

    alpha_min_deg: float = setting(-20.0, lo=-90.0, hi=90.0, unit="deg")
    alpha_max_deg: float = setting(90.0, lo=-90.0, hi=90.0, unit="deg")
    beta_min_deg: float = setting(-30.0, lo=-89.0, hi=89.0, unit="deg")
    beta_max_deg: float = setting(30.0, lo=-89.0, hi=89.0, unit="deg")
    min_width_deg: float = setting(1.0 / 32, lo=1e-9, hi=5.0, unit="deg",
                                   doc="boxes this narrow are reported undecided, not bisected")
    max_boxes: int = setting(2_000_000, lo=1, doc="stop bisecting past this many live boxes")
    chunk: int = setting(512, lo=1, hi=1 << 20, doc="boxes per compiled call")
    match_tol_deg: float = setting(1e-9, lo=0.0, unit="deg",
                                   doc="slack when placing the scan's equilibria in boxes")

    def __post_init__(self):
        check_settings(self, "certify.")
        for a, b in (("alpha_min_deg", "alpha_max_deg"), ("beta_min_deg", "beta_max_deg")):
            if getattr(self, b) <= getattr(self, a):
                raise ConfigError(f"certify.{b} = {getattr(self, b)}: must exceed "
                                  f"{a} = {getattr(self, a)}")

    def domain_deg(self) -> tuple[float, float, float, float]:
        return (self.alpha_min_deg, self.alpha_max_deg, self.beta_min_deg, self.beta_max_deg)

    def prune(self) -> PruneSettings:
        return PruneSettings(min_width=self.min_width_deg, max_boxes=self.max_boxes,
                             chunk=self.chunk)


@dataclasses.dataclass(frozen=True)
class StudyConfig:
    """Everything one ``eqscan run`` needs."""

    stages: tuple[str, ...] = setting(STAGES[:3], doc="stages to run, in order (certify: "
                                      "opt in, docs/certify.md)")
    aero: AeroSettings = dataclasses.field(default_factory=AeroSettings)
    aircraft: Aircraft = dataclasses.field(default_factory=Aircraft)
    controls: ControlSettings = dataclasses.field(default_factory=ControlSettings)
    scan: ScanSettings = dataclasses.field(default_factory=ScanSettings)
    continuation: EquilibriumContinuationSettings = dataclasses.field(
        default_factory=EquilibriumContinuationSettings)
    multistart: MultistartSettings = dataclasses.field(default_factory=MultistartSettings)
    certify: CertifySettings = dataclasses.field(default_factory=CertifySettings)

    def __post_init__(self):
        check_settings(self)
        bad = [s for s in self.stages if s not in STAGES]
        if bad:
            raise ConfigError(f"stages = {list(self.stages)!r}: unknown stage(s) {bad}; "
                              f"allowed {list(STAGES)}")
