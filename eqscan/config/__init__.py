"""Configuration: TOML files and ``--set`` / ``--sweep`` overrides onto settings dataclasses."""

from eqscan._settings import ConfigError
from eqscan.config.loader import (apply_overrides, build_config, config_to_toml, load_config,
                                  parse_sweep, sweep_points)

__all__ = ["ConfigError", "apply_overrides", "build_config", "config_to_toml", "load_config",
           "parse_sweep", "sweep_points"]
