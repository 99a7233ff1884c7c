"""Figures of a flight (matplotlib, off-screen): the paper's two figures plus errors and commands.

Every function takes plain arrays and an output path, writes one image (format from the
suffix, PNG by default) and returns the path. No global matplotlib state is touched
(figures are built with :class:`matplotlib.figure.Figure`, rendered by Agg), so it is safe
in threads and next to other plotting code.

Conventions: positions arrive in NED (as everywhere in ucfas-mav) and are drawn as
north, east and altitude (= -z_ned, up); angles arrive in rad and are drawn in degrees.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

# flown drawn wide and first, the reference dashed on top: both stay visible when they coincide
_FLOWN = {"color": "tab:blue", "lw": 2.6, "alpha": 0.55, "label": "flown"}
_REF = {"color": "black", "lw": 0.9, "ls": "--", "label": "reference"}


def _series(name: str, values: ArrayLike, n: int | None, cols: int | None) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if cols is None:
        if a.ndim != 1:
            raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    elif a.ndim != 2 or a.shape[1] != cols:
        raise ValueError(f"{name} must have shape (N, {cols}), got {a.shape}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{name} has {a.shape[0]} samples, expected {n}")
    return a


def _save(fig: Figure, path: str | Path) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    return out


def plot_trajectory_3d(
    position_ned_m: ArrayLike,
    reference_ned_m: ArrayLike,
    path: str | Path,
    *,
    title: str = "Tracking a 3-D spiral",
) -> Path:
    """The paper's first figure: flown path vs. reference in 3-D (east, north, altitude up).

    Args:
        position_ned_m, reference_ned_m: (N, 3) [m, NED].
        path: image file to write.
    """
    p = _series("position_ned_m", position_ned_m, None, 3)
    r = _series("reference_ned_m", reference_ned_m, p.shape[0], 3)
    fig = Figure(figsize=(7.5, 6.5))
    ax = fig.add_subplot(projection="3d")
    ax.plot(p[:, 1], p[:, 0], -p[:, 2], **_FLOWN)
    ax.plot(r[:, 1], r[:, 0], -r[:, 2], **_REF)
    if len(p):
        ax.scatter([p[0, 1]], [p[0, 0]], [-p[0, 2]], color="tab:green", s=25, label="start")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_zlabel("altitude (-z NED) [m]")
    ax.set_title(title)
    ax.legend(loc="upper left")
    return _save(fig, path)


def plot_tracking_responses(
    time_s: ArrayLike,
    position_ned_m: ArrayLike,
    reference_ned_m: ArrayLike,
    euler_rad: ArrayLike,
    reference_euler_rad: ArrayLike,
    path: str | Path,
    *,
    title: str = "Tracking responses for 6-DOF",
    time_label: str = "time [s]",
) -> Path:
    """The paper's second figure: x, y, altitude, roll, pitch, yaw against their references.

    Args:
        time_s: (N,) [s].
        position_ned_m, reference_ned_m: (N, 3) [m, NED]; z is drawn as altitude (-z).
        euler_rad: (N, 3) flown Z-Y-X roll, pitch, yaw of FRD in NED [rad] (yaw may be wrapped:
            it is unwrapped next to the reference before drawing).
        reference_euler_rad: (N, 3) reference roll, pitch (e.g. from differential flatness) and
            yaw [rad]; NaN columns are not drawn.
        path: image file to write.
    """
    t = _series("time_s", time_s, None, None)
    n = t.shape[0]
    p = _series("position_ned_m", position_ned_m, n, 3)
    r = _series("reference_ned_m", reference_ned_m, n, 3)
    e = _series("euler_rad", euler_rad, n, 3).copy()
    er = _series("reference_euler_rad", reference_euler_rad, n, 3)
    if n:
        e[:, 2] = np.unwrap(e[:, 2])
        if np.isfinite(er[0, 2]):
            e[:, 2] += 2 * np.pi * np.round((er[0, 2] - e[0, 2]) / (2 * np.pi))
    rows = [
        ("north x [m]", p[:, 0], r[:, 0]),
        ("east y [m]", p[:, 1], r[:, 1]),
        ("altitude -z [m]", -p[:, 2], -r[:, 2]),
        ("roll [deg]", np.degrees(e[:, 0]), np.degrees(er[:, 0])),
        ("pitch [deg]", np.degrees(e[:, 1]), np.degrees(er[:, 1])),
        ("yaw [deg]", np.degrees(e[:, 2]), np.degrees(er[:, 2])),
    ]
    fig = Figure(figsize=(11, 8), layout="constrained")
    axes = fig.subplots(3, 2, sharex=True)
    for i, (label, flown, ref) in enumerate(rows):
        ax = axes[i % 3, i // 3]
        ax.plot(t, flown, **_FLOWN)
        if np.isfinite(ref).any():
            ax.plot(t, ref, **_REF)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel(time_label)
    # beside the title, outside every panel: a legend inside one would cover its curves
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside upper right", ncol=2, frameon=False)
    fig.suptitle(title)
    return _save(fig, path)


def plot_tracking_errors(
    time_s: ArrayLike,
    position_error_ned_m: ArrayLike,
    yaw_error_rad: ArrayLike,
    path: str | Path,
    *,
    settle_s: float | None = None,
    title: str = "Tracking errors",
) -> Path:
    """Position error per NED axis, its norm (log scale) and the yaw error.

    Args:
        time_s: (N,) [s].
        position_error_ned_m: (N, 3) flown minus reference [m, NED].
        yaw_error_rad: (N,) [rad] (wrapped to [-pi, pi) before drawing).
        settle_s: if given, a vertical line where the error statistics start [s].
        path: image file to write.
    """
    t = _series("time_s", time_s, None, None)
    n = t.shape[0]
    err = _series("position_error_ned_m", position_error_ned_m, n, 3)
    yaw = (_series("yaw_error_rad", yaw_error_rad, n, None) + np.pi) % (2 * np.pi) - np.pi
    fig = Figure(figsize=(10, 8), layout="constrained")
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True)
    for i, name in enumerate(("north", "east", "down")):
        ax1.plot(t, err[:, i], lw=1.0, label=name)
    ax1.set_ylabel("position error [m]")
    ax1.legend(loc="upper right")
    norm = np.linalg.norm(err, axis=1)
    for ax, values, label, color in (
        (ax2, norm, "|position error| [m]", "tab:red"),
        (ax3, np.abs(yaw), "|yaw error| [rad]", "tab:purple"),
    ):
        positive = values[np.isfinite(values) & (values > 0)]
        floor = max(1e-14, 0.3 * float(np.percentile(positive, 1))) if positive.size else 1e-14
        ax.semilogy(t, np.maximum(values, floor), lw=1.0, color=color)
        ax.set_ylim(bottom=floor)
        ax.set_ylabel(label)
    ax3.set_xlabel("time [s]")
    for ax in (ax1, ax2, ax3):
        ax.grid(alpha=0.3, which="both")
        if settle_s is not None:
            ax.axvline(settle_s, color="gray", lw=0.8, ls=":")
    fig.suptitle(title)
    return _save(fig, path)


def plot_commands(
    time_s: ArrayLike,
    thrust_n: ArrayLike,
    torque_frd_nm: ArrayLike,
    path: str | Path,
    *,
    thrust_limits_n: tuple[float, float] | None = None,
    torque_limits_nm: tuple[float, float, float] | None = None,
    title: str = "Commands",
) -> Path:
    """Collective thrust and FRD body torques over time, with the actuator limits if given.

    A limit line is drawn only when it lies within 3x the plotted range (a 0.5 N m line
    next to 1e-3 N m torques would flatten them); say the limits in ``title``.

    Args:
        time_s: (N,) [s].
        thrust_n: (N,) collective thrust [N].
        torque_frd_nm: (N, 3) torques about FRD x, y, z [N m].
        thrust_limits_n: (min, max) [N]; torque_limits_nm: symmetric limit per axis [N m].
        path: image file to write.
    """
    t = _series("time_s", time_s, None, None)
    n = t.shape[0]
    thrust = _series("thrust_n", thrust_n, n, None)
    torque = _series("torque_frd_nm", torque_frd_nm, n, 3)
    fig = Figure(figsize=(10, 9), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    axes[0].plot(t, thrust, lw=1.0)
    axes[0].set_ylabel("thrust [N]")
    if thrust_limits_n is not None:
        for v in thrust_limits_n:
            if np.isfinite(v) and (not len(thrust) or abs(v) < 3 * max(np.abs(thrust).max(), 1e-9)):
                axes[0].axhline(v, color="red", lw=0.8, ls=":")
    for i, name in enumerate(("x (roll)", "y (pitch)", "z (yaw)")):
        ax = axes[i + 1]
        ax.plot(t, torque[:, i], lw=1.0)
        ax.set_ylabel(f"torque FRD {name} [N m]", fontsize=9)
        if torque_limits_nm is not None:
            lim = torque_limits_nm[i]
            if not len(torque) or lim < 3 * max(np.abs(torque[:, i]).max(), 1e-12):
                ax.axhline(lim, color="red", lw=0.8, ls=":")
                ax.axhline(-lim, color="red", lw=0.8, ls=":")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title)
    return _save(fig, path)
