"""Control: the UC-FAS tracking controller and the baselines it is compared with,
all behind the same :class:`ucfas_mav.core.types.Controller` interface.

* :class:`UCFASController` (``ucfas.py``): the paper's law, with optional integral action.
* :class:`GeometricController`: Lee, Leok and McClamroch's SE(3) tracking law (2010)
  with full feed-forward, NED/FRD.
* :class:`CascadeController`: PX4-style cascade (position P, velocity PID, quaternion
  attitude P, rate PID): the bundled vehicle's ``ucfas_mav.control.px4_cascade`` loops,
  with gains from :func:`matched_gains` (``CascadeGains`` is that module's gain set).

Import rule: ``control`` imports only :mod:`ucfas_mav.core` (the cascade baseline reuses
the bundled vehicle's PX4-style loops from ``ucfas_mav.control.px4_cascade``).
Names are imported lazily, so importing one controller does not load the others.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "UCFASController": "ucfas_mav.control.ucfas",
    "IntegralAction": "ucfas_mav.control.ucfas",
    "CascadeController": "ucfas_mav.control.cascade",
    "CascadeDiagnostics": "ucfas_mav.control.cascade",
    "CascadeGains": "ucfas_mav.control.cascade",
    "matched_gains": "ucfas_mav.control.cascade",
    "GeometricController": "ucfas_mav.control.geometric",
    "GeometricDiagnostics": "ucfas_mav.control.geometric",
    "GeometricGains": "ucfas_mav.control.geometric",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ucfas_mav.control' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
