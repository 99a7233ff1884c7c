"""Brute force for the feasibility tests: the linear closed loop stepped densely, attitude from the
thrust direction and every derivative by finite differences (independent of the closed forms)."""

from __future__ import annotations

import numpy as np
import scipy.linalg

from ucfas_mav.feasibility.membership import FeasibilityProblem

G = 9.8
DT = 5e-4


def brute(problem: FeasibilityProblem, e0s: np.ndarray, reference, horizon_s: float) -> np.ndarray:
    """(N, 11, T) constrained quantities along the linear closed loop, stepped densely (DT).

    Each loop is advanced by its one-step transition matrix (exact for the linear ODE); the
    attitude comes from the thrust direction and every derivative from finite differences.
    """
    e0s = np.atleast_2d(e0s)
    t = np.arange(0.0, horizon_s, DT)
    outs = {}
    for name, sl in (("z", slice(0, 2)), ("psi", slice(2, 4)), ("x", slice(4, 8)), ("y", slice(8, 12))):
        lp = problem.loops[name]
        step = scipy.linalg.expm(lp.upsilon * DT).T
        traj = np.empty((t.size, e0s.shape[0], lp.order))
        cur = e0s[:, sl].copy()
        for k in range(t.size):
            traj[k] = cur
            cur = cur @ step
        outs[name] = traj
    a0, a1 = problem.gains.z
    zdd = -(outs["z"] @ np.array([a0, a1]))  # (T, N)
    ref = np.zeros((4, t.size))
    if reference is not None:
        for i, ti in enumerate(t):
            s = reference.sample(ti)
            ref[:, i] = (-s.acceleration_ned_mps2[2], -s.yaw_rad, s.acceleration_ned_mps2[0],
                         -s.acceleration_ned_mps2[1])
    u0 = G + zdd + ref[0][:, None]
    psi = outs["psi"][:, :, 0] + ref[1][:, None]
    xdd = outs["x"][:, :, 2] + ref[2][:, None]
    ydd = outs["y"][:, :, 2] + ref[3][:, None]
    # thrust direction (model frame, z up) and Z-Y-X roll/pitch for yaw psi
    nrm = np.sqrt(xdd**2 + ydd**2 + u0**2)
    bx, by, bz = xdd / nrm, ydd / nrm, u0 / nrm
    c, s = np.cos(psi), np.sin(psi)
    theta = np.arctan2(bx * c + by * s, bz)
    phi = np.arcsin(bx * s - by * c)

    def d(v):
        return np.gradient(v, DT, axis=0, edge_order=2)

    phid, thetad, psid = d(phi), d(theta), d(psi)
    q = np.stack([u0, d(u0), d(d(u0)), d(psid), d(phid), d(thetad), phi, theta, phid, thetad, psid])
    return np.transpose(q, (2, 0, 1))


def brute_violation(problem, quantities, slack=0.0):
    """(N, 11) bool: a constraint outside its bounds (widened by ``slack`` of the bound, < 0 narrows)."""
    lo, hi = problem._lo[:, None], problem._hi[:, None]
    lo = lo - slack * np.abs(lo)
    hi = hi + slack * np.abs(hi)
    return ((quantities < lo) | (quantities > hi)).any(axis=-1)
