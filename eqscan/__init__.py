"""eqscan: every equilibrium point of the F-16 high-alpha model (NASA TP-1538).

Implements and extends Avanzini & de Matteis, "Determination of Equilibrium Points
for an Aircraft Dynamic Model". JAX runs in float64 once eqscan is imported.
"""

import jax

jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"
