"""The zero-gravity α–β scan: reduced model (Eqs. 10–22), grid fields, seeds, refinement."""
