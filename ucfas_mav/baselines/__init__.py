"""Baseline controllers for comparison with UC-FAS, behind the same ``types.Controller`` interface.

* :class:`GeometricController`: Lee, Leok and McClamroch's SE(3) tracking law (2010)
  with full feed-forward, NED/FRD.
* :class:`CascadeController`: PX4-style cascade (position P, velocity PID, quaternion
  attitude P, rate PID): the bundled vehicle's ``sim_vehicle.flight_control`` loops,
  with gains from :func:`matched_gains` (``CascadeGains`` is that module's gain set).
"""

from ucfas_mav.baselines.cascade import CascadeController, CascadeDiagnostics, CascadeGains, matched_gains
from ucfas_mav.baselines.geometric import GeometricController, GeometricDiagnostics, GeometricGains

__all__ = [
    "CascadeController",
    "CascadeDiagnostics",
    "CascadeGains",
    "GeometricController",
    "GeometricDiagnostics",
    "GeometricGains",
    "matched_gains",
]
