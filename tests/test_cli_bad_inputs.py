"""Every command on bad input: one clear ``error:`` line on stderr, a non-zero exit, no traceback."""

from __future__ import annotations

import importlib.util
import os
import subprocess
from pathlib import Path

import pytest
from conftest import PYTHON, REPO

from sim_vehicle.cli import main as vehicle_main
from ucfas_mav.cli import main as ucfas_main


@pytest.fixture(scope="module")
def bad(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    d = tmp_path_factory.mktemp("bad")
    (d / "dir.toml").mkdir()
    (d / "binary.toml").write_bytes(b"\xff\xfe\x00\x81 = 1\n")
    (d / "garbage.mcap").write_bytes(b"\x89MCAP0\r\n" + os.urandom(300))
    (d / "text.mcap").write_text("not a log\n")
    (d / "wind.toml").write_text("wind_ned_mps = [1e308, 0.0, 0.0]\n")
    fifo = d / "pipe.mcap"
    os.mkfifo(fifo)
    return {
        "dir": str(d / "dir.toml"),
        "binary": str(d / "binary.toml"),
        "garbage": str(d / "garbage.mcap"),
        "text": str(d / "text.mcap"),
        "wind": str(d / "wind.toml"),
        "fifo": str(fifo),
        "missing": str(d / "missing.mcap"),
    }


UCFAS_CASES = [
    ("fly", "--rate", "nan"),
    ("fly", "--duration", "1e308"),
    ("fly", "--heartbeat-timeout", "-1"),
    ("fly", "--heartbeat-timeout", "0"),
    ("fly", "--heartbeat-timeout", "nan"),
    ("fly", "--max-tilt", "0"),
    ("fly", "--max-error", "inf"),
    ("fly", "--config", "{dir}"),
    ("fly", "--config", "{binary}"),
    ("fly", "--config", "{missing}"),
    ("fly", "--signing-key", "{missing}"),
    ("fly", "--connect", "udpin:127.0.0.1:99999", "--config", "{missing}"),
    ("fly", "--connect", "udpin:127.0.0.1:99999", "--heartbeat-timeout", "0.2"),
    ("fly", "--connect", "udpin:127.0.0.1:-1", "--heartbeat-timeout", "0.2"),
    ("fly", "--connect", "udpin:127.0.0.1", "--heartbeat-timeout", "0.2"),
    ("fly", "--trajectory", "nope"),
    ("simulate", "--duration", "-1"),
    ("simulate", "--rate", "nan"),
    ("simulate", "--config", "{binary}"),
    ("simulate", "--scenario", "{binary}"),
    ("simulate", "--scenario", "{dir}"),
    ("simulate", "--trajectory-options", "@{binary}"),
    ("simulate", "--trajectory-options", "@{dir}"),
    ("bench", "--duration", "nan"),
    ("analyze", "{missing}"),
    ("analyze", "{dir}"),
    ("analyze", "{fifo}"),
    ("analyze", "{garbage}"),
    ("analyze", "{text}"),
    ("replay", "--verify", "{fifo}"),
    ("replay", "--verify", "{garbage}"),
    ("replay", "--verify", "{missing}"),
    ("replay", "--verify", "{dir}"),
] + [
    ("log", action, "{" + what + "}")
    for action in ("info", "validate", "recover", "export")
    for what in ("fifo", "garbage", "text", "missing", "dir")
]

VEHICLE_CASES = [
    ("--config", "{wind}"),
    ("--config", "{dir}"),
    ("--config", "{binary}"),
    ("--physics-rate", "nan"),
    ("--bind-port", "99999"),
    ("--signing-key", "{missing}"),
]


def _check(capsys: pytest.CaptureFixture[str], call, argv: list[str]) -> None:
    try:
        code = call(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    out = capsys.readouterr()
    assert code not in (0, None), (argv, out)
    lines = [line for line in out.err.strip().splitlines() if line.strip()]
    assert lines, argv
    assert "Traceback" not in out.err and "Traceback" not in out.out, (argv, out.err)
    errors = [line for line in lines if line.startswith("error: ") or ": error: " in line]
    assert len(errors) == 1, (argv, out.err)
    assert "unexpected" not in errors[0], (argv, errors[0])


@pytest.mark.timeout(30)
@pytest.mark.parametrize("case", UCFAS_CASES, ids=lambda c: " ".join(c))
def test_ucfas_mav_bad_input(case: tuple[str, ...], bad: dict[str, str], capsys, tmp_path: Path) -> None:
    argv = [a.format(**bad) for a in case]
    if argv[0] == "log" and argv[1] == "recover":
        argv += ["-o", str(tmp_path / "out.mcap")]
    if argv[0] == "fly":
        argv += ["--logs", str(tmp_path)]
    _check(capsys, ucfas_main, argv)


@pytest.mark.timeout(30)
@pytest.mark.parametrize("case", VEHICLE_CASES, ids=lambda c: " ".join(c))
def test_sim_vehicle_bad_input(case: tuple[str, ...], bad: dict[str, str], capsys) -> None:
    _check(
        capsys,
        vehicle_main,
        [a.format(**bad) for a in case]
        + ["--bind-port", "0", "--quiet"][2 if "--bind-port" in case else 0 :],
    )


@pytest.mark.skipif(importlib.util.find_spec("serial") is not None, reason="pyserial is installed")
def test_serial_url_without_pyserial_names_the_package(capsys, tmp_path: Path) -> None:
    code = ucfas_main(["fly", "--connect", "/dev/ttyUSB0", "--logs", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err
    assert "needs the Python package 'pyserial'" in err.strip().splitlines()[-1]


def test_fifo_refused_by_a_real_process(bad: dict[str, str]) -> None:
    """In a subprocess too (an open() on a FIFO would block it forever)."""
    proc = subprocess.run(
        [PYTHON, "-m", "ucfas_mav", "log", "info", bad["fifo"]],
        capture_output=True,
        text=True,
        timeout=30,
        cwd=REPO,
    )
    assert proc.returncode == 1
    assert (
        proc.stderr.strip()
        == f"error: {bad['fifo']}: is a FIFO, not a log file (logs are read from regular files)"
    )


def test_cli_main_has_no_traceback_even_for_an_unforeseen_failure(capsys, monkeypatch) -> None:
    import ucfas_mav.commands.log as log_cmd

    def boom(args):  # an unforeseen bug in a command
        raise RuntimeError("boom")

    monkeypatch.setattr(log_cmd, "_run_info", boom)
    code = ucfas_main(["log", "info", "x.mcap"])
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err
    assert (
        err.strip()
        == "error: unexpected failure (RuntimeError: boom); set UCFAS_MAV_DEBUG=1 for the traceback"
    )
