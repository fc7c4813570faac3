"""The study configuration: one TOML file, one frozen dataclass per table.

``configs/paper.toml`` is the paper's case. Every key, its type, range and unit is
declared here or in the settings class it embeds; ``eqscan run --help`` and
docs/cli.md list them.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from eqscan._devices import ExecutionSettings
from eqscan._settings import ConfigError, check_settings, setting
from eqscan.certify.run import CertifySettings
from eqscan.atlas.settings import AtlasSettings
from eqscan.continuation.aircraft_bifurcation import AircraftBifurcationSettings
from eqscan.continuation.census import CensusSettings
from eqscan.continuation.equilibrium import EquilibriumContinuationSettings
from eqscan.model.aircraft import Aircraft
from eqscan.multistart.run import MultistartSettings
from eqscan.scan.driver import ScanSettings

STAGES = ("scan", "continuation", "multistart")
OPTIONAL_STAGES = ("certify",)     # run only when listed (docs/certify.md)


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
class StudyConfig:
    """Everything one ``eqscan run`` needs."""

    stages: tuple[str, ...] = setting(STAGES, doc="stages to run, in order; \"certify\" "
                                      "(interval proof, docs/certify.md) only when listed")
    aero: AeroSettings = dataclasses.field(default_factory=AeroSettings)
    aircraft: Aircraft = dataclasses.field(default_factory=Aircraft)
    controls: ControlSettings = dataclasses.field(default_factory=ControlSettings)
    scan: ScanSettings = dataclasses.field(default_factory=ScanSettings)
    continuation: EquilibriumContinuationSettings = dataclasses.field(
        default_factory=EquilibriumContinuationSettings)
    multistart: MultistartSettings = dataclasses.field(default_factory=MultistartSettings)
    bifurcation: AircraftBifurcationSettings = dataclasses.field(
        default_factory=AircraftBifurcationSettings)
    census: CensusSettings = dataclasses.field(default_factory=CensusSettings)
    certify: CertifySettings = dataclasses.field(default_factory=CertifySettings)
    atlas: AtlasSettings = dataclasses.field(default_factory=AtlasSettings)
    execution: ExecutionSettings = dataclasses.field(default_factory=ExecutionSettings)

    def __post_init__(self):
        check_settings(self)
        bad = [s for s in self.stages if s not in STAGES + OPTIONAL_STAGES]
        if bad:
            raise ConfigError(f"stages = {list(self.stages)!r}: unknown stage(s) {bad}; "
                              f"allowed {list(STAGES + OPTIONAL_STAGES)}")
