"""Analysis building blocks: mode decoding (checked against pymavlink's tables), sequence-gap
counting, loop timing, phase and mode segmentation."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from ucfas_mav.analysis.run import (
    ARDUCOPTER_MODES,
    PX4_AUTO_SUB_MODES,
    PX4_MAIN_MODES,
    decode_mode,
    loop_timing,
    message_loss,
    mode_timeline,
    phase_segments,
)

CUSTOM = 1
ARMED = 128


def test_px4_modes_agree_with_pymavlink() -> None:
    """Every main mode and AUTO sub mode pymavlink knows decodes to the same name."""
    checked = 0
    for name, (_, main, sub) in mavutil.px4_map.items():
        custom_mode = (main << 16) | (sub << 24)
        ours = decode_mode(12, CUSTOM, custom_mode)
        theirs = mavutil.interpret_px4_mode(CUSTOM, custom_mode)
        assert theirs == name
        if main == 4:  # AUTO.<sub>; pymavlink drops the AUTO prefix and calls FOLLOW_TARGET FOLLOWME
            assert ours == "AUTO." + {"FOLLOWME": "FOLLOW_TARGET"}.get(theirs, theirs)
        else:
            assert ours == theirs
        checked += 1
    assert checked >= 14
    assert decode_mode(12, CUSTOM, 0x00060000) == "OFFBOARD"
    assert decode_mode(12, CUSTOM | ARMED, (4 << 16) | (3 << 24)) == "AUTO.LOITER"
    assert decode_mode(12, CUSTOM, (4 << 16) | (6 << 24)) == "AUTO.LAND"
    assert decode_mode(12, CUSTOM, 3 << 16) == "POSCTL"
    assert decode_mode(12, CUSTOM, 4 << 16) == "AUTO"
    assert decode_mode(12, CUSTOM, (4 << 16) | (99 << 24)) == "AUTO.99"
    assert decode_mode(12, CUSTOM, (3 << 16) | (1 << 24)) == "POSCTL.ORBIT"
    assert decode_mode(12, CUSTOM, 77 << 16) == f"MODE({77 << 16})"
    assert decode_mode(12, 0, 6 << 16) == f"MODE({6 << 16})"  # custom mode not enabled
    assert set(PX4_MAIN_MODES) == set(range(1, 11)) and PX4_AUTO_SUB_MODES[3] == "LOITER"


def test_arducopter_modes_agree_with_pymavlink() -> None:
    assert mavutil.mode_mapping_acm == ARDUCOPTER_MODES
    for number, name in mavutil.mode_mapping_acm.items():
        assert decode_mode(3, CUSTOM, number) == name
    assert decode_mode(3, CUSTOM | ARMED, 4) == "GUIDED"
    assert decode_mode(3, CUSTOM, 20) == "GUIDED_NOGPS"
    assert decode_mode(3, CUSTOM, 99) == "MODE(99)"


def test_message_loss_wraps_and_separates_sources() -> None:
    # source A: 250..255, 0..3 (no loss across the wrap), then jump 3 -> 7 (3 lost)
    a = [*range(250, 256), 0, 1, 2, 3, 7]
    # source B: 10, 12 (1 lost), 12 again (duplicate: a full wrap of 255), 13
    b = [10, 12, 12, 13]
    sysid = [1] * len(a) + [2] * len(b)
    compid = [1] * len(a) + [1] * len(b)
    seq = a + b
    # interleave arrival order: per-source order is kept
    order = np.argsort(np.r_[np.arange(len(a)) * 2.0, np.arange(len(b)) * 2.0 + 1.0], kind="stable")
    res = message_loss(np.array(sysid)[order], np.array(compid)[order], np.array(seq)[order])
    got = {(s.sysid, s.compid): (s.received, s.lost) for s in res}
    assert got == {(1, 1): (len(a), 3), (2, 1): (len(b), 1 + 255)}
    assert message_loss(np.array([]), np.array([]), np.array([])) == ()
    (one,) = message_loss(np.array([5]), np.array([190]), np.array([42]))
    assert (one.received, one.lost, one.loss_ratio) == (1, 0, 0.0)


def test_loop_timing_without_metadata_uses_median_period() -> None:
    period = 2_000_000  # 500 Hz
    tx = np.cumsum(np.r_[0, np.full(99, period)])
    tx[50:] += 5_000_000  # one interval of 7 ms: 3.5 periods, 3 without a setpoint (4 - 1, half to even)
    rx = tx - 250_000
    t = loop_timing(rx, tx)
    assert t.period_source == "median" and t.period_nominal_ms == pytest.approx(2.0)
    assert t.setpoint_gaps == 3 and t.longest_interval_ms == pytest.approx(7.0)
    assert t.latency_p50_ms == t.latency_max_ms == pytest.approx(0.25)
    t = loop_timing(rx, tx, nominal_period_s=0.001)  # asked for 1 kHz: every interval misses a period
    assert t.period_source == "metadata" and t.setpoint_gaps == 98 * 1 + 6
    with pytest.raises(ValueError):
        loop_timing(np.array([]), np.array([]))


def test_mode_timeline_segments() -> None:
    t = np.arange(6, dtype=float)
    base = np.array([CUSTOM, CUSTOM, CUSTOM | ARMED, CUSTOM | ARMED, CUSTOM | ARMED, CUSTOM])
    custom = np.array([3, 3, 6, 6, 4 | (3 << 8), 4 | (3 << 8)]) << 16
    segs = mode_timeline(t, 12, base, custom, np.full(6, 4))
    assert [(s.mode, s.armed, s.start_host_s, s.end_host_s, s.heartbeats) for s in segs] == [
        ("POSCTL", False, 0.0, 2.0, 2),
        ("OFFBOARD", True, 2.0, 4.0, 2),
        ("AUTO.LOITER", True, 4.0, 5.0, 1),
        ("AUTO.LOITER", False, 5.0, 5.0, 1),
    ]


def test_phase_segments() -> None:
    phase = np.array(["takeoff"] * 3 + ["track"] * 4 + ["land"] * 2)
    step = np.arange(9) + 10
    segs = phase_segments(step, phase, step * 0.5, step * 1.0)
    assert [(s.phase, s.first_step, s.last_step, s.steps) for s in segs] == [
        ("takeoff", 10, 12, 3), ("track", 13, 16, 4), ("land", 17, 18, 2)]
    assert segs[1].start_time_s == 6.5 and segs[1].end_host_s == 16.0


@pytest.mark.parametrize("lockstep", [False, True])
def test_setpoint_gaps_on_the_control_clock(tmp_path, lockstep: bool) -> None:
    """Real time: host setpoint intervals; lockstep: vehicle-time gaps between steps."""
    from support.synthetic_log import SynthSpec, write_synthetic_log

    from ucfas_mav.analysis.run import analyze

    spec = SynthSpec(preflight_s=0.4, takeoff_s=0.4, track_s=2.0, hold_s=0.4, land_s=0.4, settle_s=1.0,
                     missed=(500,), near_miss=(), seq_skips={}, other_seq_skips={},
                     lockstep=lockstep, skipped_states=(300, 301, 700))
    log = tmp_path / "run.mcap"
    write_synthetic_log(log, spec)
    t = analyze(log, settle_s=1.0).timing
    assert t is not None
    assert t.period_clock == ("vehicle" if lockstep else "host")
    assert t.period_nominal_ms == pytest.approx(4.0) and t.period_source == "metadata"
    # lockstep: steps 300 and 301 each follow a skipped state, so does 700 -> 3 gaps of 8 ms
    assert t.setpoint_gaps == (3 if lockstep else 1)
    assert t.longest_interval_ms == pytest.approx(10.0)  # host clock in both cases
