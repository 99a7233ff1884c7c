"""The flight's log lines go through ``logging``: a session records them into its MCAP log as
earlier logs hold them, ``ucfas-mav fly`` shows them on the terminal as it always has, and a
handler that fails never ends a flight nor stays attached after its session."""

from __future__ import annotations

import io
import logging
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path
from typing import Any

from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.logs import PACKAGE_LOGGER, AttachedHandler
from ucfas_mav.flight.bridge import BridgeConfig
from ucfas_mav.flight.session import open_session
from ucfas_mav.log.format import TOPIC_LOG, TOPIC_STEP
from ucfas_mav.log.reader import open_log
from ucfas_mav.log.recorder import Recorder, RecorderLogHandler
from ucfas_mav.reference.trajectories import make_trajectory

REPO = Path(__file__).resolve().parent.parent
#: Written by ``ucfas-mav fly --trajectory hover --duration 1 --rate 50`` when the bridge, the
#: autopilot and the command handed a ``log(level, text)`` callable to each other.
OLD_LOG = REPO / "tests" / "data" / "fly_lockstep_hover_host_log_time.mcap"
#: The lines of that log that ``fly`` itself writes (the rest are the session's).
_CLI_LINES = ("bundled vehicle started (pid ", "vehicle: bundled (", "pre-flight: ")
#: The bridge's own progress lines of a clean flight, in their order.
_BRIDGE_ORDER = ("streaming setpoints (", " accepted (attempts ", "armed", "takeoff from (",
                 "touchdown: disarming")


def _log_lines(path: Path) -> list[dict[str, Any]]:
    with open_log(path) as log:
        return [m.json() for m in log.iter_messages(TOPIC_LOG)]


def _shape(line: dict[str, Any]) -> tuple[Any, ...]:
    """A log line without its time stamp and the bundled vehicle's pid."""
    return (tuple(sorted(line)), line["level"], re.sub(r"pid \d+", "pid N", line["message"]), line["name"],
            line["file"], line["line"])


def _in_order(lines: list[str], needles: tuple[str, ...]) -> bool:
    it = iter(lines)
    return all(any(n in line for line in it) for n in needles)


def _fly_session(path: Path, extra: logging.Handler | None = None) -> Any:
    """A 1 s lockstep hover at 50 Hz with the bundled vehicle over UDP, recorded to ``path``."""
    rec = Recorder(path)
    try:
        with open_session() as fs:
            fs.record(rec)
            fs.identify(15.0)
            s = fs.configure(rate_hz=50.0)
            bridge = fs.bridge(UCFASController(s.params), make_trajectory("hover", duration_s=1.0),
                               BridgeConfig(rate_hz=50.0), record_step=rec.step)
            if extra is None:
                flight = bridge.run()
            else:
                with AttachedHandler(extra):
                    flight = bridge.run()
    finally:
        rec.close()
    # the bridge's counts, read while it flies, are the result's
    for name in ("steps", "missed_periods", "superseded_states", "state_gaps", "setpoint_gaps",
                 "fallback_steps", "reengagements", "max_setpoint_gap_s", "max_setpoint_gap_phase"):
        assert getattr(bridge, name) == getattr(flight, name), name
    assert bridge.plan is not None and bridge.steps > 0
    return flight


def test_a_session_records_the_same_lines_as_before_and_detaches(tmp_path: Path) -> None:
    pkg = logging.getLogger(PACKAGE_LOGGER)
    handlers, level = list(pkg.handlers), pkg.level
    flight = _fly_session(tmp_path / "run.mcap")
    assert flight.exit_code == 0, flight.message
    assert pkg.handlers == handlers and pkg.level == level  # nothing left behind
    new = _log_lines(tmp_path / "run.mcap")
    old = [line for line in _log_lines(OLD_LOG) if not line["message"].startswith(_CLI_LINES)]
    assert Counter(map(_shape, new)) == Counter(map(_shape, old))
    messages = [line["message"] for line in new]
    assert _in_order(messages, _BRIDGE_ORDER), messages
    stamps = [line["timestamp"]["sec"] * 10**9 + line["timestamp"]["nsec"] for line in new]
    with open_log(tmp_path / "run.mcap") as log:
        steps = [m.publish_time_ns for m in log.iter_messages(TOPIC_STEP)]
    assert steps[0] - 10**9 < stamps[0] and stamps[-1] < steps[-1] + 10**9  # stamped as they happen

    # a second session in the same process: its log has its own lines only, once each
    second = _fly_session(tmp_path / "second.mcap")
    assert second.exit_code == 0, second.message
    assert Counter(map(_shape, _log_lines(tmp_path / "second.mcap"))) == Counter(map(_shape, old))
    assert len(_log_lines(tmp_path / "run.mcap")) == len(new)


