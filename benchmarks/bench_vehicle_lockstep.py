"""Lockstep control periods per second through UDP: the bundled vehicle and a minimal pymavlink client.

The vehicle runs as ``python -m sim_vehicle --lockstep`` (default profile, physics 1 kHz, control
period 4 ms = 4 physics steps, every default stream on); the client, in this process, packs one
SET_ACTUATOR_CONTROL_TARGET with pymavlink, sends it, and parses datagrams with pymavlink until the
state group (ATTITUDE + LOCAL_POSITION_NED with the next time_boot_ms) is in. One control period =
that round trip. Floor: 3,000 periods per second.

    python benchmarks/bench_vehicle_lockstep.py [--periods 3000] [--repeats 5]

Prints a human line and one JSON object (median and every repeat).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import select
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

REPO = Path(__file__).resolve().parent.parent
FLOOR_PER_S = 3000.0
ATT = mavlink2.MAVLINK_MSG_ID_ATTITUDE
LPN = mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED


class Client:
    """Minimal lockstep client: raw UDP socket + a pymavlink MAVLink object."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink2.MAVLink(None, 255, 190)
        self.mav.robust_parsing = True
        self.peer: tuple[str, int] | None = None
        self.t_ms = 0

    def send(self, msg: mavlink2.MAVLink_message) -> None:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        assert self.peer is not None
        self.sock.sendto(buf, self.peer)

    def recv(self, timeout_s: float) -> list[mavlink2.MAVLink_message]:
        r, _, _ = select.select([self.sock], [], [], timeout_s)
        if not r:
            return []
        data, addr = self.sock.recvfrom(65535)
        self.peer = addr
        return self.mav.parse_buffer(data) or []

    def wait_group(self, t_ms: int, timeout_s: float = 5.0) -> None:
        got_att = got_lpn = False
        deadline = time.monotonic() + timeout_s
        while not (got_att and got_lpn):
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no state group for t={t_ms} ms")
            for m in self.recv(left):
                mid = m.get_msgId()
                if mid == ATT and m.time_boot_ms == t_ms:
                    got_att = True
                elif mid == LPN and m.time_boot_ms == t_ms:
                    got_lpn = True
        self.t_ms = t_ms

    def setup(self) -> None:
        deadline = time.monotonic() + 20
        while self.peer is None:  # first HEARTBEAT tells us where the vehicle is
            if time.monotonic() > deadline:
                raise TimeoutError("vehicle silent")
            self.recv(0.5)
        self.send(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3))
        self.wait_group(0)
        self.send(mavlink2.MAVLink_command_long_message(1, 1, 511, 0, LPN, 4000, 0, 0, 0, 0, 0))

    def periods(self, n: int, period_ms: int = 4) -> float:
        """Run ``n`` lockstep periods; returns periods per second."""
        t0 = time.perf_counter()
        for _ in range(n):
            self.send(
                mavlink2.MAVLink_set_actuator_control_target_message(
                    0, 0, 1, 1, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
                )
            )
            self.wait_group(self.t_ms + period_ms)
        return n / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=3000, help="periods per repeat")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--physics-rate", type=float, default=None, help="vehicle physics rate [Hz]")
    args = ap.parse_args(argv)
    client = Client()
    cmd = [
        sys.executable,
        "-m",
        "sim_vehicle",
        "--lockstep",
        "--quiet",
        "--bind-host",
        "127.0.0.1",
        "--bind-port",
        "0",
        "--remote-port",
        str(client.port),
        "--lockstep-timeout",
        "5",
    ]
    if args.physics_rate:
        cmd += ["--physics-rate", str(args.physics_rate)]
    env = dict(os.environ, MAVLINK20="1", PYTHONPATH=str(REPO))
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline() if proc.stdout else ""
        if not re.match(r"^sim-vehicle: listening on ", line):
            print(f"error: vehicle did not start: {line!r}", file=sys.stderr)
            return 1
        client.setup()
        client.periods(300)  # warm-up
        runs = [client.periods(args.periods) for _ in range(args.repeats)]
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
    med = statistics.median(runs)
    verdict = "ok" if med >= FLOOR_PER_S else "BELOW"
    print(
        f"vehicle lockstep: median {med:,.0f} control periods/s over UDP "
        f"({args.repeats} x {args.periods}, floor {FLOOR_PER_S:,.0f}/s: {verdict}), "
        f"= {med * 0.004:.1f}x real time at 250 Hz"
    )
    print(
        json.dumps(
            {
                "benchmark": "vehicle_lockstep",
                "unit": "control_periods_per_s",
                "median": round(med, 1),
                "runs": [round(r, 1) for r in runs],
                "floor": FLOOR_PER_S,
                "ratio_to_floor": round(med / FLOOR_PER_S, 3),
                "realtime_factor_250hz": round(med * 0.004, 2),
                "physics_rate_hz": args.physics_rate or 1000.0,
                "periods_per_repeat": args.periods,
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
