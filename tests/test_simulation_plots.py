"""Figures: files written, axes in the documented conventions (altitude up, degrees), bad shapes refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from ucfas_mav.analysis import plots

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
N = 300
T = np.linspace(0.0, 30.0, N)
REF = np.column_stack([3 * np.cos(0.3 * T), 3 * np.sin(0.3 * T), -1.5 - 0.05 * T])
POS = REF + 1e-3 * np.column_stack([np.sin(T), np.cos(T), np.sin(2 * T)])
EULER = np.column_stack([0.02 * np.sin(T), -0.03 * np.cos(T), np.angle(np.exp(1j * 0.5 * T))])  # wrapped yaw
REF_EULER = np.column_stack([0.02 * np.sin(T), -0.03 * np.cos(T), 0.5 * T])


@pytest.fixture
def captured(monkeypatch: pytest.MonkeyPatch) -> list[Figure]:
    """Keep every figure a plot function saves, to inspect what was drawn."""
    figs: list[Figure] = []
    real = plots._save

    def keep(fig: Figure, path: str | Path) -> Path:
        figs.append(fig)
        return real(fig, path)

    monkeypatch.setattr(plots, "_save", keep)
    return figs


def is_png(path: Path) -> bool:
    return path.read_bytes()[:8] == PNG_MAGIC and path.stat().st_size > 5_000


def test_trajectory_3d_draws_east_north_altitude(tmp_path: Path, captured: list[Figure]) -> None:
    out = plots.plot_trajectory_3d(POS, REF, tmp_path / "sub" / "traj.png")
    assert out == tmp_path / "sub" / "traj.png" and is_png(out)
    ax = captured[0].axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    xs, ys, zs = lines["reference"].get_data_3d()
    np.testing.assert_allclose(xs, REF[:, 1])  # east
    np.testing.assert_allclose(ys, REF[:, 0])  # north
    np.testing.assert_allclose(zs, -REF[:, 2])  # altitude up
    assert zs.min() > 0
    assert "altitude" in ax.get_zlabel() and "[m]" in ax.get_zlabel()
    assert ax.get_xlabel() == "east [m]" and ax.get_ylabel() == "north [m]"


def test_tracking_responses_six_panels_in_units(tmp_path: Path, captured: list[Figure]) -> None:
    out = plots.plot_tracking_responses(T, POS, REF, EULER, REF_EULER, tmp_path / "resp.png")
    assert is_png(out)
    by_label = {ax.get_ylabel(): ax for ax in captured[0].axes}
    assert set(by_label) == {
        "north x [m]",
        "east y [m]",
        "altitude -z [m]",
        "roll [deg]",
        "pitch [deg]",
        "yaw [deg]",
    }

    def lines(label: str) -> dict[str, np.ndarray]:
        return {ln.get_label(): ln.get_ydata() for ln in by_label[label].get_lines()}

    np.testing.assert_allclose(lines("altitude -z [m]")["reference"], -REF[:, 2])
    np.testing.assert_allclose(lines("altitude -z [m]")["flown"], -POS[:, 2])
    np.testing.assert_allclose(lines("east y [m]")["flown"], POS[:, 1])
    np.testing.assert_allclose(
        lines("yaw [deg]")["flown"], np.degrees(REF_EULER[:, 2]), atol=1e-9
    )  # unwrapped
    np.testing.assert_allclose(lines("roll [deg]")["flown"], np.degrees(EULER[:, 0]))
    np.testing.assert_allclose(lines("pitch [deg]")["reference"], np.degrees(REF_EULER[:, 1]))


def test_tracking_responses_skip_missing_reference_angles(tmp_path: Path, captured: list[Figure]) -> None:
    ref_euler = REF_EULER.copy()
    ref_euler[:, :2] = np.nan
    plots.plot_tracking_responses(T, POS, REF, EULER, ref_euler, tmp_path / "resp.png")
    by_label = {ax.get_ylabel(): ax for ax in captured[0].axes}
    assert [ln.get_label() for ln in by_label["roll [deg]"].get_lines()] == ["flown"]
    assert [ln.get_label() for ln in by_label["yaw [deg]"].get_lines()] == ["flown", "reference"]


def test_errors_and_commands(tmp_path: Path, captured: list[Figure]) -> None:
    err = POS - REF
    err[0] = 0.0  # an exact zero must not break the log axes
    out = plots.plot_tracking_errors(T, err, EULER[:, 2] - REF_EULER[:, 2], tmp_path / "err.svg", settle_s=10)
    assert out.suffix == ".svg" and out.read_text().lstrip().startswith("<?xml")
    norm_line = captured[0].axes[1].get_lines()[0]
    assert norm_line.get_ydata().min() > 0
    yaw_err = captured[0].axes[2].get_lines()[0].get_ydata()
    assert yaw_err.max() < 1e-6  # wrapped before drawing: the 2 pi jumps vanish
    thrust = 6.1 + 0.1 * np.sin(T)
    torque = 1e-3 * np.column_stack([np.sin(T), np.cos(T), np.sin(3 * T)])
    out = plots.plot_commands(
        T,
        thrust,
        torque,
        tmp_path / "cmd.png",
        thrust_limits_n=(0.0, 12.0),
        torque_limits_nm=(0.5, 0.5, 0.002),
    )
    assert is_png(out)
    fig = captured[1]
    assert len(fig.axes[0].get_lines()) == 3  # thrust and both thrust limits (within 3x of the data)
    assert len(fig.axes[1].get_lines()) == 1  # 0.5 N m would flatten 1e-3 N m torques: not drawn
    assert len(fig.axes[3].get_lines()) == 3  # 0.002 N m limit drawn
    assert "[N m]" in fig.axes[1].get_ylabel()


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda p: plots.plot_trajectory_3d(POS[:, :2], REF, p), r"shape \(N, 3\)"),
        (lambda p: plots.plot_trajectory_3d(POS, REF[:-1], p), "samples, expected"),
        (lambda p: plots.plot_tracking_responses(T[:-1], POS, REF, EULER, REF_EULER, p), "samples, expected"),
        (lambda p: plots.plot_tracking_errors(T, POS - REF, EULER, p), "must be 1-D"),
        (lambda p: plots.plot_commands(T, np.ones(N), np.ones((N, 2)), p), r"shape \(N, 3\)"),
    ],
)
def test_bad_shapes_are_refused(tmp_path: Path, call: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call(tmp_path / "x.png")  # type: ignore[operator]
    assert not (tmp_path / "x.png").exists()
