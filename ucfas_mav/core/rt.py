"""Real-time scheduling of the calling thread (Linux), shared by the bridge and the vehicle."""

from __future__ import annotations

import os


def set_fifo_priority(priority: int) -> bool:
    """The calling thread to SCHED_FIFO ``priority`` (1-99), or back to SCHED_OTHER for 0.

    With SCHED_RESET_ON_FORK, processes it starts (e.g. a recorder's writer) get normal
    scheduling. Returns True if the thread now runs under SCHED_FIFO; False for 0, and when
    the OS refuses (no root / CAP_SYS_NICE / RLIMIT_RTPRIO) or has no such call, in which
    case nothing changes.
    """
    try:
        if priority > 0:
            os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority))
        else:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError, ValueError):
        return False
    return priority > 0
