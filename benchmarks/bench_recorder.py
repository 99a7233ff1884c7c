"""Recorder cost: caller-thread cost of ``Recorder.frame()`` / ``Recorder.step()``, writer
throughput, and the overhead recording puts on a CPU-bound control loop.

* ``frame_call_ns``, ``step_call_ns``: median cost of one call on the caller's thread
  while the writer runs (medians of batches of 1000 calls); with the process writer this
  includes packing the binary record the writer process receives.
* ``writer_messages_per_s``: MCAP messages (raw + decoded frames, steps, Foxglove) the
  writer thread writes per second when fed as fast as possible, and
  ``writer_steps_per_s``: control steps per second it sustains (3 frames + 1 step each,
  as the bridge records them; the 1 kHz loop needs 1000).
* ``loop_cpu_overhead``: a bridge-like loop (telemetry decode, UC-FAS compute, setpoint
  pack) paced at ``--rate`` Hz with and without recording: the extra CPU time of the
  loop's own process per step (packing, the feeder thread), relative to that minimal
  loop's CPU per step (about 125 us). A real lockstep step (bridge and vehicle, about
  370 us) pays the same few tens of microseconds, so this is not the floor's figure.
* ``loop_steps_per_s_recording_off/on``: the same loop flat out (wall clock, both
  processes competing for the cores; informative on a busy machine).
* ``lockstep_*``: the real thing, the recording-overhead floor: ``ucfas-mav fly`` on the bundled
  lockstep vehicle (``--e2e-duration`` s of hover), ``--no-record`` against recording,
  alternating, steps per second of the control loop (``steps_per_s`` of ``fly --json``);
  ``lockstep_overhead`` = 1 - on / off (floor 15 %). ``--e2e-runs 0`` skips it.

Prints one JSON object and a human line.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.types import FlightPhase, StepRecord, VehicleState
from ucfas_mav.log.format import Direction, RunMetadata
from ucfas_mav.log.recorder import Recorder
from ucfas_mav.reference.trajectories import PaperSpiral

mavlink = mavutil.mavlink
REPO = Path(__file__).resolve().parent.parent
FLOOR_OVERHEAD = 0.15
WRITER = "auto"


class Workload:
    """Pre-built frames and steps of a 250 Hz UC-FAS flight."""

    def __init__(self, n: int) -> None:
        self.controller = UCFASController(VehicleParams.paper())
        self.spiral = PaperSpiral()
        self.vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.bridge = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
        self.parser = mavlink.MAVLink(None)
        self.frames: list[tuple[Direction, bytes]] = []
        self.steps: list[StepRecord] = []
        for k in range(n):
            t = k * 0.004
            ref = self.spiral.sample(t)
            state = self.state(ref, k)
            out = self.controller.compute(state, ref)
            att, pos, sp = self.pack(state, out, k)
            self.frames += [(Direction.RX, att), (Direction.RX, pos), (Direction.TX, sp)]
            self.steps.append(StepRecord(k, FlightPhase.TRACK, state, ref, out, 0, 0, 3e-5, 1e-4))

    @staticmethod
    def state(ref: object, k: int) -> VehicleState:
        p = ref.position_ned_m  # type: ignore[attr-defined]
        v = ref.velocity_ned_mps  # type: ignore[attr-defined]
        return VehicleState(
            k * 0.004, (p[0] + 0.01, p[1], p[2]), v, (0.01, -0.02, ref.yaw_rad), (0.0, 0.0, 0.0)
        )  # type: ignore[attr-defined]

    def pack(self, state: VehicleState, out: object, k: int) -> tuple[bytes, bytes, bytes]:
        ms = k * 4
        att = bytes(
            mavlink.MAVLink_attitude_message(ms, *state.euler_rad, *state.rates_frd_radps).pack(self.vehicle)
        )
        pos = bytes(
            mavlink.MAVLink_local_position_ned_message(
                ms, *state.position_ned_m, *state.velocity_ned_mps
            ).pack(self.vehicle)
        )
        cmd = out.command  # type: ignore[attr-defined]
        controls = [q / 0.5 for q in cmd.torque_frd_nm] + [cmd.thrust_n / 30.0, 0.0, 0.0, 0.0, 0.0]
        sp = bytes(
            mavlink.MAVLink_set_actuator_control_target_message(ms * 1000, 0, 1, 1, controls).pack(
                self.bridge
            )
        )
        return att, pos, sp


def caller_cost(work: Workload, tmp: Path, batches: int) -> tuple[float, float]:
    rec = Recorder(tmp / "caller.mcap", RunMetadata(vehicle="bench"), writer=WRITER)
    frame_ns, step_ns = [], []
    frames, steps = work.frames, work.steps
    t_ns = time.time_ns()
    try:
        for b in range(batches):
            chunk = frames[(b * 1000) % (len(frames) - 1000) :][:1000]
            t0 = time.perf_counter_ns()
            for d, raw in chunk:
                rec.frame(d, raw, t_ns)
            frame_ns.append((time.perf_counter_ns() - t0) / len(chunk))
            chunk_s = steps[(b * 1000) % (len(steps) - 1000) :][:1000]
            t0 = time.perf_counter_ns()
            for s in chunk_s:
                rec.step(s)
            step_ns.append((time.perf_counter_ns() - t0) / len(chunk_s))
            time.sleep(0.01)  # let the writer drain, as a real loop would
    finally:
        rec.close()
    return statistics.median(frame_ns), statistics.median(step_ns)


def writer_throughput(work: Workload, tmp: Path, run: int) -> tuple[float, float, int]:
    rec = Recorder(
        tmp / f"writer{run}.mcap", RunMetadata(vehicle="bench"), max_queue=10_000_000, writer=WRITER
    )
    t_ns = time.time_ns()
    t0 = time.perf_counter()
    for k, step in enumerate(work.steps):
        base = 3 * k
        for d, raw in work.frames[base : base + 3]:
            rec.frame(d, raw, t_ns + k * 4_000_000)
        rec.step(
            StepRecord(
                step.step,
                step.phase,
                step.state,
                step.reference,
                step.output,
                t_ns + k * 4_000_000,
                t_ns + k * 4_000_000 + 100_000,
                3e-5,
                1e-4,
            )
        )
    summary = rec.close()
    elapsed = time.perf_counter() - t0
    assert summary.finished and summary.dropped == 0, summary
    return summary.total_messages / elapsed, len(work.steps) / elapsed, summary.total_messages


def loop_rate(
    work: Workload, tmp: Path, seconds: float, record: bool, run: int, rate_hz: float | None = None
) -> tuple[float, float]:
    """A bridge-like loop (decode 2 telemetry frames, compute, pack 1 setpoint), flat out or
    paced at ``rate_hz``: (steps per second, CPU seconds of this process per step)."""
    rec = (
        Recorder(tmp / f"loop{run}_{int(record)}_{rate_hz}.mcap", RunMetadata(vehicle="bench"), writer=WRITER)
        if record
        else None
    )
    ctrl = UCFASController(VehicleParams.paper())
    spiral = work.spiral
    parser = work.parser
    n = len(work.steps)
    k = 0
    t_start = time.perf_counter()
    t_end = t_start + seconds
    cpu0 = time.process_time()
    period = 1.0 / rate_hz if rate_hz else 0.0
    try:
        while time.perf_counter() < t_end:
            if period:
                delay = t_start + k * period - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
            i = k % n
            att_raw, pos_raw = work.frames[3 * i][1], work.frames[3 * i + 1][1]
            rx_ns = time.time_ns()
            parser.decode(bytearray(att_raw))
            parser.decode(bytearray(pos_raw))
            if rec is not None:
                rec.frame(Direction.RX, att_raw, rx_ns)
                rec.frame(Direction.RX, pos_raw, rx_ns)
            ref = spiral.sample(i * 0.004)
            state = work.steps[i].state
            out = ctrl.compute(state, ref)
            _a, _p, sp = work.pack(state, out, i)
            sent_ns = time.time_ns()
            # the bridge builds the record either way (for its own metrics)
            record = StepRecord(k, FlightPhase.TRACK, state, ref, out, rx_ns, sent_ns, 3e-5, 1e-4)
            if rec is not None:
                rec.frame(Direction.TX, sp, sent_ns)
                rec.step(record)
            k += 1
        cpu = time.process_time() - cpu0
    finally:
        if rec is not None:
            summary = rec.close()
            assert summary.finished, summary
    return k / seconds, cpu / max(k, 1)


def lockstep_steps_per_s(tmp: Path, duration_s: float, record: bool) -> tuple[float, bool]:
    """``steps_per_s`` of a real ``ucfas-mav fly`` (bundled lockstep vehicle, hover)."""
    args = [
        sys.executable,
        "-m",
        "ucfas_mav",
        "fly",
        "--trajectory",
        "hover",
        "--duration",
        str(duration_s),
        "--json",
        "--logs",
        str(tmp / "fly_logs"),
    ]
    if not record:
        args.append("--no-record")
    env = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}
    proc = subprocess.run(args, capture_output=True, text=True, timeout=600, cwd=REPO, env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"fly failed ({proc.returncode}): {proc.stderr.strip()[-300:]}")
    data = json.loads(proc.stdout)
    return float(data["steps_per_s"]), bool(data.get("log_finished")) if record else True


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000, help="control steps in the workload")
    ap.add_argument("--runs", type=int, default=3, help="runs of each measurement (median reported)")
    ap.add_argument("--loop-seconds", type=float, default=3.0, help="duration of each loop-rate run [s]")
    ap.add_argument("--rate", type=float, default=1000.0, help="paced loop rate [Hz]")
    ap.add_argument("--writer", choices=("auto", "process", "thread"), default="auto", help="recorder writer")
    ap.add_argument("--e2e-runs", type=int, default=5, help="real fly runs each way (0: skip)")
    ap.add_argument("--e2e-duration", type=float, default=10.0, help="hover duration of each fly run [s]")
    args = ap.parse_args(argv)
    global WRITER
    WRITER = args.writer

    work = Workload(max(2000, args.steps))
    with tempfile.TemporaryDirectory(prefix="bench_recorder_") as tmpdir:
        tmp = Path(tmpdir)
        frame_ns, step_ns = caller_cost(work, tmp, batches=40)
        writer = [writer_throughput(work, tmp, r) for r in range(max(1, args.runs))]
        msg_rate = statistics.median(w[0] for w in writer)
        step_rate = statistics.median(w[1] for w in writer)
        off, on, cpu_off, cpu_on = [], [], [], []
        for r in range(max(1, args.runs)):
            off.append(loop_rate(work, tmp, args.loop_seconds, False, r)[0])
            on.append(loop_rate(work, tmp, args.loop_seconds, True, r)[0])
            cpu_off.append(loop_rate(work, tmp, args.loop_seconds, False, r, args.rate)[1])
            cpu_on.append(loop_rate(work, tmp, args.loop_seconds, True, 100 + r, args.rate)[1])
        e2e_off, e2e_on, finished = [], [], True
        for _ in range(max(0, args.e2e_runs)):
            e2e_off.append(lockstep_steps_per_s(tmp, args.e2e_duration, False)[0])
            rate, ok = lockstep_steps_per_s(tmp, args.e2e_duration, True)
            e2e_on.append(rate)
            finished = finished and ok
    rate_off, rate_on = statistics.median(off), statistics.median(on)
    lock_off = statistics.median(e2e_off) if e2e_off else None
    lock_on = statistics.median(e2e_on) if e2e_on else None
    lock_overhead = 1.0 - lock_on / lock_off if lock_off and lock_on else None
    c_off, c_on = statistics.median(cpu_off), statistics.median(cpu_on)
    overhead = (c_on - c_off) / c_off
    out = {
        "benchmark": "recorder",
        "frame_call_ns": frame_ns,
        "step_call_ns": step_ns,
        "writer_messages_per_s": msg_rate,
        "writer_steps_per_s": step_rate,
        "writer_messages_per_run": writer[0][2],
        "writer_ratio_to_1khz": step_rate / 1000.0,
        "loop_rate_hz": args.rate,
        "loop_cpu_per_step_off_s": c_off,
        "loop_cpu_per_step_on_s": c_on,
        "loop_cpu_overhead": overhead,
        "loop_steps_per_s_recording_off": rate_off,
        "loop_steps_per_s_recording_on": rate_on,
        "flat_out_overhead": 1.0 - rate_on / rate_off,
        "lockstep_steps_per_s_recording_off": lock_off,
        "lockstep_steps_per_s_recording_on": lock_on,
        "lockstep_overhead": lock_overhead,
        "lockstep_logs_finished": finished,
        "floor_overhead": FLOOR_OVERHEAD,
        "meets_floor": None if lock_overhead is None else lock_overhead <= FLOOR_OVERHEAD,
        "runs": max(1, args.runs),
        "writer": args.writer,
    }
    print(json.dumps(out))
    print(
        f"recorder: frame() {frame_ns:.0f} ns, step() {step_ns:.0f} ns on the caller; writer "
        f"{msg_rate:,.0f} msg/s = {step_rate:,.0f} steps/s ({step_rate / 1000:.1f}x a 1 kHz loop); "
        f"{args.rate:.0f} Hz loop CPU {c_off * 1e6:.0f} -> {c_on * 1e6:.0f} us/step with recording "
        f"(+{100 * overhead:.1f} %); flat out {rate_off:,.0f} -> {rate_on:,.0f} steps/s"
        + (
            f"; lockstep fly {lock_off:,.0f} -> {lock_on:,.0f} steps/s: {100 * lock_overhead:.1f} % fewer "
            f"(floor {100 * FLOOR_OVERHEAD:.0f} %, medians of {len(e2e_off)} runs each way)"
            if lock_overhead is not None
            else " (the floor applies to the lockstep figure: --e2e-runs > 0)"
        )
    )
    return 1 if out["meets_floor"] is False else 0


if __name__ == "__main__":
    sys.exit(main())
