"""ucfas-mav: the UC-FAS quadrotor tracking controller and its MAVLink offboard bridge.

Public API (imported lazily, so ``import ucfas_mav.core.frames`` stays light)::

    from ucfas_mav import UCFASController, UCFASGains, VehicleParams
    from ucfas_mav import VehicleState, ReferenceSample, Command, ControlOutput
"""

from __future__ import annotations

import importlib
import logging
from typing import Any

__version__ = "0.1.0"

# Library logging: the modules log to their own loggers under this one; only the command line
# (or the application) attaches handlers (ucfas_mav.core.logs). Without any, nothing is printed.
logging.getLogger(__name__).addHandler(logging.NullHandler())

_EXPORTS = {
    "VehicleState": "ucfas_mav.core.types",
    "ReferenceSample": "ucfas_mav.core.types",
    "Command": "ucfas_mav.core.types",
    "ControlOutput": "ucfas_mav.core.types",
    "Limit": "ucfas_mav.core.types",
    "Controller": "ucfas_mav.core.types",
    "FlightPhase": "ucfas_mav.core.types",
    "StepRecord": "ucfas_mav.core.types",
    "VehicleParams": "ucfas_mav.core.params",
    "ParamsError": "ucfas_mav.core.params",
    "UCFASController": "ucfas_mav.control.ucfas",
    "UCFASDiagnostics": "ucfas_mav.control.ucfas",
    "IntegralAction": "ucfas_mav.control.ucfas",
    "UCFASGains": "ucfas_mav.core.gains",
    "GainDesign": "ucfas_mav.core.gains",
    "GainDesignError": "ucfas_mav.core.gains",
    "parametric_gains": "ucfas_mav.core.gains",
    "gains_from_poles": "ucfas_mav.core.gains",
    "TrackingMetrics": "ucfas_mav.core.metrics",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ucfas_mav' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
