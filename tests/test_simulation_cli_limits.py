"""``ucfas-mav simulate`` refuses a physics rate that would run for hours (clear error)."""

from __future__ import annotations

import pytest


@pytest.mark.parametrize(
    ("args", "ok"),
    [
        (["--substeps", "100000000"], False),
        (["--rate", "1000", "--substeps", "1001"], False),
        (["--rate", "1000", "--substeps", "1000"], True),
    ],
)
def test_physics_rate_cap(capsys: pytest.CaptureFixture[str], args: list[str], ok: bool) -> None:
    from ucfas_mav.cli import main

    code = main(["simulate", "--no-plots", "--json", "--duration", "0.004", *args])
    cap = capsys.readouterr()
    if ok:
        assert code == 0, cap.err
    else:
        assert code == 2
        assert cap.err.startswith("error: --rate ") and "physics rate" in cap.err
        assert cap.err.count("\n") == 1 and "Traceback" not in cap.err
