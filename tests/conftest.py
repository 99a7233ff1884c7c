"""Shared test fixtures: free UDP ports, a scratch log directory."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

from support.ports import PYTHON, REPO, free_udp_port  # noqa: F401  (re-exported to the tests)
from support.vehicle_process import vehicle  # noqa: F401  (the fixture)


@pytest.fixture
def udp_port() -> int:
    return free_udp_port()


@pytest.fixture
def log_dir(tmp_path: Path) -> Path:
    d = tmp_path / "logs"
    d.mkdir()
    return d
