"""The bridge loop's SCHED_FIFO priority in real time: validated, applied where allowed, undone."""

from __future__ import annotations

import os

import pytest

from ucfas_mav.core.rt import set_fifo_priority
from ucfas_mav.flight.bridge import BridgeConfig


def test_config_refuses_a_priority_out_of_range() -> None:
    assert BridgeConfig().realtime_priority == 5
    with pytest.raises(ValueError, match="priority"):
        BridgeConfig(realtime_priority=-1)
    with pytest.raises(ValueError, match="priority"):
        BridgeConfig(realtime_priority=100)


def test_fifo_priority_round_trip_or_refused_without_change() -> None:
    if not hasattr(os, "sched_getscheduler"):
        pytest.skip("no POSIX scheduling calls")
    before = os.sched_getscheduler(0)
    ok = set_fifo_priority(3)
    try:
        if ok:
            assert os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO
            assert os.sched_getparam(0).sched_priority == 3
        else:  # not permitted here: nothing changed
            assert os.sched_getscheduler(0) == before
    finally:
        set_fifo_priority(0)
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert set_fifo_priority(0) is False  # "back to normal" never reports a priority
