"""Crash safety: a recording subprocess at 1 kHz killed by SIGKILL, SIGTERM, SIGINT, or
exiting without close().

* SIGKILL of the recording process: its writer process still finishes the file (only the
  last few tens of milliseconds the feeder had not piped yet are lost).
* SIGKILL of the whole process group (recorder and writer), and SIGKILL with the thread
  writer: ``log recover`` gives a valid file holding every step up to at most ~1 s before
  the kill (feed 0.1 s + writer batch 0.25 s + flush 0.5 s, plus scheduling slack on a
  loaded machine).
* SIGTERM, and SIGINT to the process group as Ctrl-C sends it (handlers installed): a
  finished file, the previous handlers chained. Normal exit without close(): atexit.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from ucfas_mav.log.reader import LogError, open_log
from ucfas_mav.log.tools import validate_log

REPO = Path(__file__).resolve().parent.parent

CHILD = textwrap.dedent(
    """
    import os, signal, sys, time
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil
    from ucfas_mav.log.format import Direction, RunMetadata
    from ucfas_mav.log.recorder import Recorder
    from ucfas_mav.core.types import (
        Command, ControlOutput, FlightPhase, ReferenceSample, StepRecord, VehicleState,
    )

    path, mode, writer = sys.argv[1], sys.argv[2], sys.argv[3]
    if mode == "chain":
        marker = sys.argv[4]
        def previous(signum, frame):
            with open(marker, "w") as f:
                f.write(f"chained {signum}")
            sys.exit(3)
        signal.signal(signal.SIGTERM, previous)
    handlers = mode in ("term", "int", "chain")
    rec = Recorder(path, RunMetadata(vehicle="crash"), install_signal_handlers=handlers, writer=writer)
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
    group: bool = False
    signal_ns: int = 0
    stderr: str = ""


# name -> (mode, writer, signal, to the process group, seconds after start); the children
# of one plan run concurrently to share the start-up time
PLAN = {
    "kill": ("kill", "process", signal.SIGKILL, False, 2.6),
    "killpg": ("kill", "process", signal.SIGKILL, True, 2.6),
    "term": ("term", "process", signal.SIGTERM, False, 1.0),
    "int": ("int", "process", signal.SIGINT, True, 1.0),
}
SLOW_PLAN = {
    "kill_thread": ("kill", "thread", signal.SIGKILL, False, 2.6),
    "term_thread": ("term", "thread", signal.SIGTERM, False, 1.0),
    "chain": ("chain", "process", signal.SIGTERM, False, 0.5),
    "exit": ("exit", "process", 0, False, None),
    "exit_thread": ("exit", "thread", 0, False, None),
}


@pytest.fixture(scope="module")
def children(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Child]:
    return _run_children(PLAN, tmp_path_factory.mktemp("crash"))


@pytest.fixture(scope="module")
def slow_children(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Child]:
    return _run_children(SLOW_PLAN, tmp_path_factory.mktemp("crash_slow"))


def _run_children(plan: dict[str, tuple], tmp: Path) -> dict[str, Child]:
    script = tmp / "child.py"
    script.write_text(CHILD)
    kids: dict[str, Child] = {}
    try:
        for name, (mode, writer, signum, group, at_s) in plan.items():
            log = tmp / f"{name}.mcap"
            extra = [str(tmp / "marker.txt")] if mode == "chain" else []
            proc = subprocess.Popen(
                [sys.executable, str(script), str(log), mode, writer, *extra],
                start_new_session=True,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                cwd=REPO,
                env={**os.environ, "PYTHONPATH": str(REPO)},
            )
            kids[name] = Child(name, proc, log, at_s, signum, group)
        for kid in kids.values():
            line = kid.proc.stdout.readline()
            assert line.strip() == "started", f"{kid.mode} child did not start: {line!r}"
        t0 = time.monotonic()
        for kid in sorted(kids.values(), key=lambda k: k.signal_at_s or 0.0):
            if kid.signal_at_s is None:
                continue
            time.sleep(max(0.0, t0 + kid.signal_at_s - time.monotonic()))
            kid.signal_ns = time.time_ns()
            if kid.group:
                os.killpg(kid.proc.pid, kid.signum)
            else:
                kid.proc.send_signal(kid.signum)
        for kid in kids.values():
            kid.proc.wait(30)
            kid.stderr = kid.proc.stderr.read()
        deadline = time.monotonic() + 20  # writer processes finishing after their parent died
        for kid in kids.values():
            while kid.mode == "kill" and not _finished(kid.log) and time.monotonic() < deadline:
                time.sleep(0.05)
    finally:
        for kid in kids.values():
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(kid.proc.pid, signal.SIGKILL)  # the child and its writer process
            kid.proc.wait()
    return kids


