"""eqscan: every equilibrium point of the F-16 high-alpha model (NASA TP-1538).

Implements and extends Avanzini & de Matteis, "Determination of Equilibrium Points
for an Aircraft Dynamic Model". The public API (docs/api.md)::

    import eqscan
    model = eqscan.load_model("configs/paper.toml")
    seeds = eqscan.scan_equilibria(model)             # zero-gravity equilibria A, B, …
    branches = eqscan.continue_branches(model, seeds)  # C_W branches A, A', …
    found = eqscan.multistart_equilibria(model, branches=branches)

Importing eqscan does one thing to JAX: it enables 64-bit floats
(``jax_enable_x64``), because the equilibria are verified to residuals of 1e-10 and
below and the continuation differentiates through the model, which float32 cannot
resolve. Everything else is imported on first use of a name below (nothing is compiled,
no backend of matplotlib is chosen). Names not listed in ``__all__`` are internal.
"""

import importlib

import jax

jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"

#: public name -> module that defines it (imported on first access, PEP 562)
_PUBLIC = {
    # the model, the stages, the study, the file
    "Model": "eqscan.api", "load_model": "eqscan.api", "load_config": "eqscan.api",
    "scan_equilibria": "eqscan.api", "continue_branches": "eqscan.api",
    "multistart_equilibria": "eqscan.api", "atlas_equilibria": "eqscan.api",
    "save_results": "eqscan.api", "read_result": "eqscan.api", "ResultFile": "eqscan.api", "run_study": "eqscan.study",
    # results (one frozen type per stage)
    "ScanEquilibria": "eqscan.results", "Branches": "eqscan.results",
    "Multistart": "eqscan.results", "Atlas": "eqscan.results",
    # settings
    "StudyConfig": "eqscan.config.schema", "AeroSettings": "eqscan.config.schema",
    "ControlSettings": "eqscan.config.schema", "Aircraft": "eqscan.model.aircraft",
    "ScanSettings": "eqscan.scan.driver",
    "EquilibriumContinuationSettings": "eqscan.continuation.equilibrium",
    "MultistartSettings": "eqscan.multistart.run",
    "AtlasSettings": "eqscan.atlas.settings", "AtlasDimension": "eqscan.atlas.settings",
    # errors
    "ConfigError": "eqscan._settings", "TableError": "eqscan.model.tables",
    "CheckpointError": "eqscan.io.checkpoint",
    # status codes (stored in files as flag_values / flag_meanings)
    "Status": "eqscan.solve.status", "StepStatus": "eqscan.continuation.branch",
    "EndStatus": "eqscan.continuation.branch",
}

__all__ = ["__version__", *_PUBLIC]


def __getattr__(name: str):
    if name in _PUBLIC:
        value = getattr(importlib.import_module(_PUBLIC[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'eqscan' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
