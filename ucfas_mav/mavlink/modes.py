"""Flight-mode numbers of PX4 and ArduCopter as they appear in HEARTBEAT.custom_mode.

One table for the bridge (``ucfas_mav.mavlink.autopilot``: handshake messages) and the log
analysis (``ucfas_mav.analysis.run``: the mode timeline).
"""

from __future__ import annotations

#: PX4 ``custom_mode`` main modes (``(custom_mode >> 16) & 0xFF``), px4_custom_mode.h.
PX4_MAIN_MODES: dict[int, str] = {
    1: "MANUAL",
    2: "ALTCTL",
    3: "POSCTL",
    4: "AUTO",
    5: "ACRO",
    6: "OFFBOARD",
    7: "STABILIZED",
    8: "RATTITUDE",
    9: "SIMPLE",
    10: "TERMINATION",
}
#: PX4 AUTO sub modes (``(custom_mode >> 24) & 0xFF``).
PX4_AUTO_SUB_MODES: dict[int, str] = {
    1: "READY",
    2: "TAKEOFF",
    3: "LOITER",
    4: "MISSION",
    5: "RTL",
    6: "LAND",
    7: "RTGS",  # deprecated (removed 2020)
    8: "FOLLOW_TARGET",
    9: "PRECLAND",
    10: "VTOL_TAKEOFF",
}
#: PX4 POSCTL sub modes.
PX4_POSCTL_SUB_MODES: dict[int, str] = {1: "ORBIT", 2: "SLOW"}
#: ArduCopter flight modes (custom_mode numbers, ArduCopter/mode.h; legacy numbers as pymavlink).
ARDUCOPTER_MODES: dict[int, str] = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    8: "POSITION",  # legacy
    9: "LAND",
    10: "OF_LOITER",  # legacy
    11: "DRIFT",
    13: "SPORT",
    14: "FLIP",
    15: "AUTOTUNE",
    16: "POSHOLD",
    17: "BRAKE",
    18: "THROW",
    19: "AVOID_ADSB",
    20: "GUIDED_NOGPS",
    21: "SMART_RTL",
    22: "FLOWHOLD",
    23: "FOLLOW",
    24: "ZIGZAG",
    25: "SYSTEMID",
    26: "AUTOROTATE",
    27: "AUTO_RTL",
    28: "TURTLE",
    29: "RATE_ACRO",
}
