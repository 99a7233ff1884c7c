"""The recorder opens at once and adds ``run`` metadata as the run learns it: the reader merges
the records in file order; a killed recording keeps every record written before the kill; a
log with one record (the committed one in tests/data) reads as before."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from pymavlink import mavutil

from ucfas_mav.log.format import INCOMPLETE_OUTCOME, Direction, RunMetadata
from ucfas_mav.log.reader import open_log
from ucfas_mav.log.recorder import Recorder, new_log_recorder
from ucfas_mav.log.tools import recover_log, validate_log

DATA = Path(__file__).resolve().parent / "data"
REPO = Path(__file__).resolve().parent.parent


def _heartbeat() -> bytes:
    mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return bytes(mavutil.mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav))


def _run_records(path: Path) -> list[dict[str, str]]:
    with open(path, "rb") as f:
        return [dict(m.metadata) for m in make_reader(f).iter_metadata() if m.name == "run"]


@pytest.mark.parametrize("writer", ["process", "thread"])
def test_records_added_after_opening_merge_in_file_order(tmp_path: Path, writer: str) -> None:
    path = tmp_path / "run.mcap"
    opening = RunMetadata(vehicle="unknown", connection="udpin:127.0.0.1:1", rate_hz=250.0,
                          extra={"controller": "ucfas"})
    rec = Recorder(path, opening, writer=writer, log_time="host")
    raw = _heartbeat()
    t0 = time.time_ns()
    rec.frame(Direction.RX, raw, t0)
    handshake = dataclasses.replace(
        opening, vehicle="px4", autopilot="px4", output_mode="rates-thrust",
        vehicle_identity={"system_id": 1, "flavor": "px4", "flight_sw_version": 17826559},
        config_toml="[vehicle]\nmass_kg = 1.5\n", extra={**opening.extra, "period_us": "4000"},
    )
    rec.update_metadata(handshake)
    rec.update_metadata(handshake)  # nothing new: no record
    rec.frame(Direction.RX, raw, t0 + 1000)
    outcome = dataclasses.replace(
        handshake, exit_code=3, outcome="flight supervision: tilt 70 deg", abort_reason="tilt 70 deg",
        counters={"rx_frames": 2, "steps": 0},
    )
    rec.update_metadata(outcome)
    summary = rec.close()
    assert summary.finished and summary.malformed_items == 0

    records = _run_records(path)
    assert len(records) == 3
    assert "exit_code" not in records[0] and records[0]["vehicle"] == "unknown"
    # each further record carries what changed only
    assert set(records[1]) == {"vehicle", "autopilot", "output_mode", "vehicle_identity",
                               "config_toml_attached", "extra"}
    assert set(records[2]) == {"exit_code", "ok", "outcome", "abort_reason", "counters"}
    with open_log(path) as log:
        run = log.run
        assert log.finished and run is not None
        assert (run.vehicle, run.connection, run.output_mode) == ("px4", "udpin:127.0.0.1:1", "rates-thrust")
        assert run.extra == {"controller": "ucfas", "period_us": "4000"}
        assert run.vehicle_identity == {"system_id": 1, "flavor": "px4", "flight_sw_version": 17826559}
        assert (run.exit_code, run.ok, run.abort_reason) == (3, False, "tilt 70 deg")
        assert run.counters == {"rx_frames": 2, "steps": 0}
        assert run.config_toml == "[vehicle]\nmass_kg = 1.5\n"  # attached once known
        assert run.to_record() == outcome.to_record()
        assert sum(1 for _ in log.iter_frames()) == 2
    assert validate_log(path).ok


def test_a_log_with_one_run_record_reads_as_before() -> None:
    old = DATA / "fly_lockstep_hover_host_log_time.mcap"
    assert len(_run_records(old)) == 1
    with open_log(old) as log:
        run = log.run
        assert run is not None and run.output_mode and run.vehicle == "sim"
        # the keys it never had read as "unknown", not as anything else
        assert run.exit_code is None and run.ok is None and run.outcome == "" and run.counters is None
        assert run.vehicle_identity is None
        assert "exit_code" not in run.extra and "ok" not in run.extra


def test_auto_log_time_switches_to_the_vehicle_clock_when_the_run_turns_out_lockstep(tmp_path: Path) -> None:
    """``fly --connect`` to a lockstep vehicle learns it from the vehicle's parameters."""
    path = tmp_path / "clock.mcap"
    rec = Recorder(path, RunMetadata(rate_hz=250.0), writer="thread")
    assert rec.log_time_clock == "host"
    rec.update_metadata(dataclasses.replace(rec.metadata, extra={"lockstep": "True"}))
    assert rec.log_time_clock == "vehicle"
    rec.close()
    with open_log(path) as log:
        assert log.metadata["clock"]["log_time"] == "vehicle"
        assert log.run is not None and log.run.extra["lockstep"] == "True"


def test_rename_for_vehicle_keeps_the_stamp_and_the_recording(tmp_path: Path) -> None:
    rec = new_log_recorder(tmp_path, "unknown", RunMetadata(), writer="process", log_time="host")
    first = rec.path
    stamp = first.name.split("_")[0]
    rec.frame(Direction.RX, _heartbeat(), time.time_ns())
    taken = tmp_path / f"{stamp}_px4.mcap"
    taken.write_bytes(b"someone else's")
    assert rec.rename_for_vehicle("px4") == tmp_path / f"{stamp}_px4-2.mcap"
    assert rec.rename_for_vehicle("px4") == rec.path  # already so named
    rec.frame(Direction.RX, _heartbeat(), time.time_ns())
    rec.close()
    assert not first.exists() and taken.read_bytes() == b"someone else's"
    with open_log(rec.path) as log:
        assert log.finished and sum(1 for _ in log.iter_frames()) == 2


