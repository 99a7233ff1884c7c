"""A log written before the package had layers (``tests/data/fly_flat_layout_hover.mcap``,
``ucfas-mav fly --trajectory hover --duration 1 --rate 50`` at commit d6d4d98, whose
controller was ``ucfas_mav.controller:UCFASController``) still reads, validates, replays
bit for bit and analyses, through the library and through the CLI."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from support.ports import PYTHON, REPO

from ucfas_mav.analysis.run import analyze
from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.class_spec import import_controller_class
from ucfas_mav.log.reader import open_log
from ucfas_mav.log.replay import verify_log
from ucfas_mav.log.tools import validate_log

FLAT_LOG = Path(__file__).parent / "data" / "fly_flat_layout_hover.mcap"


def test_the_flat_layout_log_reads_validates_replays_and_analyses() -> None:
    with open_log(FLAT_LOG) as log:
        assert log.finished
        assert log.metadata["run"]["controller_class"] == "ucfas_mav.controller:UCFASController"
        steps = list(log.iter_steps())
        assert len(steps) == 563
        result = verify_log(log)
    assert result.ok and result.compared == 496, result.describe()
    assert validate_log(FLAT_LOG).ok
    a = analyze(FLAT_LOG, settle_s=0.5)
    assert a.tracking is not None and a.tracking.position_rms_m < 1e-3
    assert [m.mode for m in a.modes][:2] == ["AUTO.LOITER", "OFFBOARD"]


def test_the_old_controller_spec_names_the_moved_class() -> None:
    cls = import_controller_class("ucfas_mav.controller:UCFASController", ("ucfas_mav.control.",), ValueError)
    assert cls is UCFASController
    with pytest.raises(ValueError, match="outside"):  # the map does not widen what is allowed
        import_controller_class("ucfas_mav.controller:UCFASController", ("ucfas_mav.baselines.",), ValueError)


@pytest.mark.parametrize("command", [("log", "validate"), ("replay", "--verify"), ("analyze", "--no-plots")])
def test_the_cli_takes_the_flat_layout_log(command: tuple[str, ...], tmp_path: Path) -> None:
    log = tmp_path / FLAT_LOG.name
    log.write_bytes(FLAT_LOG.read_bytes())
    proc = subprocess.run([PYTHON, "-m", "ucfas_mav", *command, str(log)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120, env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr[-2000:]
