"""The F-16 bifurcation study in a result file: ``/bifurcation/diagrams/<name>`` (one-parameter
diagrams in a control) and ``/bifurcation/curves/<name>`` (fold and Hopf curves in two
controls), in the generic layout of :mod:`eqscan.io.curves`, plus the aircraft's attributes.

States are the fixed-thrust unknowns at the reference speed V_ref of each start
(:data:`eqscan.continuation.aircraft_bifurcation.STATE_VARIABLES`); eigenvalues of the
complete 10th-order model in 1/t̂_ref (t̂_ref = t·2V_ref/c̄) and in 1/s. Attributes of each
group: ``start`` (label), ``V_ref_mps``, ``thrust_N`` (held fixed), ``start_u_deg``.
"""

from __future__ import annotations

import h5py

from eqscan.continuation.aircraft_bifurcation import STATE_VARIABLES, ControlProblem
from eqscan.continuation.aircraft_parameters import parameter_spec
from eqscan.io.curves import Variables, write_curve, write_diagram
from eqscan.io.hdf5 import set_attrs

DIAGRAMS, CURVES = "bifurcation/diagrams", "bifurcation/curves"
TIME_UNIT = "t_hat_ref"
_LONG = {"da_deg": "aileron deflection", "de_deg": "elevator deflection",
         "dr_deg": "rudder deflection"}


def _parameter(name: str) -> tuple[str, str, str]:
    return (name, parameter_spec(name).units, _LONG.get(name, name))


def _attrs(cp: ControlProblem, start_label: str, start_u_deg) -> dict:
    return {"start": start_label, "V_ref_mps": cp.V_ref_mps, "thrust_N": cp.thrust_N,
            "start_u_deg": [float(u) for u in start_u_deg], "hold": "thrust",
            "time_unit": "t_hat_ref = t 2 V_ref / cbar"}


def write_control_diagram(f: h5py.File, name: str, cp: ControlProblem, diagram,
                          start_label: str, start_u_deg) -> h5py.Group:
    """A diagram in ``cp.parameter`` as ``/bifurcation/diagrams/<name>``."""
    v = Variables(STATE_VARIABLES, (_parameter(cp.parameter),), TIME_UNIT)
    g = write_diagram(f.require_group(DIAGRAMS), name, diagram, v,
                      seconds_per_time_unit=cp.seconds_per_time_unit)
    set_attrs(g, _attrs(cp, start_label, start_u_deg))
    return g


def write_control_curve(f: h5py.File, name: str, cp: ControlProblem, p2_name: str, curve,
                        start_label: str, start_u_deg) -> h5py.Group:
    """A fold/Hopf curve in (``cp.parameter``, ``p2_name``) as ``/bifurcation/curves/<name>``."""
    v = Variables(STATE_VARIABLES, (_parameter(cp.parameter), _parameter(p2_name)), TIME_UNIT)
    g = write_curve(f.require_group(CURVES), name, curve, v,
                    seconds_per_time_unit=cp.seconds_per_time_unit)
    set_attrs(g, _attrs(cp, start_label, start_u_deg))
    return g
