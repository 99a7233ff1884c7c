"""``ucfas-mav log info|validate|recover|export`` and bad files, the way a user runs them.

Empty, non-MCAP, truncated (at several places), corrupt (a chunk, the footer), missing
files and directories: one ``error:`` line, non-zero exit, never a traceback, for every
command (real subprocesses for one command per kind of damage, in-process ``main`` for
the whole matrix). Export: CSV columns and values; the ``.tlog`` read back with
pymavlink's ``mavutil.mavlink_connection`` frame for frame.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")

from mcap.reader import SeekingReader
from pymavlink import mavutil
from support.flight_log import T0_NS, FlightLog, make_flight_log

from ucfas_mav import cli
from ucfas_mav.log.format import INCOMPLETE_OUTCOME, Direction, RunMetadata
from ucfas_mav.log.reader import LogError, open_log
from ucfas_mav.log.recorder import Recorder
from ucfas_mav.log.tools import log_info, recover_log, validate_log
from ucfas_mav.mavlink import codec

REPO = Path(__file__).resolve().parent.parent
mavlink = mavutil.mavlink


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> FlightLog:
    return make_flight_log(
        tmp_path_factory.mktemp("logtools") / "flight.mcap",
        track_steps=100,
        rejoin_steps=40,
        flush_interval_s=0.0,
        writer="thread",
    )


def _many_chunks(path: Path, n: int = 3000) -> list[bytes]:
    """A log whose frames span many chunks (flush after every writer batch)."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    raws = [bytes(mavlink.MAVLink_attitude_message(i, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav)) for i in range(n)]
    rec = Recorder(path, RunMetadata(vehicle="chunks"), flush_interval_s=0.0, writer="thread")
    for i, raw in enumerate(raws):
        rec.frame(Direction.RX, raw, T0_NS + i * 1_000_000)
    assert rec.close().finished
    return raws


