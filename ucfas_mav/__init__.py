"""ucfas-mav: the UC-FAS quadrotor tracking controller and its MAVLink offboard bridge.

Public API (imported lazily, so ``import ucfas_mav.frames`` stays light)::

    from ucfas_mav import UCFASController, UCFASGains, VehicleParams
    from ucfas_mav import VehicleState, ReferenceSample, Command, ControlOutput
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_EXPORTS = {
    "VehicleState": "ucfas_mav.types",
    "ReferenceSample": "ucfas_mav.types",
    "Command": "ucfas_mav.types",
    "ControlOutput": "ucfas_mav.types",
    "Limit": "ucfas_mav.types",
    "Controller": "ucfas_mav.types",
    "FlightPhase": "ucfas_mav.types",
    "StepRecord": "ucfas_mav.types",
    "VehicleParams": "ucfas_mav.params",
    "ParamsError": "ucfas_mav.params",
    "UCFASController": "ucfas_mav.controller",
    "UCFASDiagnostics": "ucfas_mav.controller",
    "IntegralAction": "ucfas_mav.controller",
    "UCFASGains": "ucfas_mav.gains",
    "GainDesign": "ucfas_mav.gains",
    "GainDesignError": "ucfas_mav.gains",
    "parametric_gains": "ucfas_mav.gains",
    "gains_from_poles": "ucfas_mav.gains",
    "TrackingMetrics": "ucfas_mav.metrics",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ucfas_mav' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
