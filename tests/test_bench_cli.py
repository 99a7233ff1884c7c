"""``ucfas-mav bench`` as a user runs it: a real subprocess, real files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from support.cli import run_bench


def test_cli_json_table_files_and_knobs(tmp_path: Path) -> None:
    out_dir = tmp_path / "bench"
    p = run_bench(
        "--controllers",
        "ucfas,geometric",
        "--references",
        "spiral",
        "circle",
        "--duration",
        "3",
        "--settle",
        "1",
        "--jobs",
        "2",
        "--json",
        "--out",
        str(out_dir),
        "--mass-scale",
        "1.1",
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["setup"]["scenario"]["mass_scale"] == 1.1 and doc["setup"]["duration_s"] == 3.0
    runs = {(r["controller"], r["reference"]): r for r in doc["results"]}
    assert set(runs) == {
        ("ucfas", "spiral"),
        ("ucfas", "circle"),
        ("geometric", "spiral"),
        ("geometric", "circle"),
    }
    assert all(r["status"] == "ok" for r in runs.values())
    # 10 % heavier than modelled: both controllers sag (no integral action), by cm.
    assert all(r["metrics"]["axis_rms_m"][2] > 0.02 for r in runs.values())
    assert "bench [4/4]" in p.stderr
    assert json.loads((out_dir / "bench.json").read_text()) == doc
    table = (out_dir / "bench.txt").read_text()
    assert table.splitlines()[0].startswith("controller") and len(table.splitlines()) == 6
    assert (out_dir / "bench_rms.png").read_bytes()[:4] == b"\x89PNG"


def test_cli_prints_the_table_by_default(tmp_path: Path) -> None:
    p = run_bench(
        "--controllers",
        "cascade",
        "--references",
        "minsnap",
        "--duration",
        "2",
        "--settle",
        "1",
        "--noise",
        "1",
        "--latency-steps",
        "1",
        "--motor-lag",
        "0.01",
        "--wind",
        "1,0,0",
        "--gust",
        "0.2",
        "--quiet",
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    lines = p.stdout.strip().splitlines()
    assert lines[0].split()[:2] == ["controller", "reference"] and lines[2].split()[:2] == [
        "cascade",
        "minsnap",
    ]
    assert lines[2].rstrip().endswith("ok") and p.stderr == ""


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--controllers", "pid"], "unknown controller"),
        (["--wind", "1,2"], "N,E,D"),
        (["--params", "missing.toml"], "no such parameter file"),
    ],
)
def test_cli_bad_arguments_give_a_one_line_error(tmp_path: Path, args: list[str], message: str) -> None:
    p = (
        run_bench(*args, "--duration", "1", cwd=tmp_path)
        if "--duration" not in args
        else run_bench(*args, cwd=tmp_path)
    )
    assert p.returncode == 2
    assert message in p.stderr and "Traceback" not in p.stderr
    assert p.stdout == ""
