"""Each baseline flies the paper's spiral (and recovers from a large initial error) in process.

Bounds are the measured values on this set-up (paper vehicle, 250 Hz, 20 s, errors after
10 s) with margin: geometric 4.3e-8 m RMS, 9e-6 rad yaw RMS (both exact feed-forward, so
at the zero-order-hold residual, like UC-FAS); cascade 1.1e-3 m, 7.2e-3 rad (velocity and
acceleration feed-forward only, no jerk/snap: a lag on the turning reference).
"""

from __future__ import annotations

import pytest

from ucfas_mav.bench import BenchCase, run_case
from ucfas_mav.core.params import VehicleParams

PARAMS = VehicleParams.paper()

BOUNDS = {
    # controller: (position RMS [m], position max [m], yaw RMS [rad])
    "geometric": (1e-6, 2e-6, 1e-4),
    "cascade": (3e-3, 5e-3, 2e-2),
}


@pytest.mark.parametrize("controller", sorted(BOUNDS))
@pytest.mark.parametrize("reference", ["spiral", "large-error"])
def test_baseline_tracks_the_paper_spiral(controller: str, reference: str) -> None:
    r = run_case(BenchCase(controller, reference, PARAMS, duration_s=20.0, settle_s=10.0))
    assert r.status == "ok", r.error or r.divergence_reason
    m = r.metrics
    rms, peak, yaw = BOUNDS[controller]
    assert m.position_rms_m < rms
    assert m.position_max_m < peak
    assert m.yaw_rms_rad < yaw
    assert m.samples == 2500
    if reference == "large-error":
        # It started 3 m away (2 m N, 2 m W, 1 m below) and 1 rad off in yaw, and recovered.
        assert r.peak_position_error_m == pytest.approx(3.0, rel=1e-6)
        assert 0.5 < r.recovery_s < 4.0  # measured: geometric 1.1 s, cascade 2.6 s to within 10 cm
        if controller == "cascade":
            assert r.max_tilt_deg <= 45.0 + 1.0  # PX4 MPC_TILTMAX_AIR, plus the attitude loop's lag
    # The tracking is not trivially perfect either (the bounds are not vacuous).
    assert m.position_rms_m > rms / 1e4
