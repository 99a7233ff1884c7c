"""Position-consistent velocity: the bridge's own filtering of a navigation filter's velocity.

Why. A navigation filter (PX4's EKF2 fusing motion capture, ``src/modules/ekf2/EKF/
aid_sources/external_vision/ev_pos_control.cpp``) integrates the accelerometer between
position fusions, so its velocity carries a slowly varying error (a residual tilt times g,
an accelerometer bias not yet learnt) that its position does not: the velocity error is
observed only through the position drift it causes, and corrected slowly. A controller that
feeds that velocity back (and a disturbance observer that reads it as the measured velocity)
tracks the wrong velocity at low frequency. Measured on the bundled vehicle's realistic
profile (EKF2_EVP_NOISE 0.01 m, spiral, no wind): published velocity error 5.7 mm/s RMS,
3.8 mm/s of it between 0.05 and 0.2 Hz, where the published position error is 0.56 mm (its
derivative 0.35 mm/s); fed the true velocity instead, ``ucfas-dob`` tracks 4x better.

What (continuous form, per NED axis; ``p_m``, ``v_m`` the published position [m] and
velocity [m/s], ``w_c = -pole`` [rad/s])::

    v_f = v_m + w_c / (s + w_c) (s p_m - v_m)

Below ``w_c`` the velocity fed back is the published position's derivative, above it the
navigation filter's velocity. For a consistent state (``p_m' = v_m``, as an exact state is)
``v_f = v_m``: no lag, nothing to compensate, the designed closed loop unchanged apart from
one extra stable mode per axis at the filter pole (``s = pole``, not excited).

Discrete form (what runs, at the states' times ``t_k``, ``h = t_k - t_(k-1)``)::

    i_k = (p_k - p_(k-2)) / (2 h) - (v_(k-2) + 4 v_(k-1) + v_k) / 6    two equal steps (Simpson)
    i_k = (p_k - p_(k-1)) / h - (v_k + v_(k-1)) / 2                     unequal steps (trapezoid)
    c_k = c_(k-1) + alpha (clip(i_k) - c_(k-1)),   alpha = 1 - exp(pole h)
    v_f = v_k + clip(c_k)

``i_k`` is the mean inconsistency over the last steps, so the filter's own pole is
``exp(pole h)`` exactly. For an exact trajectory ``i_k`` is the quadrature's error: Simpson's
is ``h^4 / 180`` times the fifth derivative of the position (nothing for the bundled
references at 250 Hz: the in-process spiral keeps its 4.3e-8 m), the trapezoid's ``h^2 / 12``
times the jerk (about 1e-7 m/s there). Equal steps are what a lockstep vehicle gives; a
vehicle stamped in milliseconds with jitter gets the trapezoid.

Bounds: ``i_k`` is clipped to ``max_inconsistency_mps`` (a position reset of the navigation
filter, a jump of centimetres in one step, moves ``c`` by at most ``alpha`` times that) and
``c`` to ``max_correction_mps``. A non-finite position or velocity passes the state through
unfiltered (the wrapped controller's guard handles it) and restarts the difference; a step
with ``h <= 0`` or ``h > max_dt_s`` keeps ``c`` (applied unchanged) and restarts the
difference. After a restart, ``c`` moves again from the second step on.
:class:`VelocityFilteredController` wraps any controller of this package with it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ucfas_mav.core.class_spec import class_spec, import_controller_class
from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.types import Controller, ControlOutput, ReferenceSample, VehicleState

__all__ = ["ConsistentVelocity", "ConsistentVelocityFilter", "StateFilterError", "VelocityFilteredController"]

CONFIG_TYPE = "VelocityFilteredController"
CONFIG_VERSION = 1
#: Packages a recorded inner controller class may come from.
_ALLOWED_MODULES = ("ucfas_mav.control.",)


class StateFilterError(UcfasError, ValueError):
    """A filter configuration or a wrapped-controller configuration is invalid."""


def _positive(name: str, value: object) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise StateFilterError(f"{name} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0.0):
        raise StateFilterError(f"{name} must be positive and finite, got {value!r}")
    return v


@dataclass(frozen=True, slots=True)
class ConsistentVelocity:
    """Configuration of the position-consistent velocity (module doc).

    Attributes:
        pole_radps: the filter's pole [1/s], real and negative (crossover ``-pole`` rad/s).
        max_inconsistency_mps: clip of one step's inconsistency ``i_k`` [m/s].
        max_correction_mps: clip of the correction ``c`` [m/s].
        max_dt_s: longest step between states that is differenced [s].
    """

    pole_radps: float = -10.0
    max_inconsistency_mps: float = 1.0
    max_correction_mps: float = 0.5
    max_dt_s: float = 0.1

    def __post_init__(self) -> None:
        try:
            pole = float(self.pole_radps)
        except (TypeError, ValueError):
            raise StateFilterError(f"pole_radps must be a number, got {self.pole_radps!r}") from None
        if not (math.isfinite(pole) and pole < 0.0):
            raise StateFilterError(f"pole_radps must be negative and finite [1/s], got {self.pole_radps!r}")
        object.__setattr__(self, "pole_radps", pole)
        for name in ("max_inconsistency_mps", "max_correction_mps", "max_dt_s"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))

    def to_dict(self) -> dict[str, float]:
        """JSON-safe fields."""
        return {"pole_radps": self.pole_radps, "max_inconsistency_mps": self.max_inconsistency_mps,
                "max_correction_mps": self.max_correction_mps, "max_dt_s": self.max_dt_s}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ConsistentVelocity:
        """Inverse of :meth:`to_dict` (unknown keys: :class:`StateFilterError`)."""
        if not isinstance(data, dict):
            raise StateFilterError(f"velocity filter config must be a mapping, got {type(data).__name__}")
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise StateFilterError(f"unknown velocity filter key(s): {', '.join(sorted(unknown))}")
        return cls(**data)


class ConsistentVelocityFilter:
    """The discrete filter of the module doc (I/O-free; one instance per run).

    Attributes:
        config: its configuration.
        correction_ned_mps: the current correction ``c`` [m/s] (NED), added to the velocity.
    """

    __slots__ = ("_older", "_prev", "config", "correction_ned_mps")

    def __init__(self, config: ConsistentVelocity | None = None) -> None:
        self.config = config if config is not None else ConsistentVelocity()
        self.correction_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._prev: tuple[float, tuple[float, ...], tuple[float, ...]] | None = None
        self._older: tuple[float, tuple[float, ...], tuple[float, ...]] | None = None

    def reset(self) -> None:
        """Forget the correction and the previous state."""
        self.correction_ned_mps = (0.0, 0.0, 0.0)
        self._prev = self._older = None

    def update(self, time_s: float, position_ned_m: tuple[float, ...],
               velocity_ned_mps: tuple[float, ...]) -> tuple[float, float, float] | None:
        """Advance to the state at ``time_s`` [s]; the filtered velocity [m/s] (NED), or None
        when the input is not finite (pass the state through unfiltered)."""
        t = float(time_s)
        p = tuple(float(x) for x in position_ned_m)
        v = tuple(float(x) for x in velocity_ned_mps)
        if not (math.isfinite(t) and all(math.isfinite(x) for x in p + v)) or len(p) != 3 or len(v) != 3:
            self._prev = self._older = None
            return None
        cfg = self.config
        prev, older = self._prev, self._older
        self._older, self._prev = prev, (t, p, v)
        c = self.correction_ned_mps
        h = math.inf if prev is None else t - prev[0]
        if prev is None or not 0.0 < h <= cfg.max_dt_s:
            self._older = None
            return (v[0] + c[0], v[1] + c[1], v[2] + c[2])
        if older is None:  # the first step after a (re)start: wait for a second one
            return (v[0] + c[0], v[1] + c[1], v[2] + c[2])
        simpson = abs((prev[0] - older[0]) - h) <= 1e-9
        alpha = 1.0 - math.exp(cfg.pole_radps * h)
        lim_i, lim_c = cfg.max_inconsistency_mps, cfg.max_correction_mps
        pp, vp = prev[1], prev[2]
        out = []
        for k in range(3):
            if simpson:
                inc = (p[k] - older[1][k]) / (2.0 * h) - (older[2][k] + 4.0 * vp[k] + v[k]) / 6.0
            else:
                inc = (p[k] - pp[k]) / h - 0.5 * (v[k] + vp[k])
            inc = -lim_i if inc < -lim_i else (lim_i if inc > lim_i else inc)
            ck = c[k] + alpha * (inc - c[k])
            out.append(-lim_c if ck < -lim_c else (lim_c if ck > lim_c else ck))
        c = self.correction_ned_mps = (out[0], out[1], out[2])
        return (v[0] + c[0], v[1] + c[1], v[2] + c[2])


class VelocityFilteredController:
    """Any controller, fed the position-consistent velocity instead of the published one.

    Args:
        inner: the controller (``name``, ``compute``, ``reset``, ``to_config``).
        config: the filter's configuration.

    ``compute`` never raises: the filter cannot (finite arithmetic, clipped), and the inner
    controller's ``compute`` does not.
    """

    def __init__(self, inner: Controller, config: ConsistentVelocity | None = None) -> None:
        self.inner = inner
        self.name = inner.name
        self.filter = ConsistentVelocityFilter(config)

    @property
    def config(self) -> ConsistentVelocity:
        """The filter's configuration."""
        return self.filter.config

    def reset(self) -> None:
        """Reset the filter and the inner controller."""
        self.filter.reset()
        self.inner.reset()

    def compute(self, state: VehicleState, reference: ReferenceSample) -> ControlOutput:
        """The inner controller's output for ``state`` with its velocity filtered."""
        try:
            v = self.filter.update(state.time_s, state.position_ned_m, state.velocity_ned_mps)
        except Exception:  # a malformed state: the inner controller's guard decides
            self.filter.reset()
            v = None
        if v is not None:
            state = VehicleState(state.time_s, state.position_ned_m, v, state.euler_rad,
                                 state.rates_frd_radps)
        return self.inner.compute(state, reference)

    def to_config(self) -> dict[str, Any]:
        """JSON-safe configuration: the filter's, the inner class and the inner configuration."""
        return {"type": CONFIG_TYPE, "version": CONFIG_VERSION, "velocity_filter": self.config.to_dict(),
                "inner_class": class_spec(type(self.inner)),
                "inner": self.inner.to_config()}  # type: ignore[attr-defined]

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> VelocityFilteredController:
        """Inverse of :meth:`to_config` (bad config: :class:`StateFilterError`)."""
        if not isinstance(config, dict) or config.get("type") != CONFIG_TYPE:
            raise StateFilterError(f"not a {CONFIG_TYPE} config")
        if config.get("version") != CONFIG_VERSION:
            raise StateFilterError(f"unsupported {CONFIG_TYPE} config version {config.get('version')!r}")
        known = {"type", "version", "velocity_filter", "inner_class", "inner"}
        if set(config) != known:
            raise StateFilterError(f"{CONFIG_TYPE} config needs exactly the keys {', '.join(sorted(known))}")
        inner_cls = import_controller_class(str(config["inner_class"]), _ALLOWED_MODULES, StateFilterError)
        try:
            inner = inner_cls.from_config(config["inner"])  # type: ignore[attr-defined]
        except UcfasError:
            raise
        except Exception as exc:
            raise StateFilterError(f"cannot rebuild {config['inner_class']}: {exc}") from None
        return cls(inner, ConsistentVelocity.from_dict(config["velocity_filter"]))
