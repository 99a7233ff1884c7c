"""Regions of exponential attraction: 2-D slices, volume estimates per subsystem, plots.

The paper's R is a set of starts in 12 dimensions (z and yaw: 2 each, X: 8). A slice fixes
every error but two (at zero by default) and decides a grid of the two
(:func:`slice_2d`); the volume of ``R`` inside a box of one subsystem's errors (the
others at zero) is estimated by seeded Monte Carlo with its standard error
(:func:`volume_estimate`). Decisions are :meth:`FeasibilityProblem.decide` (proven
inside, violated, unproven); only proven starts count as inside.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ucfas_mav.feasibility.membership import ERROR_COLUMNS, FEASIBLE, FeasibilityProblem

__all__ = ["SUBSYSTEMS", "RegionSlice", "VolumeEstimate", "plot_slices", "slice_2d", "volume_estimate"]

#: Columns of each subsystem's errors in an E0 row.
SUBSYSTEMS = {"z": (0, 1), "psi": (2, 3), "x": (4, 5, 6, 7), "y": (8, 9, 10, 11), "X": tuple(range(4, 12))}


@dataclass(frozen=True)
class RegionSlice:
    """A decided 2-D grid: ``status[j, i]`` of the start with ``axes`` = ``(u[i], v[j])``."""

    axes: tuple[int, int]
    u: np.ndarray
    v: np.ndarray
    status: np.ndarray

    @property
    def inside_fraction(self) -> float:
        return float(np.mean(self.status == FEASIBLE))


@dataclass(frozen=True)
class VolumeEstimate:
    """Volume of R inside a box of one subsystem's errors (units: product of the columns' units).

    Attributes:
        subsystem: "z", "psi", "x", "y" or "X".
        fraction, fraction_se: share of the box proven inside R and its standard error.
        box_volume: the box's volume; volume = fraction x box_volume.
        samples: Monte-Carlo draws.
    """

    subsystem: str
    fraction: float
    fraction_se: float
    box_volume: float
    samples: int

    @property
    def volume(self) -> float:
        return self.fraction * self.box_volume


def slice_2d(
    problem: FeasibilityProblem,
    axes: tuple[int, int],
    u_range: tuple[float, float],
    v_range: tuple[float, float],
    n: int = 81,
    base: np.ndarray | None = None,
) -> RegionSlice:
    """Decide an ``n x n`` grid of starts varying columns ``axes`` (others at ``base``, default 0)."""
    u = np.linspace(*u_range, n)
    v = np.linspace(*v_range, n)
    uu, vv = np.meshgrid(u, v)
    e0 = np.tile(np.zeros(12) if base is None else np.asarray(base, dtype=float), (uu.size, 1))
    e0[:, axes[0]] = uu.ravel()
    e0[:, axes[1]] = vv.ravel()
    return RegionSlice(axes, u, v, problem.decide(e0).status.reshape(uu.shape))


def volume_estimate(
    problem: FeasibilityProblem,
    subsystem: str,
    half_widths: Sequence[float],
    samples: int = 20_000,
    seed: int = 0,
) -> VolumeEstimate:
    """Monte-Carlo volume of R in the box ``|e_k| <= half_widths[k]`` of one subsystem (others 0)."""
    cols = SUBSYSTEMS[subsystem]
    hw = np.asarray(half_widths, dtype=float)
    if hw.shape != (len(cols),) or np.any(hw <= 0):
        raise ValueError(f"{subsystem} needs {len(cols)} positive half widths, got {half_widths!r}")
    rng = np.random.default_rng(seed)
    e0 = np.zeros((samples, 12))
    e0[:, cols] = rng.uniform(-1.0, 1.0, size=(samples, len(cols))) * hw
    inside = problem.decide(e0).status == FEASIBLE
    f = float(inside.mean())
    return VolumeEstimate(
        subsystem, f, math.sqrt(max(f * (1 - f), 1e-300) / samples), float(np.prod(2.0 * hw)), samples
    )


def plot_slices(slices: Sequence[tuple[str, RegionSlice]], path: str | Path, title: str = "") -> Path:
    """One panel per slice: proven inside R (green), violated (red), unproven (grey); a small PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    cmap = ListedColormap(["#4caf50", "#e57373", "#bdbdbd"])
    fig, axs = plt.subplots(1, len(slices), figsize=(3.2 * len(slices), 3.0), dpi=80, squeeze=False)
    for ax, (label, sl) in zip(axs[0], slices):
        ax.pcolormesh(sl.u, sl.v, sl.status, cmap=cmap, vmin=0, vmax=2, shading="auto")
        ax.set_xlabel(f"{ERROR_COLUMNS[sl.axes[0]]} error")
        ax.set_ylabel(f"{ERROR_COLUMNS[sl.axes[1]]} error")
        ax.set_title(f"{label} ({sl.inside_fraction:.0%} in R)", fontsize=8)
        ax.tick_params(labelsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p)
    plt.close(fig)
    return p