_KILLED = """
import dataclasses, os, signal, sys, time
from pymavlink import mavutil
from ucfas_mav.log.format import Direction, RunMetadata
from ucfas_mav.log.recorder import Recorder
mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
raw = bytes(mavutil.mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav))
rec = Recorder(sys.argv[1], RunMetadata(vehicle="sim"), writer=sys.argv[2], log_time="host",
               flush_interval_s=0.05, feed_interval_s=0.02, writer_batch_s=0.02)
for i in range(100):
    rec.frame(Direction.RX, raw, time.time_ns())
rec.update_metadata(dataclasses.replace(rec.metadata, output_mode="thrust-torque", autopilot="bundled"))
for i in range(100):
    rec.frame(Direction.RX, raw, time.time_ns())
time.sleep(0.6)
os.killpg(0, signal.SIGKILL) if sys.argv[3] == "group" else os.kill(os.getpid(), signal.SIGKILL)
"""


@pytest.mark.parametrize(("writer", "kill"), [("process", "self"), ("process", "group"), ("thread", "self")])
def test_a_killed_recording_keeps_the_records_written_before(tmp_path: Path, writer: str, kill: str) -> None:
    path = tmp_path / "killed.mcap"
    proc = subprocess.run(
        [sys.executable, "-c", _KILLED, str(path), writer, kill], cwd=REPO, timeout=60,
        start_new_session=True, env={**os.environ, "PYTHONPATH": str(REPO)}, capture_output=True,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    time.sleep(0.3)  # a writer process left alone finishes the file
    target = path
    with open_log(path) as log:
        finished = log.finished
    if not finished:
        target = tmp_path / "recovered.mcap"
        recover_log(path, target)
    with open_log(target) as log:
        assert log.run is not None
        run = log.run
        assert (run.vehicle, run.output_mode, run.autopilot) == ("sim", "thrust-torque", "bundled")
        assert log.run.exit_code is None  # the run never said how it ended
        assert sum(1 for _ in log.iter_frames()) >= 100


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "ucfas_mav", *args], cwd=REPO, timeout=120, text=True,
                          capture_output=True, env={**os.environ, "PYTHONPATH": str(REPO)})


@pytest.mark.parametrize("kill", ["self", "group"])
def test_a_fly_killed_in_the_handshake_leaves_a_log_that_says_incomplete(tmp_path: Path, kill: str) -> None:
    """``fly --connect`` to a port where no vehicle answers, SIGKILLed while it waits for the
    heartbeat (alone: its writer process finishes the file; with its process group: the file
    recovered): ``log info`` and ``analyze`` say the run is incomplete, never a success."""
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    logs = tmp_path / "logs"
    proc = subprocess.Popen(
        [sys.executable, "-m", "ucfas_mav", "fly", "--heartbeat-timeout", "120", "--logs", str(logs),
         "--connect", f"udpout:127.0.0.1:{silent.getsockname()[1]}"],
        cwd=tmp_path, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    try:
        silent.settimeout(60)
        silent.recv(65535)  # the bridge's first heartbeat: it is waiting for the vehicle's
        time.sleep(1.5)  # its log flushed past the opening records
        assert proc.poll() is None, proc.communicate()
        os.killpg(proc.pid, signal.SIGKILL) if kill == "group" else proc.send_signal(signal.SIGKILL)
        assert proc.wait(30) == -signal.SIGKILL
    finally:
        silent.close()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
    time.sleep(0.3)  # a writer process left alone finishes the file
    (path,) = logs.glob("*.mcap")
    with open_log(path) as log:
        finished = log.finished
    if not finished:
        target = tmp_path / "recovered.mcap"
        recover_log(path, target)
        path = target
    with open_log(path) as log:
        assert log.run is not None and log.run.connection.startswith("udpout:")
        assert log.run.exit_code is None and log.run.ok is None
        assert log.run.outcome == INCOMPLETE_OUTCOME
    info = _cli("log", "info", str(path))
    assert info.returncode == 0, info.stderr
    assert f"outcome:   {INCOMPLETE_OUTCOME}" in info.stdout
    run = json.loads(_cli("log", "info", "--json", str(path)).stdout)["metadata"]["run"]
    assert run["outcome"] == INCOMPLETE_OUTCOME and "ok" not in run and "exit_code" not in run
    analyzed = _cli("analyze", "--no-plots", "--out", str(tmp_path / "report"), str(path))
    assert analyzed.returncode == 0, analyzed.stderr
    rows = [line.split() for line in analyzed.stdout.splitlines()]
    assert ["outcome", *INCOMPLETE_OUTCOME.split()] in rows
    analyzed = _cli("analyze", "--json", "--no-plots", "--out", str(tmp_path / "r2"), str(path))
    metrics = json.loads(analyzed.stdout)
    assert metrics["metadata"]["outcome"] == INCOMPLETE_OUTCOME


def test_a_recording_closed_without_a_run_outcome_clears_the_placeholder(tmp_path: Path) -> None:
    path = tmp_path / "sim.mcap"
    rec = Recorder(path, RunMetadata(vehicle="sim", side="vehicle"), writer="thread")
    rec.frame(Direction.TX, _heartbeat(), time.time_ns())
    rec.close()
    records = _run_records(path)
    assert records[0]["outcome"] == INCOMPLETE_OUTCOME and records[-1] == {"outcome": ""}
    with open_log(path) as log:
        assert log.run is not None and log.run.outcome == "" and log.run.exit_code is None