def _finished(path: Path) -> bool:
    try:
        with open_log(path) as log:
            return log.finished
    except LogError:
        return False


def _steps(path: Path) -> list[tuple[int, int]]:
    with open_log(path) as log:
        return [(m.json()["step"], m.log_time_ns) for m in log.iter_messages("/ucfas/step")]


def test_sigkill_of_the_recording_process_writer_finishes_the_file(children: dict[str, Child]) -> None:
    kid = children["kill"]
    assert kid.proc.returncode == -signal.SIGKILL
    with open_log(kid.log) as log:
        assert log.finished
        assert "without close()" in log.metadata["summary"]["ended"]
    report = validate_log(kid.log)
    assert report.ok, report.describe()
    steps = _steps(kid.log)
    assert [s for s, _t in steps] == list(range(len(steps)))
    lost_s = (kid.signal_ns - steps[-1][1]) * 1e-9
    assert lost_s <= 1.6, f"lost {lost_s:.3f} s"  # typically a few ms: the writer drains the pipe


@pytest.mark.parametrize("name", ["killpg", pytest.param("kill_thread", marks=pytest.mark.slow)])
def test_sigkill_then_recover_loses_at_most_about_one_second(
    request: pytest.FixtureRequest, name: str, tmp_path: Path
) -> None:
    kid = request.getfixturevalue("children" if name in PLAN else "slow_children")[name]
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
    # every frame of a recovered step came along (the last frame may lack its step)
    assert len(steps) <= report.checked["frames"] <= len(steps) + 1
    # the streaming fallback reads the killed file the same way
    assert _steps(log) == steps


@pytest.mark.parametrize(
    "name, code",
    [
        ("term", -signal.SIGTERM),
        ("int", 130),
        pytest.param("term_thread", -signal.SIGTERM, marks=pytest.mark.slow),
    ],
)
def test_sigterm_sigint_finish_the_file(request: pytest.FixtureRequest, name: str, code: int) -> None:
    kid = request.getfixturevalue("children" if name in PLAN else "slow_children")[name]
    assert kid.proc.returncode == code, kid.stderr
    with open_log(kid.log, allow_unfinished=False) as finished:
        assert finished.finished
    report = validate_log(kid.log)
    assert report.ok, report.describe()
    steps = _steps(kid.log)
    assert [s for s, _t in steps] == list(range(len(steps)))
    assert abs(kid.signal_ns - steps[-1][1]) < 0.3e9  # everything queued up to the signal was written


@pytest.mark.slow
def test_sigterm_chains_the_previous_handler(slow_children: dict[str, Child]) -> None:
    kid = slow_children["chain"]
    assert kid.proc.returncode == 3, kid.stderr
    assert (kid.log.parent / "marker.txt").read_text() == f"chained {int(signal.SIGTERM)}"
    assert validate_log(kid.log).ok


@pytest.mark.slow
@pytest.mark.parametrize("name", ["exit", "exit_thread"])
def test_exit_without_close_is_finished_by_atexit(slow_children: dict[str, Child], name: str) -> None:
    kid = slow_children[name]
    assert kid.proc.returncode == 0, kid.stderr
    assert validate_log(kid.log).ok
    assert [s for s, _t in _steps(kid.log)] == list(range(1500)), open_log(kid.log).metadata["summary"]


def test_writer_process_killed_the_loop_goes_on(tmp_path: Path) -> None:
    """If the writer process dies (OOM killer...), the caller never sees an exception:
    items are counted as dropped, close() reports the error, the file is recoverable."""
    import os as _os

    from pymavlink import mavutil

    from ucfas_mav.log.format import Direction, RunMetadata
    from ucfas_mav.log.recorder import Recorder
    from ucfas_mav.log.tools import recover_log

    mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    raw = bytes(mavutil.mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav))
    path = tmp_path / "w.mcap"
    rec = Recorder(path, RunMetadata(), flush_interval_s=0.05, writer="process")
    t0 = time.time_ns()
    for i in range(200):
        rec.frame(Direction.RX, raw, t0 + i)
    time.sleep(0.5)  # written and flushed
    _os.kill(rec._pid, signal.SIGKILL)
    time.sleep(0.2)
    for i in range(5000):
        rec.frame(Direction.RX, raw, t0 + 1000 + i)
        if i % 100 == 0:
            time.sleep(0.001)
    summary = rec.close(timeout_s=10)
    assert not summary.finished and summary.error
    assert summary.dropped > 0
    report = recover_log(path, tmp_path / "r.mcap")
    assert report.messages["/mavlink/raw"] >= 200