class _FailingRecorder:
    def log(self, level: Any, text: str, host_time_ns: int | None = None) -> None:
        raise RuntimeError("disk on fire")


def test_a_failing_handler_never_ends_the_flight(tmp_path: Path, monkeypatch: Any) -> None:
    """Logging's report of a failing handler goes to stderr; with stderr closed too, nothing is
    raised into the control loop either."""
    closed = io.StringIO()
    closed.close()
    monkeypatch.setattr(sys, "stderr", closed)
    flight = _fly_session(tmp_path / "run.mcap", extra=RecorderLogHandler(_FailingRecorder()))  # type: ignore[arg-type]
    assert flight.exit_code == 0, flight.message
    assert len(_log_lines(tmp_path / "run.mcap")) >= len(_BRIDGE_ORDER)  # the recorder's handler went on


def _fly_cli(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, "-m", "ucfas_mav", "fly", "--logs", str(tmp_path / "logs"), "--trajectory",
            "hover", "--duration", "1", "--rate", "50", *args]
    return subprocess.run(argv, capture_output=True, text=True, timeout=240, cwd=REPO)


def test_fly_shows_the_usual_lines_on_the_terminal(tmp_path: Path) -> None:
    out = _fly_cli(tmp_path)
    assert out.returncode == 0, out.stderr
    err = out.stderr.splitlines()
    assert err[-1] == "flight complete: landed and disarmed"
    assert re.fullmatch(r"flying hover \(1 s\) on the bundled vehicle: thrust-torque, 50 Hz, lockstep",
                        err[3]), err
    progress = err[:3] + err[4:-1]
    assert all(line.startswith("  ") and not line.startswith("   ") for line in progress), err
    shown = [line[2:] for line in progress]
    assert re.fullmatch(r"bundled vehicle started \(pid \d+, lockstep\)", shown[0]), err
    assert shown[1] == "vehicle: bundled (system 1, component 1)"
    assert shown[2].startswith("pre-flight: the plan is inside")
    assert _in_order(shown, _BRIDGE_ORDER), err
    # the terminal shows what the log records, line for line (the log holds every level)
    (log_path,) = (tmp_path / "logs").glob("*.mcap")
    recorded = _log_lines(log_path)
    assert {line["level"] for line in recorded} == {2}
    assert Counter(shown) == Counter(line["message"] for line in recorded)
    # as the earlier log has them (written before the pre-flight check had a line)
    checked = [line for line in recorded if not line["message"].startswith("pre-flight: ")]
    assert Counter(map(_shape, checked)) == Counter(map(_shape, _log_lines(OLD_LOG)))
    assert out.stdout.splitlines()[-1] == f"log: {log_path}"


def test_fly_quiet_and_json_keep_the_terminal_clean(tmp_path: Path) -> None:
    quiet = _fly_cli(tmp_path, "--quiet")
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr
    assert quiet.stdout.startswith("tracking (")
    as_json = _fly_cli(tmp_path, "--json", "--no-record")
    assert as_json.returncode == 0 and as_json.stderr == "", as_json.stderr
    assert as_json.stdout.count("\n") == 1 and as_json.stdout.startswith('{"ok": true')


def test_fly_warnings_reach_the_terminal_and_the_log_alike(tmp_path: Path) -> None:
    """A lossy link: resends, stale states, rejections; every warning on the terminal is a
    warning line of the log, in the same order; an error ends the output once."""
    out = _fly_cli(tmp_path, "--link-loss", "0.3", "--link-seed", "3", "--stale", "0.05")
    err = out.stderr.splitlines()
    warnings = [line.removeprefix("warning: ") for line in err if line.startswith("warning: ")]
    (log_path,) = (tmp_path / "logs").glob("*.mcap")
    recorded = _log_lines(log_path)
    assert warnings and warnings == [line["message"] for line in recorded if line["level"] == 3]
    errors = [line["message"] for line in recorded if line["level"] == 4]
    if out.returncode == 0:
        assert errors == [] and err[-1] == "flight complete: landed and disarmed"
    else:
        assert errors == [err[-1].removeprefix("error: ")] and err[-1].startswith("error: ")
    other = [line for line in err if not line.startswith(("warning: ", "  ", "flying ", "error: "))]
    assert other in ([], ["flight complete: landed and disarmed"]), err
