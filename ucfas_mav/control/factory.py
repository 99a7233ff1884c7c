"""Controllers by name, with gains from a TOML file or from closed-loop poles.

Names (:data:`CONTROLLER_CHOICES`), each for the vehicle ``params`` it is given:

* ``ucfas``: :class:`~ucfas_mav.control.ucfas.UCFASController` (paper gains by default).
* ``ucfas-integral``: the same with :class:`~ucfas_mav.control.ucfas.IntegralAction`: the
  gains' poles plus one integral pole per loop (default -2 1/s).
* ``ucfas-dob``: the same with the disturbance observer of :mod:`ucfas_mav.control.observer`.
* ``geometric``: :class:`~ucfas_mav.control.geometric.GeometricController` (matched gains).
* ``cascade``: :class:`~ucfas_mav.control.cascade.CascadeController` (matched gains).

Poles (``poles_text``, e.g. ``"z=-4,-5 yaw=-4,-5 x=-5,-6,-7,-8"``; ``;`` or whitespace between
entries; complex poles as ``-3+2j``; keys not given keep their defaults) [1/s]:

* UC-FAS variants: ``z`` (2), ``yaw`` (2), ``x`` (4), ``y`` (4, default ``x``'s);
  ``ucfas-integral`` also ``integral`` (1 real pole); ``ucfas-dob`` also
  ``observer-translation`` and ``observer-rotation`` (3 each; see
  :class:`~ucfas_mav.control.observer.DisturbanceObserver`).
* ``geometric``: ``xy``, ``z``, ``tilt``, ``yaw`` (2 real each;
  :meth:`~ucfas_mav.control.geometric.GeometricGains.from_poles`).
* ``cascade``: ``xy`` (4 real), ``z`` (2), ``yaw`` (2), ``integrator`` (1, <= 0;
  :func:`~ucfas_mav.control.cascade.gains_from_poles`).
* every controller: ``velocity-filter`` (1 real pole): feed it the position-consistent
  velocity of :mod:`ucfas_mav.control.state_filter` (off unless given), for a navigation
  filter's velocity whose slow error its position does not share.

Gains file (TOML, ``gains_path``):

* UC-FAS variants: the :class:`~ucfas_mav.core.gains.UCFASGains` rows (``z``, ``yaw``,
  ``x``, ``y``) at the top level or in a ``[gains]`` table; ``ucfas-integral`` may add an
  ``[integral]`` table (:meth:`IntegralAction.from_dict`), ``ucfas-dob`` an ``[observer]``
  table (:meth:`DisturbanceObserver.from_dict`).
* ``geometric``: :class:`GeometricGains` fields (top level or ``[gains]``).
* ``cascade``: ``[position]``, ``[attitude]``, ``[rate]`` tables (top level or under
  ``[gains]``), the fields of the vehicle's ``PositionGains``, ``AttitudeGains``, ``RateGains``.

Every controller built here has ``to_config()`` / ``from_config()``: its exact
configuration, which the flight log records.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.gains import GainDesignError, UCFASGains
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.toml_file import read_toml
from ucfas_mav.core.types import Controller

__all__ = ["CONTROLLER_CHOICES", "ControllerChoiceError", "make_controller", "parse_poles"]

CONTROLLER_CHOICES = ("ucfas", "ucfas-integral", "ucfas-dob", "geometric", "cascade")

#: Pole keys per controller, with the number of poles each takes.
POLE_KEYS: dict[str, dict[str, int]] = {
    "ucfas": {"z": 2, "yaw": 2, "x": 4, "y": 4},
    "ucfas-integral": {"z": 2, "yaw": 2, "x": 4, "y": 4, "integral": 1},
    "ucfas-dob": {"z": 2, "yaw": 2, "x": 4, "y": 4, "observer-translation": 3, "observer-rotation": 3},
    "geometric": {"xy": 2, "z": 2, "tilt": 2, "yaw": 2},
    "cascade": {"xy": 4, "z": 2, "yaw": 2, "integrator": 1},
}
for _keys in POLE_KEYS.values():
    _keys["velocity-filter"] = 1


class ControllerChoiceError(UcfasError, ValueError):
    """Unknown controller, malformed poles or gains file, or a design that cannot be realised."""


def _unknown(name: str) -> str:
    return f"unknown controller {name!r}; choose from {', '.join(CONTROLLER_CHOICES)}"


def parse_poles(text: str, controller: str) -> dict[str, tuple[complex, ...]]:
    """Parse ``"key=p1,p2 key2=..."`` into ``{key: poles}`` for ``controller`` (see module doc)."""
    keys = POLE_KEYS.get(controller)
    if keys is None:
        raise ControllerChoiceError(_unknown(controller))
    out: dict[str, tuple[complex, ...]] = {}
    for item in text.replace(";", " ").split():
        key, sep, values = item.partition("=")
        if not sep or not values:
            raise ControllerChoiceError(f"pole entry {item!r} is not of the form key=p1,p2,...")
        if key not in keys:
            takes = ", ".join(f"{k} ({n})" for k, n in keys.items())
            raise ControllerChoiceError(f"{controller} has no pole set {key!r}; it takes {takes}")
        if key in out:
            raise ControllerChoiceError(f"pole set {key!r} given twice")
        try:
            poles = tuple(complex(v.replace("i", "j")) for v in values.split(","))
        except ValueError:
            raise ControllerChoiceError(f"pole set {key!r}: {values!r} are not numbers") from None
        if len(poles) != keys[key]:
            raise ControllerChoiceError(f"pole set {key!r} needs {keys[key]} poles, got {len(poles)}")
        if any(not (math.isfinite(p.real) and math.isfinite(p.imag)) or p.real >= 0.0 for p in poles):
            raise ControllerChoiceError(f"pole set {key!r}: poles need negative real parts, got {values}")
        out[key] = poles
    if not out:
        raise ControllerChoiceError("no poles given")
    return out


def _real(key: str, poles: tuple[complex, ...]) -> tuple[float, ...]:
    if any(p.imag != 0.0 for p in poles):
        raise ControllerChoiceError(f"pole set {key!r} must be real for this controller")
    return tuple(p.real for p in poles)


def _load_toml(path: str | Path) -> dict[str, Any]:
    return read_toml(path, ControllerChoiceError, "gains file")


def _ucfas_gains(poles: dict[str, tuple[complex, ...]] | None, table: dict[str, Any] | None) -> UCFASGains:
    paper = UCFASGains.paper()
    if table is not None:
        rows = table.get("gains", table) if isinstance(table.get("gains"), dict) else table
        return UCFASGains.from_dict({k: rows[k] for k in ("z", "yaw", "x", "y") if k in rows})
    if poles is None:
        return paper
    eig = paper.eigenvalues()
    x = poles.get("x", eig.x)
    return UCFASGains.from_poles(
        z=poles.get("z", eig.z), yaw=poles.get("yaw", eig.yaw), x=x, y=poles.get("y", x)
    )


def make_controller(
    name: str,
    params: VehicleParams,
    *,
    gains_path: str | Path | None = None,
    poles_text: str | None = None,
    rate_hz: float = 250.0,
) -> Controller:
    """A fresh controller ``name`` for the vehicle ``params`` (see the module docstring).

    Args:
        name: one of :data:`CONTROLLER_CHOICES`.
        params: the vehicle the controller assumes (its compensation options included).
        gains_path: gains TOML (exclusive with ``poles_text``).
        poles_text: closed-loop poles (exclusive with ``gains_path``).
        rate_hz: control rate [Hz] (the cascade's nominal step).

    Raises:
        ControllerChoiceError: anything that keeps the controller from being built.
    """
    if name not in CONTROLLER_CHOICES:
        raise ControllerChoiceError(_unknown(name))
    if gains_path is not None and poles_text is not None:
        raise ControllerChoiceError("give gains either from a file or as poles, not both")
    poles = parse_poles(poles_text, name) if poles_text is not None else None
    table = _load_toml(gains_path) if gains_path is not None else None
    try:
        from ucfas_mav.control.state_filter import ConsistentVelocity, VelocityFilteredController

        vfilter = None
        if table is not None and "velocity_filter" in table:
            table = dict(table)
            vfilter = ConsistentVelocity.from_dict(table.pop("velocity_filter"))
            table = table or None  # a file holding only the filter keeps the default gains
        if poles is not None and "velocity-filter" in poles:
            poles = dict(poles)
            vfilter = ConsistentVelocity(pole_radps=_real("velocity-filter", poles.pop("velocity-filter"))[0])
        controller = _build(name, params, poles or None, table, float(rate_hz), gains_path)
        return controller if vfilter is None else VelocityFilteredController(controller, vfilter)
    except ControllerChoiceError:
        raise
    except (GainDesignError, ValueError, TypeError, KeyError) as exc:
        where = f"{gains_path}: " if gains_path is not None else ""
        raise ControllerChoiceError(f"{where}cannot build {name}: {type(exc).__name__}: {exc}") from None


def _build(
    name: str,
    params: VehicleParams,
    poles: dict[str, tuple[complex, ...]] | None,
    table: dict[str, Any] | None,
    rate_hz: float,
    gains_path: str | Path | None,
) -> Controller:
    if name.startswith("ucfas"):
        from ucfas_mav.control.ucfas import IntegralAction, UCFASController

        gains = _ucfas_gains(poles, table)
        if name == "ucfas":
            return UCFASController(params, gains)
        if name == "ucfas-dob":
            from ucfas_mav.control.observer import DisturbanceObserver

            if table is not None and isinstance(table.get("observer"), dict):
                observer = DisturbanceObserver.from_dict(table["observer"])
            else:
                default = DisturbanceObserver()
                chosen = poles or {}
                observer = DisturbanceObserver(
                    translation_poles=_real("observer-translation", chosen["observer-translation"])
                    if "observer-translation" in chosen else default.translation_poles,
                    rotation_poles=_real("observer-rotation", chosen["observer-rotation"])
                    if "observer-rotation" in chosen else default.rotation_poles,
                )
            return UCFASController(params, gains, observer=observer)
        if table is not None and isinstance(table.get("integral"), dict):
            integral = IntegralAction.from_dict(table["integral"])
        else:
            pole = _real("integral", poles["integral"])[0] if poles and "integral" in poles else -2.0
            integral = IntegralAction.augment(gains, pole)
        return UCFASController(params, gains, integral=integral)
    if name == "geometric":
        from ucfas_mav.control.geometric import GeometricController, GeometricGains

        if table is not None:
            rows = table["gains"] if isinstance(table.get("gains"), dict) else table
            return GeometricController(params, GeometricGains.from_dict(rows))
        if poles is None:
            return GeometricController(params)
        return GeometricController(
            params, GeometricGains.from_poles(params, **{k: _real(k, v) for k, v in poles.items()})
        )
    from ucfas_mav.control.cascade import DEFAULT_INTEGRATOR_POLE, CascadeController, gains_from_poles

    period = 1.0 / rate_hz
    if table is not None:
        rows = table["gains"] if isinstance(table.get("gains"), dict) else table
        config = CascadeController(params, control_period_s=period, max_dt_s=max(0.1, period)).to_config()
        config["gains"] = rows
        return CascadeController.from_config(config)
    kwargs: dict[str, Any] = {}
    for key, value in (poles or {}).items():
        real = _real(key, value)
        if key == "integrator":
            kwargs["integrator_pole"] = real[0]
        else:
            kwargs[key] = real
    kwargs.setdefault("integrator_pole", DEFAULT_INTEGRATOR_POLE)
    return CascadeController(
        params, gains_from_poles(params, **kwargs), control_period_s=period, max_dt_s=max(0.1, period)
    )
