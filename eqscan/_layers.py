"""The import layers of eqscan, lowest first: the one place the architecture's one-way data
flow (tables → aero → eom → residuals → scan/solve → continuation/multistart → io →
plot/cli/study) is written down.

A module may import modules of its own layer and of lower ones, never of a higher one
(tests/test_layers.py parses every import, function-level ones included). A module
belongs to the layer of the longest prefix below that names it; a new module that no
prefix names fails that test until it is placed here.
"""

LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("base", ("eqscan._settings", "eqscan._cache", "eqscan._layers", "eqscan.progress",
              "eqscan._devices", "eqscan.timings", "eqscan._traced", "eqscan._compile",
              "eqscan.background")),
    ("tables", ("eqscan.model.tables", "eqscan.model.spline")),
    ("aero", ("eqscan.model.aero",)),
    ("eom", ("eqscan.model",)),                      # aircraft, eom, eom_si
    ("scan/solve", ("eqscan.solve", "eqscan.scan", "eqscan.certify")),  # residuals, Newton, the α–β scan
    ("continuation/multistart", ("eqscan.continuation", "eqscan.multistart",
                                 "eqscan.atlas")),       # the atlas core above both
    ("io", ("eqscan.io", "eqscan.results")),          # HDF5 layouts; typed results
    ("config", ("eqscan.config",)),                   # TOML onto the stages' settings
    ("plot", ("eqscan.plot",)),                       # figures from files only
    ("app", ("eqscan.study", "eqscan.atlas_study", "eqscan.api", "eqscan.info", "eqscan.cli",
             "eqscan.bench", "eqscan.units", "eqscan.shards",
             "eqscan")),                              # orchestration and the public face
)


def layer_of(module: str) -> int | None:
    """Index into :data:`LAYERS` of ``module`` (dotted name), None outside eqscan."""
    best, best_len = None, -1
    for index, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best_len:
                best, best_len = index, len(prefix)
    return best