def _spawn(script: Path, log: Path) -> subprocess.Popen:
    """``python script log`` in a session of its own (killpg cleans up its writer too)."""
    return subprocess.Popen(
        [sys.executable, str(script), str(log)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        start_new_session=True,
    )


TIGHT_LOOP = textwrap.dedent(
    """
    import sys
    from ucfas_mav.log.format import Direction, RunMetadata
    from ucfas_mav.log.recorder import Recorder
    from ucfas_mav.core.types import (
        Command, ControlOutput, FlightPhase, ReferenceSample, StepRecord, VehicleState,
    )

    rec = Recorder(sys.argv[1], RunMetadata(vehicle="tight"), install_signal_handlers=True, max_queue=2000)
    state = VehicleState(0.0, (1.0, 2.0, -3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.5), (0.0, 0.0, 0.0))
    out = ControlOutput(Command(6.125, (0.0, 0.001, 0.0)))
    ref = ReferenceSample(0.0, (1.0, 2.0, -3.0))
    from pymavlink.dialects.v20 import common as mavlink
    raw = bytes(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mavlink.MAVLink(None, 1, 1)))
    print("started", flush=True)
    k = 0
    while True:  # flat out: the signal nearly always lands inside frame() or step() (or a drop)
        rec.frame(Direction.RX, raw, 1_700_000_000_000_000_000 + k)
        rec.step(StepRecord(k, FlightPhase.TRACK, state, ref, out, 1, 2, 1e-5, 0.0))
        k += 1
    """
)


def test_sigterm_inside_frame_or_step_never_deadlocks(tmp_path: Path) -> None:
    """The SIGTERM handler closes the recorder in the middle of whatever the loop was doing,
    usually a frame() or step() call: nothing it needs may be held by that call."""
    script = tmp_path / "tight.py"
    script.write_text(TIGHT_LOOP)
    procs = [_spawn(script, tmp_path / f"t{i}.mcap") for i in range(4)]
    try:
        for proc in procs:
            assert proc.stdout.readline().strip() == "started"
        time.sleep(0.7)
        for proc in procs:
            proc.send_signal(signal.SIGTERM)
        for proc in procs:
            proc.wait(20)  # a deadlocked handler would hang here
            assert proc.returncode == -signal.SIGTERM, proc.stderr.read()
    finally:
        for proc in procs:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    for i in range(4):
        with open_log(tmp_path / f"t{i}.mcap", allow_unfinished=False) as log:
            assert log.finished
            assert log.metadata["summary"]["ended"] == "closed"
        report = validate_log(tmp_path / f"t{i}.mcap")
        assert report.ok, report.describe()


CLOSING = textwrap.dedent(
    """
    import sys
    from ucfas_mav.log.format import RunMetadata
    from ucfas_mav.log.recorder import Recorder
    from ucfas_mav.core.types import (
        Command, ControlOutput, FlightPhase, ReferenceSample, StepRecord, VehicleState,
    )

    rec = Recorder(sys.argv[1], RunMetadata(vehicle="closing"), install_signal_handlers=True)
    state = VehicleState(0.0, (1.0, 2.0, -3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.5), (0.0, 0.0, 0.0))
    out = ControlOutput(Command(6.125, (0.0, 0.001, 0.0)))
    ref = ReferenceSample(0.0, (1.0, 2.0, -3.0))
    for k in range(30000):  # a backlog: close() takes seconds (the writer: ~7000 steps/s)
        t = 1_700_000_000_000_000_000 + k
        rec.step(StepRecord(k, FlightPhase.TRACK, state, ref, out, t, 0, 0.0, 0.0))
    print("closing", flush=True)
    rec.close()
    print("closed", flush=True)  # never: the deferred SIGTERM ends the process after close()
    """
)


def test_sigterm_during_close_finishes_the_file_then_terminates(tmp_path: Path) -> None:
    """A signal arriving while close() drains a backlog (a second Ctrl-C, a supervisor's
    SIGTERM) must neither deadlock nor cut the file short: close() finishes, then the
    signal takes effect."""
    script = tmp_path / "closing.py"
    script.write_text(CLOSING)
    log = tmp_path / "closing.mcap"
    proc = _spawn(script, log)
    try:
        assert proc.stdout.readline().strip() == "closing"
        time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        rest, err = proc.communicate(timeout=60)  # a deadlocked handler would hang here
    finally:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGTERM, err
    assert "closed" not in rest
    with open_log(log, allow_unfinished=False) as finished:
        assert finished.finished
        steps = [m.json()["step"] for m in finished.iter_messages("/ucfas/step")]
    assert steps == list(range(30000))
