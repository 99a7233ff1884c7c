"""``ucfas-mav fly`` end to end: real subprocesses, real UDP, real log files.

The bundled vehicle runs as ``python -m sim_vehicle`` (started by ``fly`` itself or by
the test); the bridge is run the way a user runs it, as ``python -m ucfas_mav fly``.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

import pytest
from conftest import PYTHON, REPO, free_udp_port
from support.flight_log import wait_for_handshake_record
from support.vehicle_process import start_vehicle

from ucfas_mav.core.types import FlightPhase
from ucfas_mav.log.reader import open_log

ENV = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}


def _fly(*args: str, cwd: Path, timeout: float = 120.0) -> tuple[int, dict | None, str]:
    proc = subprocess.run(
        [PYTHON, "-m", "ucfas_mav", "fly", "--json", *args],
        cwd=cwd,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    out = proc.stdout.strip()
    return proc.returncode, (json.loads(out) if out else None), proc.stderr


def _check_log(path: str, steps: int) -> None:
    log = open_log(path)
    try:
        assert log.finished, log.damage
        assert log.run is not None and log.run.controller_config
        recorded = list(log.iter_steps())
        assert len(recorded) == steps
        phases = {r.phase for r in recorded}
        assert {FlightPhase.PREFLIGHT, FlightPhase.TAKEOFF, FlightPhase.TRACK, FlightPhase.LAND} <= phases
        topics = set(log.topics)
        for name in ("HEARTBEAT", "COMMAND_ACK", "PARAM_VALUE", "ATTITUDE", "LOCAL_POSITION_NED"):
            assert f"/mavlink/rx/{name}" in topics
        for name in ("HEARTBEAT", "COMMAND_LONG", "PARAM_REQUEST_READ", "SET_ACTUATOR_CONTROL_TARGET"):
            assert f"/mavlink/tx/{name}" in topics
        assert "/mavlink/raw" in topics and "/ucfas/step" in topics
    finally:
        log.close()


def test_spiral_thrust_torque_lockstep_below_1e4(tmp_path: Path) -> None:
    code, res, err = _fly("--duration", "6", "--settle", "2", "--logs", "logs", cwd=tmp_path)
    assert code == 0, err
    assert res is not None and res["ok"]
    assert res["position_rms_m"] < 1e-4, res
    assert res["position_max_m"] < 1e-4, res
    assert res["yaw_rms_rad"] < 1e-3
    assert res["missed_periods"] == 0 and res["fallback_steps"] == 0
    assert res["counters"]["setpoints_nonfinite"] == 0
    assert Path(res["log"]).parent == Path("logs") and (tmp_path / res["log"]).exists()
    _check_log(str(tmp_path / res["log"]), res["steps"])


def test_spiral_rates_thrust_below_2e2(tmp_path: Path) -> None:
    code, res, err = _fly(
        "--duration", "6", "--settle", "2", "--output-mode", "rates-thrust", "--no-record", cwd=tmp_path
    )
    assert code == 0, err
    assert res is not None and res["log"] is None
    assert res["position_rms_m"] < 2e-2, res
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize(
    ("args", "text"),
    [
        (("--rate", "0"), "--rate must be"),
        (("--duration", "-1"), "--duration must be"),
        (("--config", "nope.toml"), "no such parameter file"),
        (("--autopilot", "px4"), "--autopilot goes with --connect"),
        (("--trajectory", "minsnap"), "needs waypoints_ned_m"),
        (("--signing-key", "missing.key"), "cannot read signing key"),
    ],
)
def test_bad_arguments_are_one_line_errors(
    capsys: pytest.CaptureFixture[str], args: tuple[str, ...], text: str
) -> None:
    from ucfas_mav.cli import main

    code = main(["fly", "--json", *args])
    out, err = capsys.readouterr()
    assert code == 2, err
    assert out == ""
    assert err.strip().startswith("error: ") and text in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(p) for p in text.split()]


def _fly_and_signal(
    tmp_path: Path, sig: signal.Signals, after_s: float, *, vehicle: bool = False
) -> tuple[subprocess.Popen, str, str, list[int]]:
    """Start a 30 s `fly` (recording to tmp_path/logs), wait until its log has a takeoff step plus
    ``after_s``, send ``sig`` to it (or, with ``vehicle``, to the vehicle it started), and
    return (process, stdout, stderr, vehicle pids)."""
    proc = subprocess.Popen(
        [PYTHON, "-m", "ucfas_mav", "fly", "--json", "--duration", "30", "--logs", "logs"],
        cwd=tmp_path,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_for_handshake_record(tmp_path / "logs", 60, phase="takeoff")  # in flight
        time.sleep(after_s)
        kids = _children(proc.pid)
        assert kids, "fly did not start the vehicle"
        os.kill(kids[0] if vehicle else proc.pid, sig)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc, out, err, kids


def test_vehicle_killed_mid_flight(tmp_path: Path) -> None:
    """SIGKILL the bundled vehicle fly started: non-zero exit, clear message, finished log."""
    proc, out, err, _ = _fly_and_signal(tmp_path, signal.SIGKILL, 1.5, vehicle=True)
    assert proc.returncode == 3, err
    assert "error: the bundled vehicle was killed by signal 9 mid-flight" in err
    assert "Traceback" not in err
    res = json.loads(out)
    assert res["log_finished"] is True and res["steps"] > 0
    log = open_log(tmp_path / res["log"])
    try:
        assert log.finished
        assert sum(1 for _ in log.iter_steps()) == res["steps"]
    finally:
        log.close()


class _LossyRelay:
    """UDP relay bridge <-> vehicle that can drop the bridge's packets (``drop_until``) or the
    vehicle's (``drop_vehicle_until``) for a while."""

    def __init__(self, client_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.client = ("127.0.0.1", client_port)
        self.vehicle: tuple[str, int] | None = None
        self.drop_until = 0.0
        self.drop_vehicle_until = 0.0
        self.dropped = 0
        self.dropped_vehicle = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            if addr == self.client:
                if time.monotonic() < self.drop_until:
                    self.dropped += 1
                elif self.vehicle is not None:
                    self.sock.sendto(data, self.vehicle)
            else:
                self.vehicle = addr
                if time.monotonic() < self.drop_vehicle_until:
                    self.dropped_vehicle += 1
                else:
                    self.sock.sendto(data, self.client)

    def close(self) -> None:
        self._stop.set()
        self._t.join(2)
        self.sock.close()


@pytest.mark.slow
def test_setpoint_loss_failsafe_and_recovery(tmp_path: Path) -> None:
    """Real time. (1) The bridge's setpoints are lost for 2 s mid-flight: the vehicle falls back
    to AUTO.LOITER; the bridge re-engages OFFBOARD and rejoins the plan. (2) Then the vehicle's
    state is lost for 0.4 s: hold-level fallback setpoints, then back on the plan. The flight
    completes (exit 0)."""
    client_port = free_udp_port()
    relay = _LossyRelay(client_port)
    vehicle = start_vehicle(relay.port)
    try:
        fly = subprocess.Popen(
            [
                PYTHON,
                "-m",
                "ucfas_mav",
                "fly",
                "--json",
                "--connect",
                f"udpin:127.0.0.1:{client_port}",
                "--trajectory",
                "hover",
                "--duration",
                "10",
                "--logs",
                "logs",
            ],
            cwd=tmp_path,
            env=ENV,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            wait_for_handshake_record(tmp_path / "logs", 30)
            time.sleep(5.0)  # hovering
            relay.drop_until = time.monotonic() + 2.0
            time.sleep(6.5)  # failsafe, re-engaged, rejoined
            relay.drop_vehicle_until = time.monotonic() + 0.4
            out, err = fly.communicate(timeout=90)
        finally:
            if fly.poll() is None:
                fly.kill()
                fly.wait()
    finally:
        vehicle.stop()
        relay.close()
    assert relay.dropped > 100 and relay.dropped_vehicle > 20
    assert fly.returncode == 0, err
    res = json.loads(out)
    assert res["reengagements"] == 1, (res, err)
    assert "re-engaging OFFBOARD" in err
    assert res["fallback_steps"] > 0 and "hold-level fallback" in err and "vehicle state back" in err
    assert res["position_rms_m"] < 1e-2
    # The rejoining transitions are logged as their own phase, so the log's analysis counts
    # the same tracking samples, and gives the same error, as the bridge itself.
    from ucfas_mav.analysis.run import analyze

    logged = analyze(tmp_path / res["log"], settle_s=10.0).to_dict()
    assert "recover" in {p["phase"] for p in logged["phases"]}, logged["phases"]
    assert logged["track_samples"] == res["track_samples"]
    assert logged["position_rms_m"] == pytest.approx(res["position_rms_m"], rel=1e-9)


@pytest.mark.slow
def test_full_paper_spiral_default_command(tmp_path: Path) -> None:
    """`ucfas-mav fly` with no arguments (plus --json): 100 s spiral at 250 Hz, < 1e-4 m."""
    code, res, err = _fly(cwd=tmp_path, timeout=300)
    assert code == 0, err
    assert res is not None
    assert res["position_rms_m"] < 1e-4 and res["position_max_m"] < 1e-4, res
    assert res["track_samples"] >= 90 * 250 - 1
    assert res["missed_periods"] == 0
    assert Path(res["log"]).name.endswith("_sim.mcap")
    _check_log(str(tmp_path / res["log"]), res["steps"])


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_ctrl_c_lands_the_bundled_vehicle(tmp_path: Path, sig: signal.Signals) -> None:
    """Ctrl-C (SIGINT) or SIGTERM mid-flight: LAND commanded, waited for, log finished, exit 130."""
    # 0.5 s: taking off (lockstep runs several times faster than real time)
    proc, out, err, _ = _fly_and_signal(tmp_path, sig, 0.5)
    assert proc.returncode == 130, err
    assert "interrupted: LAND commanded and landed" in err and "Traceback" not in err
    assert err.count("interrupted: LAND commanded and landed") == 1, err  # one message per event
    res = json.loads(out)
    assert res["log_finished"] is True
    assert not _children(proc.pid)


def test_signed_flight(tmp_path: Path) -> None:
    """--signing-key: every frame the bridge sends is signed and the vehicle accepts them."""
    key = tmp_path / "key.bin"
    key.write_bytes(bytes(range(32)))
    code, res, err = _fly(
        "--trajectory",
        "hover",
        "--duration",
        "1",
        "--settle",
        "0.5",
        "--signing-key",
        str(key),
        "--logs",
        "logs",
        cwd=tmp_path,
    )
    assert code == 0, err
    log = open_log(tmp_path / res["log"])
    try:
        tx = [f.raw for f in log.iter_frames() if f.direction.value == "tx"]
    finally:
        log.close()
    assert tx and all(raw[0] == 0xFD and raw[2] & 0x01 for raw in tx)  # MAVLink 2, SIGNED flag


@pytest.mark.slow
def test_wrong_signing_key_is_never_heard(tmp_path: Path) -> None:
    key = tmp_path / "key.bin"
    key.write_bytes(bytes(range(32)))
    other = tmp_path / "other.key"
    other.write_text(bytes(range(1, 33)).hex())
    port = free_udp_port()
    vehicle = start_vehicle(port, "--lockstep", "--signing-key", str(other))
    try:
        code, _, err = _fly(
            "--connect",
            f"udpin:127.0.0.1:{port}",
            "--signing-key",
            str(key),
            "--heartbeat-timeout",
            "2",
            "--logs",
            str(tmp_path / "logs"),
            cwd=tmp_path,
        )
    finally:
        vehicle.stop()
    assert code == 1
    assert "failed the signature check" in err and "Traceback" not in err
    # the run leaves a log that shows why: the vehicle's frames, rejected by the signature check
    from ucfas_mav.log.reader import open_log

    (log_path,) = (tmp_path / "logs").glob("*.mcap")
    with open_log(log_path) as log:
        rejected = [m.json() for m in log.iter_messages("/mavlink/rejected")]
        rx = [f for f in log.iter_frames() if f.direction.value == "rx"]
    assert rejected and not rx
    assert all("signature" in r["reason"].lower() and r["sysid"] == 1 for r in rejected)


@pytest.mark.slow
def test_ardupilot_profile_over_tcp_guided_rates_thrust(tmp_path: Path) -> None:
    """The bundled vehicle impersonating ArduCopter on TCP (the SITL convention, tcp:...:5760):
    GUIDED via DO_SET_MODE, rates-thrust."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cmd = [
        PYTHON,
        "-m",
        "sim_vehicle",
        "--connection",
        f"tcpin:127.0.0.1:{port}",
        "--lockstep",
        "--quiet",
        "--autopilot",
        "ardupilot",
        "--param",
        "GUID_OPTIONS=8",  # SET_ATTITUDE_TARGET thrust is thrust (ArduCopter's default: climb rate)
    ]
    vehicle = subprocess.Popen(cmd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        code, res, err = _fly(
            "--connect",
            f"tcp:127.0.0.1:{port}",
            "--autopilot",
            "ardupilot",
            "--output-mode",
            "rates-thrust",
            "--trajectory",
            "hover",
            "--duration",
            "2",
            "--settle",
            "1",
            "--no-record",
            cwd=tmp_path,
        )
    finally:
        vehicle.terminate()
        vehicle.wait(10)
    assert code == 0, err
    assert res is not None and res["position_rms_m"] < 2e-2
    assert "GUIDED accepted" not in err  # progress lines are off with --json; errors only
    assert res["counters"]["rx_bad"] == 0


@pytest.mark.slow
def test_bridge_killed_takes_the_vehicle_with_it(tmp_path: Path) -> None:
    """SIGKILL of the bridge: the vehicle subprocess does not outlive it (parent-death signal)."""
    proc, _, err, kids = _fly_and_signal(tmp_path, signal.SIGKILL, 1.0)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and Path(f"/proc/{kids[0]}").exists():
        time.sleep(0.05)
    stat = Path(f"/proc/{kids[0]}/stat")
    assert not stat.exists() or stat.read_text().split()[2] == "Z"
    assert proc.returncode == -signal.SIGKILL, err


# Frames whose timing or content follows the wall clock by design: the vehicle's 1 Hz
# HEARTBEAT (its lockstep pacing is wall time), and TIMESYNC (ts1 is the host clock).
_WALL_CLOCK_TOPICS = {f"/mavlink/{d}/{n}" for d in ("rx", "tx") for n in ("HEARTBEAT", "TIMESYNC")}


_STATE_GROUP = ("/mavlink/rx/ATTITUDE", "/mavlink/rx/LOCAL_POSITION_NED")
_REQUEST_MESSAGE = 512


def _flight_streams(logs: Path) -> dict[str, list]:
    """Every MAVLink message both ways and every control step of the one log in ``logs``,
    without host times (frame sequence numbers and step timing), and without the bridge's
    re-polls: a state it waited for longer than ``repoll_s`` of wall time is asked for again
    (REQUEST_MESSAGE(ATTITUDE), its ACK, the same state group once more), which changes
    nothing in the flight but depends on the machine's load."""
    (path,) = logs.glob("*.mcap")
    out: dict[str, list] = {}
    with open_log(path) as log:
        topics = [t for t in log.topics if t.split("/")[1:3] in (["mavlink", "rx"], ["mavlink", "tx"])]
        for m in log.iter_messages([*topics, "/ucfas/step"]):
            if m.topic in _WALL_CLOCK_TOPICS:
                continue
            d = m.json()
            d.pop("_seq", None)
            d.pop("timing", None)
            if d.get("command") == _REQUEST_MESSAGE and m.topic.endswith("COMMAND_ACK"):
                continue
            if m.topic.endswith("COMMAND_LONG") and d["command"] == _REQUEST_MESSAGE and d["param1"] == 30:
                continue  # MAVLINK_MSG_ID_ATTITUDE
            seq = out.setdefault(m.topic, [])
            if m.topic in _STATE_GROUP and seq and seq[-1] == d:
                continue  # the state group again
            seq.append(d)
    return out


def _vehicle_time_us(fields: dict) -> int | None:
    if "time_usec" in fields:
        return int(fields["time_usec"])
    return int(fields["time_boot_ms"]) * 1000 if "time_boot_ms" in fields else None


def _assert_same_flight(a: dict[str, list], b: dict[str, list]) -> None:
    """Everything the bridge did (control steps, every frame it sent) is identical, and so
    is everything it received up to its last setpoint. What the vehicle sends after that
    (its answer to the last setpoint) may or may not reach the log before it closes: timed
    frames are compared up to the last setpoint's vehicle time, untimed ones as prefixes."""
    assert sorted(a) == sorted(b)
    setpoints = a["/mavlink/tx/SET_ACTUATOR_CONTROL_TARGET"]
    assert len(a["/ucfas/step"]) > 1000 and len(setpoints) > 1000
    end_us = setpoints[-1]["time_usec"]
    for topic in a:
        x, y = a[topic], b[topic]
        if topic.startswith("/mavlink/rx/"):
            if _vehicle_time_us(x[0]) is not None:
                x = [f for f in x if _vehicle_time_us(f) <= end_us]  # type: ignore[operator]
                y = [f for f in y if _vehicle_time_us(f) <= end_us]  # type: ignore[operator]
            else:
                x, y = (x, y[: len(x)]) if len(x) <= len(y) else (x[: len(y)], y)
        first = next((i for i, (p, q) in enumerate(zip(x, y, strict=False)) if p != q), None)
        assert first is None and len(x) == len(y), (topic, len(x), len(y), first)


@pytest.mark.slow
def test_lockstep_flights_are_bit_identical(tmp_path: Path) -> None:
    """Two lockstep flights of the default profile: the same metrics to the last bit, and the
    same logged flight, message for message both ways, whatever the machine's load did to
    the processes' timing and to how frames shared datagrams and reads."""
    runs = [
        _fly("--trajectory", "circle", "--duration", "2", "--settle", "1", "--logs", f"logs{k}", cwd=tmp_path)
        for k in range(2)
    ]
    for code, _, err in runs:
        assert code == 0, err
    a, b = (r[1] for r in runs)
    assert a is not None and b is not None
    for key in ("position_rms_m", "position_max_m", "yaw_rms_rad", "track_samples", "steps"):
        assert a[key] == b[key], key
    _assert_same_flight(*(_flight_streams(tmp_path / f"logs{k}") for k in range(2)))


def test_vehicle_that_fails_to_start_is_reported_at_once(capsys: pytest.CaptureFixture[str]) -> None:
    from ucfas_mav.cli import main

    t0 = time.monotonic()
    code = main(["fly", "--profile", "no-such-profile", "--no-record"])
    _, err = capsys.readouterr()
    assert code == 1
    assert "error: the bundled vehicle exited with code" in err and "no-such-profile" in err
    assert time.monotonic() - t0 < 8  # not the 10 s heartbeat timeout
