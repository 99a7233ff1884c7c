"""Every TOML input fails the same way: one line naming the file, in the caller's exception type."""

from __future__ import annotations

from pathlib import Path

import pytest

from ucfas_mav.core.gains import GainDesignError, UCFASGains
from ucfas_mav.core.params import ParamsError, VehicleParams
from ucfas_mav.core.toml_file import read_toml


class _FileError(Exception):
    pass


def test_content_and_table(tmp_path: Path) -> None:
    f = tmp_path / "v.toml"
    f.write_text('[vehicle]\nmass_kg = 1.5\n[other]\nx = 1\n')
    assert read_toml(f, _FileError, "thing", table="vehicle") == {"mass_kg": 1.5}
    assert read_toml(f, _FileError, "thing") == {"vehicle": {"mass_kg": 1.5}, "other": {"x": 1}}
    f.write_text("mass_kg = 1.5\n")
    assert read_toml(f, _FileError, "thing", table="vehicle") == {"mass_kg": 1.5}


def test_each_failure_is_one_line(tmp_path: Path) -> None:
    cases = {
        "missing": (tmp_path / "nope.toml", "no such thing file: "),
        "directory": (tmp_path, " is a directory, not a thing file"),
    }
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    cases["binary"] = (binary, ": not a UTF-8 text file")
    bad = tmp_path / "bad.toml"
    bad.write_text("mass_kg = = 1\n")
    cases["bad toml"] = (bad, ": not valid TOML: ")
    for name, (path, text) in cases.items():
        with pytest.raises(_FileError) as info:
            read_toml(path, _FileError, "thing file")
        msg = str(info.value)
        assert text in msg and str(path) in msg and "\n" not in msg, name


def test_unreadable(tmp_path: Path) -> None:
    """Any other OSError (here a path through a regular file) is "cannot read" with the reason."""
    f = tmp_path / "plain"
    f.write_text("x = 1\n")
    with pytest.raises(_FileError, match=r"plain/inside\.toml: cannot read: Not a directory"):
        read_toml(f / "inside.toml", _FileError, "thing")


def test_the_callers_name_their_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[[[")
    with pytest.raises(ParamsError, match="not valid TOML"):
        VehicleParams.load_toml(bad)
    with pytest.raises(GainDesignError, match=f"no such gains file: {tmp_path / 'x.toml'}"):
        UCFASGains.load_toml(tmp_path / "x.toml")
