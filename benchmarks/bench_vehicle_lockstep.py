"""Lockstep control periods per second through UDP: the bundled vehicle and a minimal pymavlink client.

The vehicle runs as ``python -m sim_vehicle --lockstep`` (default profile, physics 1 kHz, control
period 4 ms = 4 physics steps, every default stream on, LOCAL_POSITION_NED every period as a bridge
asks); the client, in this process, packs one SET_ACTUATOR_CONTROL_TARGET with pymavlink, sends it,
and decodes with pymavlink (``MAVLink.decode``, CRC checked) the ATTITUDE and LOCAL_POSITION_NED
frames of the datagrams it gets back until the state group with the next time_boot_ms is in. One
control period = that round trip. Floor: 3,000 periods per second. The CPU time each side spends
per period is reported too (robust on a shared machine: the round trip also pays for scheduling).

    python benchmarks/bench_vehicle_lockstep.py [--periods 3000] [--repeats 5]

Prints a human line and one JSON object (median and every repeat).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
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
        """Every message of one datagram (pymavlink's stream parser)."""
        r, _, _ = select.select([self.sock], [], [], timeout_s)
        if not r:
            return []
        data, addr = self.sock.recvfrom(65535)
        self.peer = addr
        return self.mav.parse_buffer(data) or []

    def recv_state(self, timeout_s: float) -> list[mavlink2.MAVLink_message]:
        """The ATTITUDE and LOCAL_POSITION_NED frames of one datagram, decoded by pymavlink.

        The vehicle sends several whole frames per datagram; the client walks the frame
        headers and hands only the state-group frames to ``MAVLink.decode`` (CRC checked),
        skipping the others, as a minimal lockstep client would.
        """
        r, _, _ = select.select([self.sock], [], [], timeout_s)
        if not r:
            return []
        data = self.sock.recv(65535)
        out = []
        i, n = 0, len(data)
        decode = self.mav.decode
        while i + 12 <= n and data[i] == 0xFD:
            end = i + data[i + 1] + (25 if data[i + 2] & 1 else 12)
            mid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            if mid in (ATT, LPN):
                out.append(decode(bytearray(data[i:end])))
            i = end
        return out

    def wait_group(self, t_ms: int, timeout_s: float = 5.0) -> None:
        got_att = got_lpn = False
        deadline = time.monotonic() + timeout_s
        recv = self.recv_state if self.peer is not None else self.recv
        while not (got_att and got_lpn):
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no state group for t={t_ms} ms")
            for m in recv(left):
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


def _proc_cpu_s(pid: int) -> float | None:
    """User + system CPU time of a process [s] (Linux /proc; None elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _self_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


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
        runs, veh_cpu, cli_cpu = [], [], []
        for _ in range(args.repeats):
            v0, c0 = _proc_cpu_s(proc.pid), _self_cpu_s()
            runs.append(client.periods(args.periods))
            v1, c1 = _proc_cpu_s(proc.pid), _self_cpu_s()
            if v0 is not None and v1 is not None:
                veh_cpu.append((v1 - v0) / args.periods * 1e6)
            cli_cpu.append((c1 - c0) / args.periods * 1e6)
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
    med = statistics.median(runs)
    verdict = "ok" if med >= FLOOR_PER_S else "BELOW"
    veh_us = statistics.median(veh_cpu) if veh_cpu else float("nan")
    print(
        f"vehicle lockstep: median {med:,.0f} control periods/s over UDP "
        f"({args.repeats} x {args.periods}, floor {FLOOR_PER_S:,.0f}/s: {verdict}), "
        f"= {med * 0.004:.1f}x real time at 250 Hz; CPU per period: vehicle {veh_us:.0f} us, "
        f"client {statistics.median(cli_cpu):.0f} us"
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
                "vehicle_cpu_us_per_period": round(statistics.median(veh_cpu), 1) if veh_cpu else None,
                "client_cpu_us_per_period": round(statistics.median(cli_cpu), 1),
                "physics_rate_hz": args.physics_rate or 1000.0,
                "periods_per_repeat": args.periods,
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