@pytest.fixture(scope="module")
def damaged(tmp_path_factory: pytest.TempPathFactory, flight: FlightLog) -> dict[str, Path]:
    """Bad files of every kind, made from the good flight log."""
    d = tmp_path_factory.mktemp("damaged")
    good = flight.path.read_bytes()
    files = {
        "empty": b"",
        "text": b"time,x,y\n0,1,2\n",
        "magic_only": good[:5],
        "header_only": good[:60],
        "half": good[: len(good) // 2],
        "no_last_byte": good[:-1],
    }
    out = {}
    for name, data in files.items():
        (d / f"{name}.mcap").write_bytes(data)
        out[name] = d / f"{name}.mcap"
    # a corrupt chunk in an otherwise finished file
    chunked = d / "chunked.mcap"
    _many_chunks(chunked)
    with open(chunked, "rb") as f:
        summary = SeekingReader(f).get_summary()
    index = summary.chunk_indexes[2]
    data = bytearray(chunked.read_bytes())
    middle = index.chunk_start_offset + index.chunk_length // 2
    data[middle : middle + 8] = bytes(b ^ 0x5A for b in data[middle : middle + 8])
    (d / "corrupt_chunk.mcap").write_bytes(bytes(data))
    out["corrupt_chunk"] = d / "corrupt_chunk.mcap"
    out["chunked"] = chunked
    # a corrupt footer: summary_start points nowhere (closing magic intact)
    data = bytearray(good)
    data[-28:-20] = b"\xff" * 8
    (d / "corrupt_footer.mcap").write_bytes(bytes(data))
    out["corrupt_footer"] = d / "corrupt_footer.mcap"
    out["missing"] = d / "missing.mcap"
    out["directory"] = d
    return out


BAD = [
    "empty",
    "text",
    "magic_only",
    "header_only",
    "half",
    "no_last_byte",
    "corrupt_chunk",
    "corrupt_footer",
    "missing",
    "directory",
]
COMMANDS = [["log", "info"], ["log", "validate"], ["log", "export"], ["replay", "--verify"]]


def _argv(command: list[str], path: Path, tmp_path: Path) -> list[str]:
    argv = [command[0], *command[1:2]] if command[0] == "log" else [command[0]]
    argv.append(str(path))
    if command[0] == "replay":
        argv += command[1:]
    if command[-1] == "export":
        argv += ["--csv", str(tmp_path / "csv"), "--tlog", str(tmp_path / "x.tlog")]
    return argv


@pytest.mark.parametrize("name", BAD)
@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: "-".join(c))
def test_bad_files_clear_error_no_traceback(
    damaged: dict[str, Path], name: str, command: list[str], tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    code = cli.main(_argv(command, damaged[name], tmp_path))  # an exception here is a traceback for a user
    err = capsys.readouterr().err
    assert code != 0
    lines = [line for line in err.splitlines() if line.strip()]
    assert lines and lines[-1].startswith("error: "), err
    assert "Traceback" not in err


@pytest.mark.parametrize("name", ["empty", "text", "magic_only", "missing", "directory"])
def test_recover_refuses_what_cannot_be_recovered(
    damaged: dict[str, Path], name: str, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    out = tmp_path / "out.mcap"
    assert cli.main(["log", "recover", str(damaged[name]), "-o", str(out)]) == 1
    assert capsys.readouterr().err.startswith("error: ")
    assert not out.exists() and not (tmp_path / "out.mcap.partial").exists()


def test_subprocess_errors(damaged: dict[str, Path], tmp_path: Path) -> None:
    """Real processes, as a user runs them (started together to share the start-up time)."""
    cases = {
        "empty": ["log", "info", str(damaged["empty"])],
        "text": ["log", "validate", str(damaged["text"])],
        "half": ["log", "info", str(damaged["half"])],
        "corrupt_chunk": ["log", "export", str(damaged["corrupt_chunk"]), "--tlog", str(tmp_path / "a.tlog")],
        "corrupt_footer": ["replay", str(damaged["corrupt_footer"]), "--verify"],
        "missing": ["log", "recover", str(damaged["missing"])],
    }
    procs = {
        name: subprocess.Popen(
            [sys.executable, "-m", "ucfas_mav", *argv],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=REPO,
        )
        for name, argv in cases.items()
    }
    try:
        results = {name: (p.wait(120), *p.communicate()) for name, p in procs.items()}
    finally:
        for p in procs.values():
            p.kill()
    expected = {
        "empty": "empty file",
        "text": "not an MCAP file",
        "half": "unfinished or damaged",
        "corrupt_chunk": "corrupt",
        "corrupt_footer": "",
        "missing": "no such file",
    }
    for name, (code, _out, err) in results.items():
        assert code == 1, (name, err)
        assert "Traceback" not in err, (name, err)
        assert err.splitlines()[-1].startswith("error: "), (name, err)
        assert expected[name] in err, (name, err)


def test_truncated_files_are_recovered(
    damaged: dict[str, Path], flight: FlightLog, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    total = sum(1 for _ in open_log(flight.path).iter_messages())
    for name in ("header_only", "half", "no_last_byte", "corrupt_footer"):
        out = tmp_path / f"{name}.recovered.mcap"
        code = cli.main(["log", "recover", str(damaged[name]), "-o", str(out)])
        cli_out = capsys.readouterr().out
        if name == "header_only":
            assert code == 1  # nothing but the run metadata could be in 60 bytes: refused
            continue
        assert code == 0, name
        report = validate_log(out)
        assert report.ok, (name, report.describe())
        with open_log(out) as log:
            n = log.message_count
            run = open_log(flight.path).run
            if name == "half":  # the record of the recorder's close was in the lost half
                assert log.run is not None and log.run.outcome == INCOMPLETE_OUTCOME
                run = dataclasses.replace(run, outcome=INCOMPLETE_OUTCOME)
            assert log.run == run, name
            assert "recovery" in log.metadata
            assert [(f.direction, f.raw, f.host_time_ns) for f in log.iter_frames()] == flight.frames[
                : sum(1 for _ in log.iter_frames())
            ]
        if name == "half":
            assert 0 < n < total, (cli_out, len(damaged["half"].read_bytes()), flight.path.stat().st_size)
        else:  # only the summary was lost
            assert n == total
    # an existing output is not overwritten without --force
    out = tmp_path / "half.recovered.mcap"
    assert cli.main(["log", "recover", str(damaged["half"]), "-o", str(out)]) == 1
    assert cli.main(["log", "recover", str(damaged["half"]), "-o", str(out), "--force"]) == 0


def test_corrupt_chunk_is_skipped_by_recover(damaged: dict[str, Path], tmp_path: Path) -> None:
    with pytest.raises(LogError, match="corrupt"):
        sum(1 for _ in open_log(damaged["corrupt_chunk"]).iter_messages())
    with open(damaged["chunked"], "rb") as f:
        summary = SeekingReader(f).get_summary()
    assert len(summary.chunk_indexes) >= 5
    with open(damaged["chunked"], "rb") as f:
        lost = sum(
            1
            for _s, _c, m in SeekingReader(f).iter_messages(log_time_order=False)
            if summary.chunk_indexes[2].message_start_time
            <= m.log_time
            <= summary.chunk_indexes[2].message_end_time
        )
    report = recover_log(damaged["corrupt_chunk"], tmp_path / "r.mcap")
    assert report.scan.corrupt_chunks == 1
    assert "1 corrupt chunk" in report.describe()
    assert validate_log(tmp_path / "r.mcap").ok
    total = open_log(damaged["chunked"]).message_count
    assert report.total_messages == total - lost


def test_info_counts_rates_gaps(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / "gap.mcap"
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    rec = Recorder(path, RunMetadata(vehicle="gap", connection="udpin:0.0.0.0:14540", rate_hz=100.0))
    t = T0_NS
    for i in range(200):  # 100 Hz, with a 1.5 s silence after 1 s
        t += 10_000_000 if i != 100 else 1_500_000_000
        rec.frame(Direction.RX, mavlink.MAVLink_attitude_message(i, 0, 0, 0, 0, 0, 0).pack(mav), t)
        if i % 10 == 0:
            rec.frame(Direction.TX, mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3).pack(mav), t + 1)
    rec.close()
    with open_log(path) as log:
        info = log_info(log, gap_threshold_s=0.5)
    topics = {t.topic: t for t in info.topics}
    assert topics["/mavlink/raw"].count == 220
    assert topics["/mavlink/rx/ATTITUDE"].count == 200 and topics["/mavlink/tx/HEARTBEAT"].count == 20
    assert topics["/mavlink/rx/ATTITUDE"].max_gap_s == pytest.approx(1.5)
    assert topics["/mavlink/rx/ATTITUDE"].rate_hz == pytest.approx(199 / (1.5 + 198 * 0.01))
    assert len(info.gaps) == 1 and info.gaps[0].duration_s == pytest.approx(1.5, abs=1e-6)
    assert info.message_types == {"rx": {"ATTITUDE": 200}, "tx": {"HEARTBEAT": 20}}
    assert cli.main(["log", "info", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["message_count"] == 440 and data["metadata"]["run"]["vehicle"] == "gap"
    assert cli.main(["log", "info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "link gaps > 0.5 s: 1" in text and "vehicle=gap" in text and "rx types: ATTITUDE 200" in text


def test_validate_reports_a_bad_crc_and_a_decoded_mismatch(tmp_path: Path) -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    good = bytes(mavlink.MAVLink_attitude_message(5, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav))
    bad_crc = good[:-1] + bytes([good[-1] ^ 0xFF])
    path = tmp_path / "bad.mcap"
    rec = Recorder(path, RunMetadata())
    rec.frame(Direction.RX, good, T0_NS)
    rec.frame(Direction.RX, bad_crc, T0_NS + 1)
    rec.close()
    report = validate_log(path)
    assert not report.ok
    assert report.problem_count == 2, report.describe()
    assert any("invalid MAVLink CRC" in p for p in report.problems)
    assert any("decoded message(s) without a raw frame" in p for p in report.problems)
    assert cli.main(["log", "validate", str(path)]) == 1


def test_export_csv_and_tlog(flight: FlightLog, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    csv_dir, tlog = tmp_path / "csv", tmp_path / "flight.tlog"
    assert cli.main(["log", "export", str(flight.path), "--csv", str(csv_dir), "--tlog", str(tlog)]) == 0
    assert f"wrote {len(flight.frames)} frames" in capsys.readouterr().out
    names = sorted(p.name for p in csv_dir.iterdir())
    assert "rx_ATTITUDE.csv" in names and "tx_SET_ACTUATOR_CONTROL_TARGET.csv" in names
    assert "ucfas_step.csv" in names and "tx_COMMAND_LONG.csv" in names
    parser = mavlink.MAVLink(None)
    attitudes = [
        (t, parser.decode(bytearray(raw)))
        for d, raw, t in flight.frames
        if d is Direction.RX and raw[0] == 0xFD and raw[7] == 30
    ]
    with open(csv_dir / "rx_ATTITUDE.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(attitudes)
    for row, (t, msg) in zip(rows[::37], attitudes[::37]):
        assert int(row["host_time_ns"]) == t
        assert float(row["roll"]) == msg.roll and int(row["time_boot_ms"]) == msg.time_boot_ms
    with open(csv_dir / "tx_COMMAND_LONG.csv", newline="") as f:
        (cmd,) = list(csv.DictReader(f))
    assert cmd["param3"] == "nan" and cmd["param5"] == "inf" and cmd["param6"] == "-inf"
    with open(csv_dir / "tx_SET_ACTUATOR_CONTROL_TARGET.csv", newline="") as f:
        header = next(csv.reader(f))
    assert header[:3] == ["host_time_ns", "time_usec", "group_mlx"] and "controls.7" in header
    with open(csv_dir / "ucfas_step.csv", newline="") as f:
        steps = list(csv.DictReader(f))
    assert len(steps) == len(flight.steps)
    rec = flight.steps[77]
    assert float(steps[77]["state.position_ned_m.2"]) == rec.state.position_ned_m[2]
    assert float(steps[77]["command.thrust_n"]) == rec.output.command.thrust_n
    assert float(steps[77]["diagnostics.u0"]) == rec.output.diagnostics.u0
    assert steps[77]["phase"] == "track"

    # the .tlog, read back by pymavlink as MAVExplorer / mavlogdump do
    conn = mavutil.mavlink_connection(str(tlog))
    got = []
    while True:
        msg = conn.recv_msg()
        if msg is None:
            break
        got.append((bytes(msg.get_msgbuf()), msg._timestamp))
    conn.close()
    expected = sorted(flight.frames, key=lambda f: f[2])
    assert [raw for raw, _t in got] == [raw for _d, raw, _t in expected]
    assert [t for _raw, t in got] == [(t // 1000) * 1e-6 for _d, _raw, t in expected]
    # one direction only
    assert (
        cli.main(
            ["log", "export", str(flight.path), "--tlog", str(tmp_path / "rx.tlog"), "--direction", "rx"]
        )
        == 0
    )
    size = sum(8 + len(raw) for d, raw, _t in flight.frames if d is Direction.RX)
    assert (tmp_path / "rx.tlog").stat().st_size == size
    assert codec.frame_crc_ok(expected[0][1])


def test_validate_checks_the_summary_crc(flight: FlightLog, tmp_path: Path) -> None:
    data = bytearray(flight.path.read_bytes())
    data[-12] ^= 0x01  # the footer's summary CRC
    path = tmp_path / "crc.mcap"
    path.write_bytes(bytes(data))
    report = validate_log(path)
    assert report.problem_count == 1 and "summary CRC mismatch" in report.problems[0]


def test_export_of_a_log_without_frames_says_so(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """No raw MAVLink frames: exit 1 with the reason, no .tlog written, an existing FILE untouched."""
    path = tmp_path / "lines.mcap"
    rec = Recorder(path, RunMetadata(vehicle="lines"), writer="thread")
    for i in range(3):
        rec.log("info", f"line {i}", T0_NS + i * 1_000_000)
    assert rec.close().finished
    tlog = tmp_path / "out.tlog"
    assert cli.main(["log", "export", str(path), "--tlog", str(tlog)]) == 1
    err = capsys.readouterr().err
    assert "no MAVLink frames on /mavlink/raw: no .tlog written" in err and err.count("\n") == 1
    assert not tlog.exists()
    tlog.write_bytes(b"keep")
    assert cli.main(["log", "export", str(path), "--tlog", str(tlog)]) == 1
    assert tlog.read_bytes() == b"keep"
