"""Crash safety: a recording subprocess at 1 kHz killed by SIGKILL, SIGTERM, SIGINT, or
exiting without close().

SIGKILL: ``log recover`` gives a valid file holding every step up to at most ~1 s (the
flush interval, plus scheduling slack on a loaded machine) before the kill. SIGTERM /
SIGINT (handlers installed): a finished file, the previous handlers chained. Normal exit
without close(): atexit finishes the file.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from ucfas_mav.logfile import open_log
from ucfas_mav.logtools import validate_log

REPO = Path(__file__).resolve().parent.parent

CHILD = textwrap.dedent(
    """
    import os, signal, sys, time
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil
    from ucfas_mav.recorder import Direction, Recorder, RunMetadata
    from ucfas_mav.types import Command, ControlOutput, FlightPhase, ReferenceSample, StepRecord, VehicleState

    path, mode = sys.argv[1], sys.argv[2]
    if mode == "chain":
        marker = sys.argv[3]
        def previous(signum, frame):
            with open(marker, "w") as f:
                f.write(f"chained {signum}")
            sys.exit(3)
        signal.signal(signal.SIGTERM, previous)
    handlers = mode in ("term", "int", "chain")
    rec = Recorder(path, RunMetadata(vehicle="crash"), install_signal_handlers=handlers)
    mavlink = mavutil.mavlink
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    state = VehicleState(0.0, (1.0, 2.0, -3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.5), (0.0, 0.0, 0.0))
    ref = ReferenceSample(0.0, (1.0, 2.0, -3.0))
    out = ControlOutput(Command(6.125, (0.0, 0.001, 0.0)))
    print("started", flush=True)
    k = 0
    t_next = time.perf_counter()
    try:
        while True:
            now_ns = time.time_ns()
            raw = mavlink.MAVLink_attitude_message(k, 0.0, 0.0, 0.5, 0, 0, 0).pack(mav)
            rec.frame(Direction.RX, raw, now_ns)
            rec.step(StepRecord(k, FlightPhase.TRACK, state, ref, out, now_ns, now_ns, 1e-5, 0.0))
            k += 1
            if mode == "exit" and k == 1500:
                break  # no close(): atexit must finish the file
            t_next += 0.001
            delay = t_next - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
    except KeyboardInterrupt:
        sys.exit(130)
    """
)


@dataclass
class Child:
    mode: str
    proc: subprocess.Popen
    log: Path
    signal_at_s: float | None = None
    signum: int = 0
    signal_ns: int = 0
    stderr: str = ""


# mode -> (signal, seconds after start); the children run concurrently to save wall time
PLAN = {
    "kill": (signal.SIGKILL, 2.6),
    "term": (signal.SIGTERM, 1.2),
    "int": (signal.SIGINT, 1.2),
    "chain": (signal.SIGTERM, 0.5),
    "exit": (0, None),
}


@pytest.fixture(scope="module")
def children(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Child]:
    tmp = tmp_path_factory.mktemp("crash")
    script = tmp / "child.py"
    script.write_text(CHILD)
    kids: dict[str, Child] = {}
    try:
        for mode, (signum, at_s) in PLAN.items():
            log = tmp / f"{mode}.mcap"
            extra = [str(tmp / "marker.txt")] if mode == "chain" else []
            proc = subprocess.Popen(
                [sys.executable, str(script), str(log), mode, *extra],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                cwd=REPO,
                env={**os.environ, "PYTHONPATH": str(REPO)},
            )
            kids[mode] = Child(mode, proc, log, at_s, signum)
        for kid in kids.values():
            line = kid.proc.stdout.readline()
            assert line.strip() == "started", f"{kid.mode} child did not start: {line!r}"
        t0 = time.monotonic()
        for kid in sorted(kids.values(), key=lambda k: k.signal_at_s or 0.0):
            if kid.signal_at_s is None:
                continue
            time.sleep(max(0.0, t0 + kid.signal_at_s - time.monotonic()))
            kid.signal_ns = time.time_ns()
            kid.proc.send_signal(kid.signum)
        for kid in kids.values():
            kid.proc.wait(30)
            kid.stderr = kid.proc.stderr.read()
    finally:
        for kid in kids.values():
            kid.proc.kill()
            kid.proc.wait()
    return kids


def _steps(path: Path) -> list[tuple[int, int]]:
    with open_log(path) as log:
        return [(m.json()["step"], m.log_time_ns) for m in log.iter_messages("/ucfas/step")]


def test_sigkill_then_recover_loses_at_most_about_one_second(
    children: dict[str, Child], tmp_path: Path
) -> None:
    kid = children["kill"]
    log, kill_ns = kid.log, kid.signal_ns
    assert kid.proc.returncode == -signal.SIGKILL
    with open_log(log) as damaged:
        assert not damaged.finished
    out = tmp_path / "recovered.mcap"
    cli = subprocess.run(
        [sys.executable, "-m", "ucfas_mav", "log", "recover", str(log), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )
    assert cli.returncode == 0, cli.stderr
    assert "recovered" in cli.stdout and "lost" in cli.stdout
    report = validate_log(out)
    assert report.ok, report.describe()
    steps = _steps(out)
    assert [s for s, _t in steps] == list(range(len(steps)))  # contiguous from the start
    lost_s = (kill_ns - steps[-1][1]) * 1e-9
    assert 0 <= lost_s <= 1.6, f"lost {lost_s:.3f} s"
    assert len(steps) >= 800  # ~2.6 s at 1 kHz minus at most ~1.6 s
    assert report.checked["frames"] == len(steps)  # every frame of a recovered step came along
    # the streaming fallback reads the killed file the same way
    assert _steps(log) == steps


@pytest.mark.parametrize("mode, code", [("term", -signal.SIGTERM), ("int", 130)])
def test_sigterm_sigint_finish_the_file(children: dict[str, Child], mode: str, code: int) -> None:
    kid = children[mode]
    assert kid.proc.returncode == code, kid.stderr
    with open_log(kid.log, allow_unfinished=False) as finished:
        assert finished.finished
    report = validate_log(kid.log)
    assert report.ok, report.describe()
    steps = _steps(kid.log)
    assert [s for s, _t in steps] == list(range(len(steps)))
    assert abs(kid.signal_ns - steps[-1][1]) < 0.3e9  # everything queued up to the signal was written


def test_sigterm_chains_the_previous_handler(children: dict[str, Child]) -> None:
    kid = children["chain"]
    assert kid.proc.returncode == 3, kid.stderr
    assert (kid.log.parent / "marker.txt").read_text() == f"chained {int(signal.SIGTERM)}"
    assert validate_log(kid.log).ok


def test_exit_without_close_is_finished_by_atexit(children: dict[str, Child]) -> None:
    kid = children["exit"]
    assert kid.proc.returncode == 0, kid.stderr
    assert validate_log(kid.log).ok
    assert [s for s, _t in _steps(kid.log)] == list(range(1500))
