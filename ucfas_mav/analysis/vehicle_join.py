"""What the autopilot did with each body-rate setpoint: the bridge's record of a flight joined
with the autopilot's own log (I/O-free; the logs are read by :mod:`ucfas_mav.analysis.vehicle_log`).

Both sides are put on one clock, the vehicle's time since boot, without estimating any
offset: SET_ATTITUDE_TARGET carries ``time_boot_ms`` of the state it answers (the bridge sets
it, :mod:`ucfas_mav.mavlink.setpoints`), and the autopilot stamps what it logs on the same
clock (PX4: ``hrt_absolute_time``, which its MAVLink streams send as ``time_boot_ms``,
``src/modules/mavlink/streams/ATTITUDE_TARGET.hpp``; ArduPilot: DataFlash ``TimeUS`` is
``AP_HAL::micros64()`` and MAVLink ``time_boot_ms`` is ``AP_HAL::millis()``, both since boot).

For every setpoint the autopilot reports using (PX4 ``vehicle_rates_setpoint``, ArduCopter
``RATE`` ``RDes/PDes/YDes``, MAVLink ATTITUDE_TARGET), the join looks for the newest setpoint
the bridge sent, for a state measured at or before that time, that carries the same values
(to float32 rounding): the setpoint in use *is* that one. From the matches:

* latency [ms]: from the vehicle time of the state a setpoint answers to the vehicle time at
  which the autopilot reports it in use: the whole loop as the vehicle sees it (state
  downlink, the bridge, setpoint uplink, the autopilot picking it up), bounded above by the
  autopilot's logging interval of the used setpoint;
* error [rad/s, normalised thrust]: what the autopilot used minus what the bridge had sent
  one median latency earlier (zero where the autopilot uses what it is sent; its clipping,
  filtering or substitution otherwise);
* response [rad/s]: the autopilot's measured body rate minus the setpoint it was using then.

Where the autopilot logs a rate target it derived from the setpoint rather than the setpoint
itself (ArduCopter's ``RATE.RDes`` is the target after input shaping and attitude-error
correction: it rarely equals a sent value to float32), few or none match. The delay is then
estimated by a fit: the lag ``d`` (0 to :data:`MAX_FIT_LAG_S` in :data:`FIT_STEP_S` steps)
minimising the RMS of used minus the sent setpoint in force at ``t - d`` over the overlap
(:func:`fit_lag`); used minus sent is taken at that lag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Values equal to float32 rounding (float32 in MAVLink and ULog; DataFlash degrees).
MATCH_RTOL = 1e-5
MATCH_ATOL = 1e-6
#: Oldest sent setpoint a used one can be [s] (older: unmatched).
MAX_AGE_S = 1.0
#: Largest delay the fit tries [s], and its step [s] (the logs stamp in ms or finer).
MAX_FIT_LAG_S = 0.5
FIT_STEP_S = 0.001
#: Matched fraction of the used setpoints in the overlap below which the fitted lag is used.
MIN_MATCHED_FRACTION = 0.5
#: Clock resolution slack [s]: the logs stamp in ms (MAVLink) or us (ULog, DataFlash).
_TIME_SLACK_S = 1e-7


@dataclass(frozen=True)
class SetpointSeries:
    """Body-rate setpoints on the vehicle's clock, in time order.

    Attributes:
        time_s: vehicle time since boot [s] (sent: of the state answered; used: of the report).
        rates_frd_radps: body-rate setpoints (N, 3) [rad/s], FRD.
        thrust: normalised collective thrust (N,) [0..1]; NaN where not logged.
    """

    time_s: np.ndarray
    rates_frd_radps: np.ndarray
    thrust: np.ndarray

    def __len__(self) -> int:
        return int(self.time_s.size)

    @staticmethod
    def of(
        time_s: np.ndarray, rates_frd_radps: np.ndarray, thrust: np.ndarray | None = None
    ) -> SetpointSeries:
        """A series sorted by time (stable), thrust NaN when None."""
        t = np.asarray(time_s, dtype=float).reshape(-1)
        r = np.asarray(rates_frd_radps, dtype=float).reshape(-1, 3)
        th = np.full(t.size, np.nan) if thrust is None else np.asarray(thrust, dtype=float).reshape(-1)
        order = np.argsort(t, kind="stable")
        return SetpointSeries(t[order], r[order], th[order])


@dataclass(frozen=True)
class SetpointJoin:
    """The join of sent and used setpoints.

    Attributes:
        sent, used: the two series.
        match: per used setpoint, the index of the sent one it is (-1: none within
            :data:`MAX_AGE_S` carries its values).
        latency_s: per used setpoint, its report time minus the matched sent setpoint's state
            time [s] (NaN if unmatched). Where identical setpoints repeat (a vehicle on the
            ground, all zeros) the newest is taken: a lower bound.
        error_rates_frd_radps: per used setpoint, used minus the sent setpoint in force one
            median latency earlier (N, 3) [rad/s] (NaN before the first sent one).
        error_thrust: the same for the normalised thrust (NaN where either is not logged).
        overlap_s: (first, last) vehicle time both series cover [s].
        fit_lag_s: the lag minimising the RMS of used minus sent (:func:`fit_lag`) [s]
            (NaN without an overlap).
        fit_rms_radps: that RMS over the three axes [rad/s] (NaN without an overlap).
        shift_source: what the errors are taken at: ``"matched"`` (the matches' median
            latency) or ``"fit"`` (the fitted lag, when under :data:`MIN_MATCHED_FRACTION`
            of the used setpoints match).
    """

    sent: SetpointSeries
    used: SetpointSeries
    match: np.ndarray
    latency_s: np.ndarray
    error_rates_frd_radps: np.ndarray
    error_thrust: np.ndarray
    overlap_s: tuple[float, float]
    fit_lag_s: float = math.nan
    fit_rms_radps: float = math.nan
    shift_source: str = "matched"

    @property
    def in_overlap(self) -> np.ndarray:
        """Per used setpoint: inside the time both series cover."""
        t = self.used.time_s
        return (t >= self.overlap_s[0]) & (t <= self.overlap_s[1])

    @property
    def matched_count(self) -> int:
        """Used setpoints in the overlap that are a sent one."""
        return int(np.count_nonzero((self.match >= 0) & self.in_overlap))

    @property
    def overlap_latency_s(self) -> np.ndarray:
        """Latencies of the matched used setpoints in the overlap [s] (after the bridge's last
        setpoint, a vehicle that holds it would show ever longer ones)."""
        lat = self.latency_s[self.in_overlap]
        return lat[np.isfinite(lat)]

    @property
    def median_latency_s(self) -> float:
        lat = self.overlap_latency_s
        return float(np.median(lat)) if lat.size else math.nan

    def to_dict(self) -> dict[str, object]:
        """Counts and statistics (JSON-ready: None for what cannot be computed)."""
        inside = self.in_overlap
        lat_ms = self.overlap_latency_s * 1e3

        def stat(x: np.ndarray, fn) -> float | None:
            x = x[np.isfinite(x)]
            return float(fn(x)) if x.size else None

        err = self.error_rates_frd_radps[inside]
        return {
            "sent_setpoints": len(self.sent),
            "used_setpoints": len(self.used),
            "used_in_overlap": int(np.count_nonzero(inside)),
            "matched": self.matched_count,
            "unmatched_in_overlap": int(np.count_nonzero(inside & (self.match < 0))),
            "overlap_s": [float(self.overlap_s[0]), float(self.overlap_s[1])],
            "latency_ms_min": stat(lat_ms, np.min),
            "latency_ms_p50": stat(lat_ms, np.median),
            "latency_ms_p90": stat(lat_ms, lambda x: np.percentile(x, 90)),
            "latency_ms_max": stat(lat_ms, np.max),
            "error_rates_rms_radps": [stat(err[:, k], lambda x: np.sqrt(np.mean(x * x))) for k in range(3)],
            "error_rates_max_radps": [stat(np.abs(err[:, k]), np.max) for k in range(3)],
            "error_thrust_rms": stat(self.error_thrust[inside], lambda x: np.sqrt(np.mean(x * x))),
            "fit_lag_ms": None if math.isnan(self.fit_lag_s) else round(self.fit_lag_s * 1e3, 6),
            "fit_rms_radps": None if math.isnan(self.fit_rms_radps) else self.fit_rms_radps,
            "error_at": self.shift_source,
        }


def _close(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a - b) <= MATCH_ATOL + MATCH_RTOL * np.abs(b)


def join_setpoints(
    sent: SetpointSeries, used: SetpointSeries, *, max_age_s: float = MAX_AGE_S
) -> SetpointJoin:
    """Match every used setpoint to the newest sent one with its values (see the module)."""
    n = len(used)
    match = np.full(n, -1, dtype=np.int64)
    latency = np.full(n, np.nan)
    st, sr, sth = sent.time_s, sent.rates_frd_radps, sent.thrust
    # the sent ones answering states at or before each report
    hi = np.searchsorted(st, used.time_s + _TIME_SLACK_S, side="right")
    lo = np.searchsorted(st, used.time_s - max_age_s, side="left")
    for j in range(n):
        a, b = int(lo[j]), int(hi[j])
        if b <= a:
            continue
        ok = _close(sr[a:b], used.rates_frd_radps[j]).all(axis=1)
        if math.isfinite(used.thrust[j]):
            thrust_ok = _close(sth[a:b], used.thrust[j]) | ~np.isfinite(sth[a:b])
            ok &= thrust_ok
        hits = np.flatnonzero(ok)
        if hits.size:
            k = a + int(hits[-1])
            match[j] = k
            latency[j] = round(used.time_s[j] - st[k], 7)  # to the logs' clock resolution
    ut = used.time_s
    if len(sent) and n:
        lo_s, hi_s = max(float(st[0]), float(ut[0])), min(float(st[-1]), float(ut[-1]))
        lat = latency[np.isfinite(latency) & (ut >= lo_s) & (ut <= hi_s)]
    else:
        lat = np.zeros(0)
    lag, lag_rms = fit_lag(sent, used)
    inside_n = int(np.count_nonzero((ut >= lo_s) & (ut <= hi_s))) if len(sent) and n else 0
    if lat.size and lat.size >= MIN_MATCHED_FRACTION * inside_n:
        shift, source = float(np.median(lat)), "matched"
    elif math.isfinite(lag):
        shift, source = lag, "fit"
    else:
        shift, source = (float(np.median(lat)) if lat.size else 0.0), "matched"
    k_force = np.searchsorted(st, used.time_s - shift + _TIME_SLACK_S, side="right") - 1
    has = k_force >= 0
    err = np.full((n, 3), np.nan)
    err_th = np.full(n, np.nan)
    err[has] = used.rates_frd_radps[has] - sr[k_force[has]]
    err_th[has] = used.thrust[has] - sth[k_force[has]]
    if len(sent) and n:
        overlap = (max(float(st[0]), float(ut[0])), min(float(st[-1]) + shift, float(ut[-1])))
    else:
        overlap = (math.nan, math.nan)
    return SetpointJoin(sent, used, match, latency, err, err_th, overlap, lag, lag_rms, source)


def fit_lag(
    sent: SetpointSeries, used: SetpointSeries, *,
    max_lag_s: float = MAX_FIT_LAG_S, step_s: float = FIT_STEP_S,
) -> tuple[float, float]:
    """The lag ``d`` >= 0 [s] minimising the RMS of used(t) minus the sent setpoint in force at
    ``t - d`` (zero-order hold on the state times), over the used setpoints from the first
    sent one plus ``max_lag_s`` to the last sent one (so every lag compares the same ones);
    on a plateau of equal minima (lags within one sent period), its largest lag: the age of
    the setpoint in force, as a match's latency; with that RMS over the axes [rad/s]. (NaN, NaN) when no
    used setpoint falls there."""
    st, ut = sent.time_s, used.time_s
    if not len(sent) or not len(used):
        return math.nan, math.nan
    inside = (ut >= st[0] + max_lag_s) & (ut <= st[-1])
    if not inside.any():
        return math.nan, math.nan
    t, u = ut[inside], used.rates_frd_radps[inside]
    lags = np.arange(0.0, max_lag_s + 0.5 * step_s, step_s)
    rms = np.empty(lags.size)
    for i, d in enumerate(lags):
        k = np.searchsorted(st, t - d + _TIME_SLACK_S, side="right") - 1
        e = u - sent.rates_frd_radps[k]
        rms[i] = math.sqrt(float(np.mean(e * e)))
    low = rms <= rms.min() * (1.0 + 1e-9) + 1e-12
    i = int(np.argmax(low))
    while i + 1 < lags.size and low[i + 1]:
        i += 1  # the end of the first minimum's plateau: the hold cannot tell lags within one
        # sent period apart, and its end is the age of the setpoint in force (as a match's latency)
    return round(float(lags[i]), 9), float(rms[i])


def held(time_s: np.ndarray, values: np.ndarray, at_s: np.ndarray) -> np.ndarray:
    """Zero-order hold of ``values`` (N, ...) sampled at ``time_s`` (sorted), read at ``at_s``
    (NaN before the first sample)."""
    k = np.searchsorted(time_s, at_s, side="right") - 1
    out = np.full((np.size(at_s), *values.shape[1:]), np.nan)
    ok = k >= 0
    out[ok] = values[k[ok]]
    return out


def response_error(used: SetpointSeries, rate_time_s: np.ndarray, rates_frd_radps: np.ndarray) -> np.ndarray:
    """Measured body rate minus the used setpoint in force at each measurement (M, 3) [rad/s]."""
    return np.asarray(rates_frd_radps, dtype=float).reshape(-1, 3) - held(
        used.time_s, used.rates_frd_radps, np.asarray(rate_time_s, dtype=float)
    )
