"""The command-line tools in real subprocesses."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def run_bench(*args: str, cwd: Path, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
    """``python -m ucfas_mav bench ARGS`` in ``cwd``; killed if still running after ``timeout_s``."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "ucfas_mav", "bench", *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        out, err = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
