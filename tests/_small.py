"""The small α–β window around the paper's four zero-gravity equilibria that the CLI tests
scan (α 30…40°, β −20…16°, 0.25° steps): seconds per run, all four equilibria inside."""

SMALL_SCAN = ["scan.grid.alpha_min_deg=30.0", "scan.grid.alpha_max_deg=40.0",
              "scan.grid.beta_min_deg=-20.0", "scan.grid.beta_max_deg=16.0",
              "scan.grid.step_deg=0.25", "scan.grid.chunk_rows=8"]


def small_sets(extra=()) -> list[str]:
    """``--set`` arguments for :data:`SMALL_SCAN` followed by ``extra`` overrides."""
    return [a for s in [*SMALL_SCAN, *extra] for a in ("--set", s)]
