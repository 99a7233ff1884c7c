"""A simple LiPo battery for the bundled vehicle: capacity, open-circuit curve, sag with current.

I/O free. The current comes from the rotors' thrust through actuator-disk (momentum) theory:
a rotor of disk area A making thrust T in still air needs the ideal induced power
T^1.5 / sqrt(2 rho A); the electrical power is that over the propulsion efficiency eta
(figure of merit x motor/ESC efficiency), plus an avionics draw. With the pack voltage V:

    I = (sum_i T_i^1.5 / sqrt(2 rho A) / eta + P_avionics) / V

The terminal voltage is the open-circuit voltage of the state of charge minus the sag over
the internal resistance, V = n_cells OCV(soc) - I R, solved together with I (quadratic in
V: V^2 - n OCV V + P R = 0, the larger root). The state of charge falls by I dt / capacity.

OCV(soc) per cell: linear from BAT1_V_EMPTY at soc 0 to BAT1_V_CHARGED at soc 1 (PX4's own
``Battery`` estimate is the same straight line between those two parameters, see
``src/lib/battery/battery.cpp``), so the remaining charge a client reads is consistent with
the voltage PX4 would infer.

Default numbers (a 3S 1500 mAh pack on the 0.625 kg, 0.17 m-arm quad with 5-inch rotors):
A = pi 0.0635^2 m^2, eta 0.5, avionics 2 W, R = 0.03 ohm. At hover (T_i = 1.53 N) the
rotors draw about 86 W, i.e. ~7.6 A at 11.3 V, a sag of ~0.23 V and ~12 minutes of hover.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

AIR_DENSITY_KGPM3 = 1.225


@dataclass(frozen=True, slots=True)
class BatteryConfig:
    """The pack and the propulsion it feeds (SI).

    Attributes:
        cells: number of cells in series (PX4 BAT1_N_CELLS).
        capacity_ah: charge at full [A h] (PX4 BAT1_CAPACITY is in mAh).
        v_charged_cell_v, v_empty_cell_v: open-circuit cell voltage full / empty [V]
            (PX4 BAT1_V_CHARGED, BAT1_V_EMPTY).
        internal_resistance_ohm: whole-pack internal resistance [ohm] (PX4 BAT1_R_INTERNAL).
        rotor_radius_m: rotor radius for the disk area [m].
        propulsion_efficiency: eta, induced power over electrical power (0, 1].
        avionics_power_w: constant draw while powered [W].
    """

    cells: int = 3
    capacity_ah: float = 1.5
    v_charged_cell_v: float = 4.05
    v_empty_cell_v: float = 3.5
    internal_resistance_ohm: float = 0.03
    rotor_radius_m: float = 0.0635
    propulsion_efficiency: float = 0.5
    avionics_power_w: float = 2.0

    def __post_init__(self) -> None:
        if isinstance(self.cells, bool) or not isinstance(self.cells, int) or not 1 <= self.cells <= 14:
            raise ValueError(f"cells must be an integer in [1, 14], got {self.cells!r}")
        for name in ("capacity_ah", "v_charged_cell_v", "v_empty_cell_v", "rotor_radius_m",
                     "propulsion_efficiency"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be > 0, got {v}")
        if not self.v_empty_cell_v < self.v_charged_cell_v:
            raise ValueError("v_empty_cell_v must be below v_charged_cell_v")
        if self.propulsion_efficiency > 1.0:
            raise ValueError("propulsion_efficiency must be <= 1")
        for name in ("internal_resistance_ohm", "avionics_power_w"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be >= 0, got {v}")

    @property
    def disk_area_m2(self) -> float:
        """Rotor disk area pi r^2 [m^2]."""
        return math.pi * self.rotor_radius_m ** 2


def rotor_power_w(config: BatteryConfig, rotor_thrusts_n: tuple[float, ...]) -> float:
    """Electrical power of the rotors [W]: sum T^1.5 / sqrt(2 rho A) / eta (negative thrusts count 0)."""
    k = 1.0 / (math.sqrt(2.0 * AIR_DENSITY_KGPM3 * config.disk_area_m2) * config.propulsion_efficiency)
    return k * sum(t ** 1.5 for t in rotor_thrusts_n if t > 0.0)


class Battery:
    """State of charge, voltage and current of the pack (see the module docstring)."""

    def __init__(self, config: BatteryConfig | None = None) -> None:
        self.config = config or BatteryConfig()
        c = self.config
        self._k_power = 1.0 / (math.sqrt(2.0 * AIR_DENSITY_KGPM3 * c.disk_area_m2) * c.propulsion_efficiency)
        self.reset()

    def step_rotors(self, dt_s: float, rotor_speeds_radps: tuple[float, ...], kf_nps2: float) -> None:
        """:meth:`step` with the rotors' power (thrust k_f w^2 each, ``kf_nps2`` = k_f, see
        :func:`rotor_power_w`) plus the avionics draw: the vehicle's call once per control period."""
        kf = kf_nps2
        p = 0.0
        for w in rotor_speeds_radps:
            t = kf * w * w
            p += t * math.sqrt(t)
        self.step(dt_s, self._k_power * p + self.config.avionics_power_w)

    def reset(self, soc: float = 1.0) -> None:
        """Full (or ``soc`` in [0, 1]) and at rest."""
        self.soc = min(1.0, max(0.0, soc))
        self._soc0 = self.soc
        self.consumed_ah = 0.0
        self.current_a = 0.0
        self.voltage_v = self.open_circuit_v

    @property
    def open_circuit_v(self) -> float:
        """Open-circuit pack voltage n OCV(soc) [V]."""
        c = self.config
        return c.cells * (c.v_empty_cell_v + self.soc * (c.v_charged_cell_v - c.v_empty_cell_v))

    def load(self, power_w: float) -> tuple[float, float]:
        """Terminal voltage [V] and current [A] while drawing ``power_w`` [W] (no state change).

        Solves V = OCV - I R with I = P / V; beyond the pack's maximum power (OCV^2 / 4R) the
        voltage collapses to OCV / 2 and the current is limited to OCV / 2R.
        """
        ocv = self.open_circuit_v
        r = self.config.internal_resistance_ohm
        p = max(0.0, power_w) if math.isfinite(power_w) else 0.0
        if r == 0.0:
            return ocv, p / ocv
        disc = ocv * ocv - 4.0 * p * r
        v = 0.5 * (ocv + math.sqrt(disc)) if disc > 0.0 else 0.5 * ocv
        return v, (ocv - v) / r

    def step(self, dt_s: float, power_w: float) -> None:
        """Draw ``power_w`` [W] for ``dt_s`` [s]: update voltage, current and charge."""
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            return
        v, i = self.load(power_w)
        self.voltage_v, self.current_a = v, i
        self.consumed_ah += i * dt_s / 3600.0
        self.soc = max(0.0, self._soc0 - self.consumed_ah / self.config.capacity_ah)

    @property
    def remaining(self) -> float:
        """State of charge [0, 1]."""
        return self.soc
