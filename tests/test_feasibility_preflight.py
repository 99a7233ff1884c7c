"""simulate checks its start against R before it runs: a warning naming the constraint, --strict refuses."""

from __future__ import annotations

import subprocess
import sys


def _simulate(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "ucfas_mav", "simulate", "--duration", "0.5", "--no-plots",
                           "--json", *args], capture_output=True, text=True, timeout=120)


def test_warning_then_strict_refusal():
    # at rest on the spiral (0.94 m/s): the x/y response asks for 99.5 % of the u2 box (35 deg, 3 rad/s),
    # too close to prove
    warn = _simulate("--start", "rest")
    assert warn.returncode == 0, warn.stderr
    assert "pre-flight warning" in warn.stderr and "u2_phi" in warn.stderr and "t = 0.000 s" in warn.stderr
    refused = _simulate("--start", "rest", "--strict")
    assert refused.returncode == 2
    assert "refused (--strict)" in refused.stderr and "u2_phi" in refused.stderr
    assert refused.stdout == ""
    # on the reference the start error is zero and the spiral itself is well inside
    ok = _simulate("--start", "reference", "--strict")
    assert ok.returncode == 0, ok.stderr
    assert "pre-flight" not in ok.stderr
