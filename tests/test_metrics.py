"""Tracking metrics on synthetic series with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from ucfas_mav.core.metrics import tracking_metrics


def test_known_errors() -> None:
    t = np.arange(0.0, 20.0, 0.01)
    ref = np.zeros((t.size, 3))
    pos = ref.copy()
    pos[:, 1] = np.where(t < 10.0, 5.0, 0.1)  # large before settling, 0.1 m east after
    pos[t >= 15.0, 2] = -0.2  # and 0.2 m up in the last 5 s
    yaw_ref = np.full(t.size, np.pi - 0.01)
    yaw = np.full(t.size, -np.pi + 0.01)  # 0.02 rad across the wrap
    sat = t < 1.0
    m = tracking_metrics(t, pos, ref, yaw, yaw_ref, saturated=sat, settle_s=10.0)
    win = t >= 10.0
    expect = np.sqrt(np.mean(np.where(t[win] >= 15.0, 0.1**2 + 0.2**2, 0.1**2)))
    assert m.position_rms_m == pytest.approx(expect)
    assert m.position_max_m == pytest.approx(np.hypot(0.1, 0.2))
    assert m.axis_max_m == pytest.approx((0.0, 0.1, 0.2))
    assert m.yaw_rms_rad == pytest.approx(0.02)
    assert m.saturated_s == pytest.approx(1.0, abs=0.011)
    assert m.samples == int(win.sum())
    assert m.settle_s == 10.0


def test_short_run_uses_last_half_and_bad_shapes() -> None:
    t = np.linspace(0.0, 4.0, 401)
    z = np.zeros((t.size, 3))
    m = tracking_metrics(t, z, z, np.zeros(t.size), np.zeros(t.size), settle_s=10.0)
    assert m.settle_s == pytest.approx(2.0)
    with pytest.raises(ValueError, match="same length"):
        tracking_metrics(t, z[:-1], z, np.zeros(t.size), np.zeros(t.size))
    with pytest.raises(ValueError, match="non-empty"):
        tracking_metrics([], [], [], [], [])


def test_strict_json_makes_reports_strict_json() -> None:
    import json

    import numpy as np

    from ucfas_mav.core.jsonsafe import strict_json

    tree = {"a": (1.0, float("nan")), 2: [float("inf"), np.float64(0.5), np.int64(3), np.bool_(True)]}
    tree["p"] = None
    out = strict_json(tree)
    assert out == {"a": [1.0, None], "2": [None, 0.5, 3, True], "p": None}
    assert isinstance(out["2"][2], int) and isinstance(out["2"][3], bool)
    json.dumps(out, allow_nan=False)
