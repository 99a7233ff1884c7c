"""Figures of the README's feasibility section: the paper's gains' RoEA on the paper's vehicle and on the
bundled one, and the RoEA-against-speed trade-off. ``python docs/roea_figures.py`` rewrites docs/*.png and
prints the numbers quoted in the README."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from ucfas_mav.core.gains import UCFASGains
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.feasibility.bounds import derive_bounds
from ucfas_mav.feasibility.design import tradeoff
from ucfas_mav.feasibility.membership import FeasibilityProblem
from ucfas_mav.feasibility.roea import plot_slices, slice_2d, volume_estimate
from ucfas_mav.feasibility.sweep import BUNDLED_VEHICLE

HERE = Path(__file__).resolve().parent
BOXES = {"z": [3.0, 6.0], "psi": [3.0, 6.0], "x": [2.0, 4.0, 10.0, 40.0]}


def main() -> None:
    # the bundled vehicle's small yaw torque (0.098 N m) leaves little budget at 3 rad/s: 1.5 rad/s there
    for name, params, rate in (("paper", VehicleParams.paper(), 3.0), ("bundled", BUNDLED_VEHICLE, 1.5)):
        b = derive_bounds(params, tilt_max_rad=math.radians(35.0), euler_rate_max_radps=rate)
        prob = FeasibilityProblem(b, UCFASGains.paper(), params.gravity_mps2)
        slices = [
            ("R_z", slice_2d(prob, (0, 1), (-3, 3), (-6, 6))),
            ("R_psi", slice_2d(prob, (2, 3), (-3, 3), (-6, 6))),
            ("R_X: x, x'", slice_2d(prob, (4, 5), (-2, 2), (-4, 4))),
            ("R_X: x, y", slice_2d(prob, (4, 8), (-2, 2), (-2, 2))),
        ]
        plot_slices(
            slices,
            HERE / f"roea_{name}.png",
            f"{name} vehicle, paper gains: u0 in [{b.u0_min_mps2:.2f}, {b.u0_max_mps2:.1f}] m/s^2, "
            f"|u1| <= {b.u1_max_radps2:.0f}, |u2| <= {b.u2_max_radps2[0]:.0f} rad/s^2, "
            f"35 deg, {rate:g} rad/s",
        )
        vols = {k: volume_estimate(prob, k, hw, 20000) for k, hw in BOXES.items()}
        print(name, b.to_dict())
        for k, v in vols.items():
            print(
                f"  R_{k}: {v.fraction:.3f} +- {v.fraction_se:.3f} of the box {BOXES[k]} "
                f"(volume {v.volume:.3g})"
            )
    b = derive_bounds(BUNDLED_VEHICLE, tilt_max_rad=math.radians(35.0), euler_rate_max_radps=1.5)
    scales = [0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0]
    pts = tradeoff(b, 9.8, scales, BOXES, samples=4000)
    fig, ax = plt.subplots(figsize=(5.0, 3.2), dpi=80)
    for k in BOXES:
        ax.plot([p.slowest_rate_per_s for p in pts], [p.fractions[k] for p in pts], "o-", label=f"R_{k}")
    ax.set_xlabel("slowest closed-loop pole [1/s] (pole scale x paper's)")
    ax.set_ylabel("share of the box in R")
    ax.set_title("bundled vehicle: region of attraction against speed", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(HERE / "roea_tradeoff.png")
    for p in pts:
        print(
            f"  scale {p.scale}: slowest pole {p.slowest_rate_per_s} 1/s, shares "
            + ", ".join(f"{k} {v:.3f}" for k, v in p.fractions.items())
        )


if __name__ == "__main__":
    main()
