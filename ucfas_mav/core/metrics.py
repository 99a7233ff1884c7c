"""Tracking metrics shared by ``simulate``, ``fly``, ``analyze`` and ``bench``.

One definition, so the numbers that ``ucfas-mav fly --json`` prints and those
``ucfas-mav analyze --json`` computes from the log are the same numbers.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike

from ucfas_mav.core.frames import TWO_PI

DEFAULT_SETTLE_S = 10.0


@dataclass(frozen=True, slots=True)
class TrackingMetrics:
    """Tracking quality of one run.

    Errors are taken over samples with ``time >= start + settle_s``; if the run is
    shorter than that, over its last half (``settle_s`` then reports what was used).

    Attributes:
        position_rms_m: RMS of the 3-D position error norm [m].
        position_max_m: max of the 3-D position error norm [m].
        axis_rms_m: RMS error per NED axis (north, east, down) [m].
        axis_max_m: max absolute error per NED axis [m].
        yaw_rms_rad, yaw_max_rad: RMS and max of the wrapped yaw error [rad].
        saturated_s: total time with any actuator limit active (whole run) [s].
        settle_s: the settling time excluded from the error statistics [s].
        duration_s: run length [s].
        samples: number of samples the errors were taken over.
        effort_thrust_n_rms: RMS collective thrust over the window [N] (nan if unknown).
        effort_torque_nm_rms: RMS torque norm over the window [N m] (nan if unknown).
    """

    position_rms_m: float
    position_max_m: float
    axis_rms_m: tuple[float, float, float]
    axis_max_m: tuple[float, float, float]
    yaw_rms_rad: float
    yaw_max_rad: float
    saturated_s: float
    settle_s: float
    duration_s: float
    samples: int
    effort_thrust_n_rms: float = float("nan")
    effort_torque_nm_rms: float = float("nan")

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form (tuples become lists)."""
        d = asdict(self)
        d["axis_rms_m"] = list(self.axis_rms_m)
        d["axis_max_m"] = list(self.axis_max_m)
        return d


def tracking_metrics(
    time_s: ArrayLike,
    position_ned_m: ArrayLike,
    reference_ned_m: ArrayLike,
    yaw_rad: ArrayLike,
    reference_yaw_rad: ArrayLike,
    *,
    saturated: ArrayLike | None = None,
    thrust_n: ArrayLike | None = None,
    torque_frd_nm: ArrayLike | None = None,
    settle_s: float = DEFAULT_SETTLE_S,
) -> TrackingMetrics:
    """Compute :class:`TrackingMetrics` from time series.

    Args:
        time_s: sample times, shape (N,), non-decreasing [s].
        position_ned_m, reference_ned_m: flown and reference positions, shape (N, 3) [m].
        yaw_rad, reference_yaw_rad: flown and reference yaw, shape (N,) [rad].
        saturated: per-sample flag, any actuator limit active; its time is summed
            with each sample holding until the next one.
        thrust_n, torque_frd_nm: commands (N,) and (N, 3), for the effort figures.
        settle_s: time after the first sample excluded from the error statistics [s].
    """
    t = np.asarray(time_s, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise ValueError("time_s must be a non-empty 1-D array")
    p = np.asarray(position_ned_m, dtype=float).reshape(-1, 3)
    r = np.asarray(reference_ned_m, dtype=float).reshape(-1, 3)
    y = np.asarray(yaw_rad, dtype=float)
    yr = np.asarray(reference_yaw_rad, dtype=float)
    if not (len(p) == len(r) == len(y) == len(yr) == len(t)):
        raise ValueError("all series must have the same length")
    duration = float(t[-1] - t[0])
    used_settle = float(settle_s)
    window = t >= t[0] + used_settle
    if not window.any() or window.sum() < 2:
        used_settle = 0.5 * duration
        window = t >= t[0] + used_settle
    err = p[window] - r[window]
    norm = np.linalg.norm(err, axis=1)
    yaw_err = (y[window] - yr[window] + np.pi) % TWO_PI - np.pi
    dt = np.diff(t, append=t[-1])
    sat_s = float(np.sum(dt[np.asarray(saturated, dtype=bool)])) if saturated is not None else 0.0
    thrust_rms = float("nan")
    torque_rms = float("nan")
    if thrust_n is not None:
        thrust_rms = float(np.sqrt(np.mean(np.asarray(thrust_n, dtype=float)[window] ** 2)))
    if torque_frd_nm is not None:
        tq = np.asarray(torque_frd_nm, dtype=float).reshape(-1, 3)[window]
        torque_rms = float(np.sqrt(np.mean(np.sum(tq**2, axis=1))))
    return TrackingMetrics(
        position_rms_m=float(np.sqrt(np.mean(norm**2))),
        position_max_m=float(norm.max()),
        axis_rms_m=tuple(float(v) for v in np.sqrt(np.mean(err**2, axis=0))),  # type: ignore[arg-type]
        axis_max_m=tuple(float(v) for v in np.abs(err).max(axis=0)),  # type: ignore[arg-type]
        yaw_rms_rad=float(np.sqrt(np.mean(yaw_err**2))),
        yaw_max_rad=float(np.abs(yaw_err).max()),
        saturated_s=sat_s,
        settle_s=used_settle,
        duration_s=duration,
        samples=int(window.sum()),
        effort_thrust_n_rms=thrust_rms,
        effort_torque_nm_rms=torque_rms,
    )


def setpoint_gap_periods(interval_s: float, period_s: float) -> int:
    """Control periods without a setpoint in one interval between consecutive setpoints.

    An interval of ``interval_s`` [s] at a control period of ``period_s`` [s] counts
    ``round(interval_s / period_s) - 1`` periods (none below 1.5 periods). ``ucfas-mav fly``
    sums it step by step and ``ucfas-mav analyze`` over the log (:func:`setpoint_gaps`),
    on the clock that paces the loop: the host clock in real time, the vehicle clock in
    lockstep.
    """
    gap = round(interval_s / period_s) - 1
    return gap if gap > 0 else 0


def setpoint_gaps(intervals_s: ArrayLike, period_s: float) -> int:
    """:func:`setpoint_gap_periods` summed over many intervals [s] (non-finite ones skipped)."""
    ratio = np.asarray(intervals_s, dtype=float) / period_s
    gaps = np.rint(ratio[np.isfinite(ratio)]) - 1.0  # rint and round() both round half to even
    return int(gaps[gaps > 0].sum())
