"""Membership in the paper's region of exponential attraction R, for stabilisation and tracking.

A start (initial tracking error ``Z0 = (zbar, zbar')``, ``Psi0 = (psibar, psibar')``,
``X0 = (Xbar, Xbar', Xbar'', Xbar''')``, paper model frame: world z up) is in R for a
reference when the designed linear response ``E(t) = e^{Upsilon t} E0`` of every loop,
added to the reference, keeps every constrained quantity inside its bounds for all
``t >= 0`` (:class:`~ucfas_mav.feasibility.bounds.InputBounds`):

* linear in the flat outputs: ``u0 = z'' + g``, ``u0' = z'''``, ``u0'' = z''''`` and
  ``u1 = psi''`` (totals: reference plus error response);
* nonlinear: roll and pitch (from ``X''``, ``u0`` and ``psi``: ``tan(theta) = U``,
  ``tan(phi) = W / sqrt(1 + U^2)`` with ``(U, W)`` the heading-frame ``X'' / u0``), the
  Euler rates, and ``u2 = (phi'', theta'')`` (which take ``X'''`` and ``X''''`` too).

How "for all t >= 0" is decided (not a sampled grid alone):

* A time grid ``t_0 = 0 < ... < t_K`` covers the reference and the error transient
  (``12 / |slowest eigenvalue|``); after ``t_K`` the reference is at rest.
* On each grid interval every linear signal is enclosed: the error part by its values at
  both ends widened by ``h^2/8 sup|e''|``, with ``sup|e''|`` bounded by
  ``sup_tau ||c^T e^{Upsilon tau}|| ||E(t_k)||`` (:meth:`LoopResponse.sup_norm_gain`); the
  reference part by its samples widened by ``h/2`` times its next derivative at the ends
  (1.5x; a finite difference where the reference has no further derivative). The tail
  ``[t_K, inf)`` gets the rest value widened by ``sup_tau ||c^T e^{Upsilon tau}|| ||E(t_K)||``.
* The nonlinear quantities are enclosed by interval arithmetic on those enclosures
  (:mod:`ucfas_mav.feasibility.interval`).
* Tracking (a reference): the error part decays within a few time constants, so once per
  reference a *tail certificate* is computed: for every grid interval and every radius ``rho``
  of a ladder, the reference's enclosure widened by ``rho`` (times each channel's modal gain)
  is evaluated in interval arithmetic. A start whose modal bound keeps every channel's error
  below ``rho`` from a cut ``t_c`` on, where ``rho`` is proven on every interval after ``t_c``,
  is decided on the grid up to ``t_c`` only (about 30x fewer points on the 100 s spiral); the
  others on the whole grid. The verdicts are the whole grid's, except that an interval the
  whole grid leaves unproven after ``t_c`` can be proven by the certificate.
* Tracking, coarse first: up to ``t_c`` the grid follows the reference's step (0.02 s), while
  the error needs only the transient's step (the stabilisation grid's, growing with ``t``). So
  every start is decided first on a *coarse grid* (grid points at most the transient step
  apart: 35 instead of 185 up to 1.8 s on the spiral), each coarse interval enclosing its total
  by the error's enclosure plus the reference's hull over the fine intervals it spans
  (precomputed once per reference). A start left unproven there goes on to the refined
  problem's coarse grid, then to the whole grids (the reference path,
  :meth:`FeasibilityProblem._decide_reference`); a violated one gets the whole grid's first
  witness (time and constraint). Every stage is sound, so no start is unproven that the whole
  grids decide; margins of a start decided on a coarse grid are over its points.
* A value at a grid point outside its bound is a witness: **violated** (with the time).
  Every enclosure inside its bound: **feasible**. Otherwise the start is decided again on
  a grid of half the steps (every interval bisected), up to ``refine`` times (default 1);
  still undecided: **unproven** (counted as outside R: the computed R is an inner
  approximation). With a constant reference
  (stabilisation, the paper's R) the second-order loops' inputs are decided exactly
  by :func:`~ucfas_mav.feasibility.response.extrema_2` instead.

The closed-form extrema are widened outward for rounding (:data:`_EXTREMA_ROUND`, from an error
count, not a machine-checked bound): a start whose extreme lies within it of a bound is unproven,
not decided by the last bits of a float.

What is proven: the error part of every enclosure (closed-form response, rigorous
derivative bound). What is not: the reference's inter-sample variation is bounded from its
derivatives at the samples, which holds for the smooth references here (checked in the
tests against dense sampling) but is not a theorem for an arbitrary reference.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ucfas_mav.core.gains import UCFASGains
from ucfas_mav.core.types import ReferenceSample
from ucfas_mav.feasibility import interval as iv
from ucfas_mav.feasibility.bounds import InputBounds
from ucfas_mav.feasibility.interval import Iv
from ucfas_mav.feasibility.response import LoopResponse, extrema_2

__all__ = [
    "CONSTRAINTS",
    "ERROR_COLUMNS",
    "FEASIBLE",
    "UNPROVEN",
    "VIOLATED",
    "FeasibilityProblem",
    "MembershipResult",
    "Verdict",
]

#: Columns of an initial error E0 (paper model frame, z up): z, yaw, x, y loops.
ERROR_COLUMNS = ("z", "z'", "psi", "psi'", "x", "x'", "x''", "x'''", "y", "y'", "y''", "y'''")
#: Constrained quantities, in the order of :attr:`MembershipResult.constraint`.
CONSTRAINTS = ("u0", "u0'", "u0''", "u1", "u2_phi", "u2_theta", "phi", "theta", "phi'", "theta'", "psi'")
FEASIBLE, VIOLATED, UNPROVEN = 0, 1, 2
_STATUS_NAMES = ("feasible", "violated", "unproven")
_CHUNK_ELEMENTS = 16384
#: Error radii of the tail certificate, in units of each channel's modal gain (:meth:`_channel_scale`).
_RHO_LADDER = np.geomspace(1e-12, 10.0, 27)
#: Candidate cuts, as fractions of the error transient's horizon (12 / |slowest eigenvalue|).
_CUT_FRACTIONS = (1 / 16, 1 / 8, 3 / 16, 1 / 4, 3 / 8, 1 / 2, 3 / 4, 1.0, 1.5, 2.0, 3.0)
#: Outward widening of the second-order loops' closed-form extrema, relative to the modal coefficients'
#: size (2^-44: about 500 units of roundoff, for the few dozen roundings between the start and the extreme).
_EXTREMA_ROUND = 2.0**-44
#: Relative widening of the sum reference + extreme (two roundings, with room).
_ROUND_SUM = 2.0**-51


@dataclass(frozen=True)
class _TailCertificate:
    """Per reference: ``proven[l, i]``: the radius ``_RHO_LADDER[l]`` is proven on every interval from the
    grid point ``cuts[i]`` on; ``margin[i]`` (11,): the reference's own smallest relative margin at the grid
    points from there on."""

    cuts: np.ndarray
    proven: np.ndarray
    margin: np.ndarray


@dataclass(frozen=True)
class MembershipResult:
    """Batched decisions (N starts).

    Attributes:
        status: (N,) FEASIBLE (0: proven in R), VIOLATED (1: a witness), UNPROVEN (2).
        constraint: (N,) index into :data:`CONSTRAINTS` of the first violated (or
            unproven) constraint, -1 when feasible.
        time_s: (N,) time of the witness [s] (start of the unproven interval), nan when feasible.
        margin: (N, 11) smallest margin of each constraint over the grid points, as a
            fraction of its bound (1 = the bound unused, < 0 violated).
    """

    status: np.ndarray
    constraint: np.ndarray
    time_s: np.ndarray
    margin: np.ndarray

    @property
    def feasible(self) -> np.ndarray:
        """(N,) bool: proven inside R."""
        return self.status == FEASIBLE


@dataclass(frozen=True)
class Verdict:
    """One decision in words.

    Attributes:
        status: "feasible", "violated" or "unproven".
        constraint: the constraint's name (:data:`CONSTRAINTS`), or None.
        time_s: when it is violated (or not proven) [s], or None.
        margin: smallest relative margin per constraint name.
    """

    status: str
    constraint: str | None
    time_s: float | None
    margin: dict[str, float]

    @property
    def feasible(self) -> bool:
        """Proven inside R."""
        return self.status == "feasible"

    def message(self) -> str:
        """A sentence for a user."""
        if self.feasible:
            worst = min(self.margin, key=self.margin.get)
            return (f"inside the region of exponential attraction (tightest: {worst}, "
                    f"{self.margin[worst]:.0%} margin)")
        what = "violates" if self.status == "violated" else "cannot be proven to respect"
        return f"the designed response {what} the {self.constraint} bound at t = {self.time_s:.3f} s"


def _sample_fn(reference: object) -> Callable[[float], ReferenceSample]:
    sample = reference.sample  # type: ignore[attr-defined]

    def f(t: float) -> ReferenceSample:
        s = sample(t)
        return s[1] if isinstance(s, tuple) else s

    return f


class FeasibilityProblem:
    """R for one vehicle bound set, gain set and reference; decides batches of starts.

    Args:
        bounds: the input bounds.
        gains: the UC-FAS gain rows.
        gravity_mps2: g [m/s^2].
        reference: a trajectory or flight plan (``sample(t)``, ``duration_s``); None:
            the stabilisation problem at rest (the paper's R), with ``yaw_rad``.
        yaw_rad: rest yaw for the stabilisation problem [rad, NED].
        step_s: grid step over the reference [s].
        grid_factor: first grid step times the fastest eigenvalue's modulus (enclosure width ~ factor^2/8).
        refine: how many times a start left unproven is decided again on a grid of half the steps
            (every interval bisected; enclosure widths a quarter); the depth limit, after which it
            stays unproven.
    """

    def __init__(
        self,
        bounds: InputBounds,
        gains: UCFASGains,
        gravity_mps2: float,
        reference: object | None = None,
        *,
        yaw_rad: float = 0.0,
        step_s: float = 0.02,
        grid_factor: float = 0.15,
        refine: int = 1,
    ) -> None:
        if not (isinstance(refine, int) and refine >= 0):
            raise ValueError(f"refine must be an integer >= 0, got {refine!r}")
        self.bounds = bounds
        self.refine = refine
        self._args = (bounds, gains, gravity_mps2, reference, yaw_rad, step_s, grid_factor)
        self._finer: FeasibilityProblem | None = None
        self.gains = gains
        self.g = float(gravity_mps2)
        self.loops = {
            "z": LoopResponse.of(gains.z),
            "psi": LoopResponse.of(gains.yaw),
            "x": LoopResponse.of(gains.x),
            "y": LoopResponse.of(gains.y),
        }
        slow = min(float(np.min(np.abs(lp.eigenvalues.real))) for lp in self.loops.values())
        fast = max(float(np.max(np.abs(lp.eigenvalues))) for lp in self.loops.values())
        t_err = 12.0 / slow
        self.constant_reference = reference is None
        duration = 0.0 if reference is None else float(reference.duration_s)  # type: ignore[attr-defined]
        # transient grid: step h(t) = h0 exp(|slowest| t / 2) (the error's second derivative decays like
        # exp(-|slowest| t), so the enclosure width h^2/8 |e''| stays about constant), then the
        # reference's step
        h0 = grid_factor / fast
        trans = [0.0]
        while trans[-1] < t_err:
            trans.append(trans[-1] + min(h0 * math.exp(0.5 * slow * trans[-1]), step_s if duration > trans[-1]
                                         else math.inf))
        trans = np.array(trans)
        uni = np.arange(0.0, duration + step_s, step_s) if duration > 0 else np.zeros(1)
        uni = np.append(uni[uni < duration], duration) if duration > 0 else uni
        times = np.unique(np.concatenate([trans, uni]))
        # keep steps near the start at most the transient's and the reference's step
        self.times_s = times
        self.steps_s = np.diff(times)
        k = times.size
        # --- reference channels (model frame), at the grid points: value and next derivative
        sample = (lambda t: ReferenceSample(t, (0.0, 0.0, 0.0), yaw_rad=yaw_rad)) if reference is None else \
            _sample_fn(reference)
        rows = np.empty((k, 17))
        for i, t in enumerate(times.tolist()):
            s = sample(t)
            rows[i] = (-s.acceleration_ned_mps2[2], -s.jerk_ned_mps3[2], -s.snap_ned_mps4[2],
                       -s.yaw_rad, -s.yaw_rate_radps, -s.yaw_accel_radps2,
                       s.acceleration_ned_mps2[0], s.jerk_ned_mps3[0], s.snap_ned_mps4[0],
                       -s.acceleration_ned_mps2[1], -s.jerk_ned_mps3[1], -s.snap_ned_mps4[1],
                       0.0, 0.0, 0.0, 0.0, 0.0)
        # channel order: z'', z''', z'''', psi, psi', psi'', x'', x''', x'''', y'', y''', y''''
        self._ref = rows[:, :12]
        d = np.empty((k, 12))
        d[:, [0, 1, 3, 4, 6, 7, 9, 10]] = rows[:, [1, 2, 4, 5, 7, 8, 10, 11]]
        fd = np.zeros((k, 12))
        if k > 1:
            fd_core = np.diff(self._ref, axis=0) / self.steps_s[:, None]
            fd[:-1] = np.abs(fd_core)
            fd[1:] = np.maximum(fd[1:], np.abs(fd_core))
        for j in (2, 5, 8, 11):  # no further analytic derivative: finite differences
            d[:, j] = fd[:, j]
        dabs = np.abs(d)
        self._ref_margin = 1.5 * 0.5 * self.steps_s[:, None] * np.maximum(dabs[:-1], dabs[1:])
        # --- error functionals and their transition rows at the grid points
        # signal -> (loop, derivative order)
        self._signals = (("z", 2), ("z", 3), ("z", 4), ("psi", 0), ("psi", 1), ("psi", 2),
                         ("x", 2), ("x", 3), ("x", 4), ("y", 2), ("y", 3), ("y", 4))
        h_max = float(self.steps_s.max()) if k > 1 else 0.0
        self._phi = {name: lp.transition(times) for name, lp in self.loops.items()}
        self._c = []
        self._kappa2 = np.zeros(12)
        self._kappa_inf = np.zeros(12)
        for name, order in self._signals:
            self._c.append(self.loops[name].functional(order))
        self._rows = [np.einsum("i,kij->kj", c, self._phi[name])
                      for c, (name, _) in zip(self._c, self._signals)]
        # modal bounds (diagonalisable loops): with xi = V^-1 E, |c^T e^{Upsilon tau} E(t_k)| <=
        # sum_i |c^T v_i| |xi_i(0)| e^{Re(lambda_i) (t_k + tau)}
        #   <= sum_i |c^T v_i| |xi_i(0)| e^{Re(lambda_i) t_k}
        self._modal = {}
        for name, lp in self.loops.items():
            lam, vec = np.linalg.eig(lp.upsilon.astype(complex))
            if np.linalg.cond(vec) < 1e8:
                self._modal[name] = (np.linalg.inv(vec), vec, np.exp(np.outer(times, lam.real)))
        self._wmodal = []  # per signal: (4th-derivative bound rows (K, m), tail row (m,)) or None
        self._rows23 = []  # per signal: rows of its 2nd and 3rd derivative at the grid points
        self._w0: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # modal signals: (|c^T v_i|, decay (K, m))
        for j, (name, order) in enumerate(self._signals):
            lp = self.loops[name]
            phi = self._phi[name]
            self._rows23.append(tuple(np.einsum("i,kij->kj", lp.functional(order + d), phi) for d in (2, 3)))
            if name in self._modal:
                _, vec, decay = self._modal[name]
                w4 = np.abs(lp.functional(order + 4) @ vec)
                w0 = np.abs(self._c[j] @ vec)
                self._wmodal.append((decay * w4, decay[-1] * w0))
                self._w0[j] = (w0, decay)
            else:  # defective (repeated eigenvalues): norm bounds from a dense sampling
                self._wmodal.append(None)
                t_slow = 12.0 / float(np.min(np.abs(lp.eigenvalues.real)))
                self._kappa2[j] = lp.sup_norm_gain(lp.functional(order + 4), h_max, 257) if h_max > 0 else 0.0
                self._kappa_inf[j] = lp.sup_norm_gain(self._c[j], t_slow, 4001)
        # second-order loops' modal data for the exact decision (constant reference)
        self._kind = {}
        for name in ("z", "psi"):
            lam = np.sort_complex(self.loops[name].eigenvalues)
            if abs(lam[0].imag) > 1e-12:
                kind = "complex"
            elif abs(lam[0] - lam[1]) <= 1e-9 * max(1.0, abs(lam[0])):
                kind = "repeated"
            else:
                kind = "real"
            self._kind[name] = (kind, lam)
        b = bounds
        self._lo = np.array([b.u0_min_mps2, -b.u0_dot_max_mps3, -b.u0_ddot_max_mps4, -b.u1_max_radps2,
                             -b.u2_max_radps2[0], -b.u2_max_radps2[1], -b.tilt_max_rad, -b.tilt_max_rad,
                             -b.euler_rate_max_radps, -b.euler_rate_max_radps, -b.euler_rate_max_radps])
        self._hi = np.array([b.u0_max_mps2, b.u0_dot_max_mps3, b.u0_ddot_max_mps4, b.u1_max_radps2,
                             b.u2_max_radps2[0], b.u2_max_radps2[1], b.tilt_max_rad, b.tilt_max_rad,
                             b.euler_rate_max_radps, b.euler_rate_max_radps, b.euler_rate_max_radps])
        self._tail: _TailCertificate | None = None  # built on the first decision (tracking only)
        self._coarse = None if duration <= 0 else self._coarse_grid(h0, slow, 3.0 * t_err)
        if self._coarse is not None:
            # the reference's hull on every coarse interval: the union of its fine intervals' enclosures
            ci = self._coarse
            r = self._ref
            lo_f = (np.minimum(r[:-1], r[1:]) - self._ref_margin)[:ci[-1]]
            hi_f = (np.maximum(r[:-1], r[1:]) + self._ref_margin)[:ci[-1]]
            self._coarse_ref = (np.minimum.reduceat(lo_f, ci[:-1], axis=0),
                                np.maximum.reduceat(hi_f, ci[:-1], axis=0))
            h_coarse = float(np.diff(self.times_s[ci]).max())
            self._kappa2_coarse = np.array([
                0.0 if self._wmodal[j] is not None else
                self.loops[name].sup_norm_gain(self.loops[name].functional(order + 4), h_coarse, 257)
                for j, (name, order) in enumerate(self._signals)])

    def _coarse_grid(self, h0: float, slow: float, horizon_s: float) -> np.ndarray:
        """Grid indices, from 0 to the first past ``horizon_s``, at most the transient step
        ``h0 exp(|slowest| t / 2)`` apart (the stabilisation grid's spacing; at least one grid step)."""
        times = self.times_s
        out = [0]
        while out[-1] < times.size - 1 and times[out[-1]] < horizon_s:
            t = times[out[-1]]
            step = h0 * math.exp(0.5 * slow * t) * (1.0 + 1e-12)
            j = int(np.searchsorted(times, t + step, side="right")) - 1
            out.append(max(j, out[-1] + 1))
        return np.array(out)

    # ---------------------------------------------------------------------------------
    def _nonlinear(self, s: list) -> list:
        """Roll, pitch, Euler rates and u2 from the 12 channel values (points or Iv)."""
        zdd, zddd, zdddd, psi, psid, psidd, xdd, xddd, xdddd, ydd, yddd, ydddd = s
        g = self.g
        u0 = zdd + g
        u0d, u0dd = zddd, zdddd
        c, sn = iv.cos(psi), iv.sin(psi)
        cd = -(sn * psid)
        sd = c * psid
        psid2 = iv.sqr(psid)
        cdd = -(c * psid2) - sn * psidd
        sdd = -(sn * psid2) + c * psidd
        p0 = xdd * c + ydd * sn
        p1 = xddd * c + xdd * cd + yddd * sn + ydd * sd
        p2 = xdddd * c + 2.0 * (xddd * cd) + xdd * cdd + ydddd * sn + 2.0 * (yddd * sd) + ydd * sdd
        q0 = xdd * sn - ydd * c
        q1 = xddd * sn + xdd * sd - yddd * c - ydd * cd
        q2 = xdddd * sn + 2.0 * (xddd * sd) + xdd * sdd - ydddd * c - 2.0 * (yddd * cd) - ydd * cdd
        inv_u0 = 1.0 / u0
        uu0 = p0 * inv_u0
        uu1 = (p1 - uu0 * u0d) * inv_u0
        uu2 = (p2 - 2.0 * (uu1 * u0d) - uu0 * u0dd) * inv_u0
        ww0 = q0 * inv_u0
        ww1 = (q1 - ww0 * u0d) * inv_u0
        ww2 = (q2 - 2.0 * (ww1 * u0d) - ww0 * u0dd) * inv_u0
        den_u = 1.0 + iv.sqr(uu0)
        theta = iv.atan(uu0)
        thetad = uu1 / den_u
        thetadd = (uu2 - 2.0 * (uu0 * iv.sqr(uu1)) / den_u) / den_u
        sq = iv.sqrt(den_u)
        sq1 = uu0 * uu1 / sq
        sq2 = (iv.sqr(uu1) + uu0 * uu2 - iv.sqr(sq1)) / sq
        v0 = ww0 / sq
        v1 = (ww1 - v0 * sq1) / sq
        v2 = (ww2 - 2.0 * (v1 * sq1) - v0 * sq2) / sq
        den_v = 1.0 + iv.sqr(v0)
        phi = iv.atan(v0)
        phid = v1 / den_v
        phidd = (v2 - 2.0 * (v0 * iv.sqr(v1)) / den_v) / den_v
        return [u0, u0d, u0dd, psidd, phidd, thetadd, phi, theta, phid, thetad, psid]

    def decide(self, e0: np.ndarray) -> MembershipResult:
        """Decide a batch of starts ``e0`` (N, 12), columns :data:`ERROR_COLUMNS` (model frame).

        Stages, each on the starts the ones before left unproven: at rest, this grid then each refined
        grid (``refine`` times bisected); tracking, first the coarse grid of each (:meth:`_decide` with
        ``coarse``), then the whole grid of each. Every stage is sound, so a start is unproven only where the
        whole grids (:meth:`_decide_reference`) leave it unproven too.
        """
        e0 = self._checked(e0)
        kinds = (False,) if self.constant_reference else (True, False)
        status = np.full(e0.shape[0], UNPROVEN)
        out = [status, np.full(e0.shape[0], -1), np.full(e0.shape[0], np.nan),
               np.empty((e0.shape[0], len(CONSTRAINTS)))]
        open_ = np.arange(e0.shape[0])
        for coarse in kinds:
            for depth in range(self.refine + 1):
                if open_.size == 0:
                    break
                part = self._refined(depth)._stage(e0[open_], coarse)
                for arr, f in zip(out, ("status", "constraint", "time_s", "margin")):
                    arr[open_] = getattr(part, f)
                open_ = open_[part.status == UNPROVEN]
        return MembershipResult(*out)

    def _decide_reference(self, e0: np.ndarray) -> MembershipResult:
        """:meth:`decide` on the whole grids alone (no coarse stage): this grid, then the refined ones."""
        e0 = self._checked(e0)
        res = self._stage(e0, False)
        open_ = np.nonzero(res.status == UNPROVEN)[0]
        if self.refine == 0 or open_.size == 0:
            return res
        sub = self._refined(1)._decide_reference(e0[open_])
        out = [np.array(getattr(res, f)) for f in ("status", "constraint", "time_s", "margin")]
        for arr, f in zip(out, ("status", "constraint", "time_s", "margin")):
            arr[open_] = getattr(sub, f)
        return MembershipResult(*out)

    @staticmethod
    def _checked(e0: np.ndarray) -> np.ndarray:
        e0 = np.atleast_2d(np.asarray(e0, dtype=float))
        if e0.ndim != 2 or e0.shape[1] != 12:
            raise ValueError(f"initial errors must have 12 columns {ERROR_COLUMNS}, got shape {e0.shape}")
        if not np.all(np.isfinite(e0)):
            raise ValueError("initial errors must be finite")
        return e0

    def _refined(self, depth: int) -> FeasibilityProblem:
        """The problem on this grid bisected ``depth`` times (built once, on first use)."""
        if depth == 0:
            return self
        if self._finer is None:
            bounds, gains, g, reference, yaw, step, factor = self._args
            self._finer = FeasibilityProblem(bounds, gains, g, reference, yaw_rad=yaw, step_s=0.5 * step,
                                             grid_factor=0.5 * factor, refine=self.refine - 1)
        return self._finer._refined(depth - 1)

    def _stage(self, e0: np.ndarray, coarse: bool) -> MembershipResult:
        """Decide on this problem's own grid (no refinement): the whole grid, or (tracking) the coarse one.

        Tracking: each start up to its certified cut (:meth:`_cuts`); a violated start gets the whole
        grid's first witness (:meth:`_first_witness`), so its verdict is the whole grid's.
        """
        if self.constant_reference:
            return self._decide_chunked(e0, None)
        res = self._decide_fine(e0, coarse=coarse)
        bad = np.nonzero(res.status == VIOLATED)[0]
        if coarse and bad.size:
            res.constraint[bad], res.time_s[bad] = self._first_witness(e0[bad], res.constraint[bad],
                                                                       res.time_s[bad])
        return res

    def _decide_fine(self, e0: np.ndarray, coarse: bool = False) -> MembershipResult:
        """Tracking: decide every start up to its certified cut (:meth:`_cuts`), on the whole grid or
        (``coarse``) on the coarse grid; a start without a cut on the whole grid."""
        if self._tail is None:
            self._tail = self._tail_certificate()
        cut = self._cuts(e0)
        n = e0.shape[0]
        status = np.empty(n, dtype=int)
        constraint = np.empty(n, dtype=int)
        time_s = np.empty(n)
        margin = np.empty((n, len(CONSTRAINTS)))
        for c in np.unique(cut).tolist():
            idx = np.nonzero(cut == c)[0]
            part = self._decide_chunked(e0[idx], None if c < 0 else c, coarse=coarse and c >= 0)
            status[idx], constraint[idx], time_s[idx], margin[idx] = (
                part.status, part.constraint, part.time_s, part.margin)
        return MembershipResult(status, constraint, time_s, margin)

    def _decide_chunked(self, e0: np.ndarray, cut: int | None, coarse: bool = False) -> MembershipResult:
        # chunks whose (N, K) arrays stay in cache: about 3x faster than one big batch here
        kp = self.times_s.size if cut is None else cut + 1
        if coarse:
            kp = int(np.searchsorted(self._coarse, cut)) + 1
        chunk = max(1, _CHUNK_ELEMENTS // kp)
        if e0.shape[0] <= chunk:
            return self._decide(e0, cut, coarse)
        parts = [self._decide(e0[i:i + chunk], cut, coarse) for i in range(0, e0.shape[0], chunk)]
        return MembershipResult(*(np.concatenate([getattr(p, f) for p in parts])
                                  for f in ("status", "constraint", "time_s", "margin")))

    def _first_witness(self, e0: np.ndarray, constraint: np.ndarray, time_s: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Violated starts with a witness at ``time_s``: the whole grid's first witness (constraint, time)
        at or before it, from the totals at the grid points alone (the witness found stands where the
        grid's own rounding does not reproduce it)."""
        kw = int(np.searchsorted(self.times_s, float(time_s.max()))) + 1
        blocks = {"z": e0[:, 0:2], "psi": e0[:, 2:4], "x": e0[:, 4:8], "y": e0[:, 8:12]}
        pts = [blocks[name] @ self._rows[j][:kw].T + self._ref[:kw, j]
               for j, (name, _) in enumerate(self._signals)]
        with np.errstate(all="ignore"):
            pv = self._nonlinear(pts)
        viol = np.stack([~((pv[c] >= self._lo[c]) & (pv[c] <= self._hi[c])) for c in range(len(CONSTRAINTS))],
                        axis=1)  # (N, 11, K)
        viol &= (self.times_s[:kw] <= time_s[:, None])[:, None, :]
        any_v = viol.any(axis=1)
        has = any_v.any(axis=1)
        first = np.argmax(any_v, axis=1)
        rows = np.arange(e0.shape[0])
        c_first = np.argmax(viol[rows, :, first], axis=1)
        return np.where(has, c_first, constraint), np.where(has, self.times_s[first], time_s)

    def _tail_certificate(self) -> _TailCertificate:
        """Once per reference: the error every grid interval tolerates, for deciding only a transient.

        The error part of the response decays within a few time constants; after that the totals are the
        reference plus a tiny error. For every grid interval (and the rest ``[t_K, inf)`` as the last
        one), and every radius ``rho`` of :data:`_RHO_LADDER`, the 12 channels are enclosed by the
        reference's hull on the interval (widened by its inter-sample margin, as in :meth:`_decide`)
        widened by ``rho``, and the 11 constrained quantities evaluated in interval arithmetic. A start
        whose error stays below ``rho`` in every channel from the grid point ``t_c`` on (modal bound)
        needs no further work after ``t_c`` when the level ``rho`` is proven on every interval from
        ``c`` on: its totals there lie in the proven boxes.
        """
        k = self.times_s.size
        ladder = _RHO_LADDER[:, None]
        r = self._ref
        lo_r = np.vstack([np.minimum(r[:-1], r[1:]) - self._ref_margin, r[-1:]])  # (K, 12)
        hi_r = np.vstack([np.maximum(r[:-1], r[1:]) + self._ref_margin, r[-1:]])
        scale = self._channel_scale()
        ivs = [Iv.hull(lo_r[None, :, j] - ladder * scale[j], hi_r[None, :, j] + ladder * scale[j])
               for j in range(12)]
        with np.errstate(all="ignore"):
            out = self._nonlinear(ivs)
            pts = self._nonlinear([r[:, j] for j in range(12)])
        nc = len(CONSTRAINTS)
        ok = np.ones((_RHO_LADDER.size, k), dtype=bool)
        marg = np.ones((k, nc))
        for c in range(nc):
            enc = out[c]
            lo, hi = np.broadcast_to(enc.lo, ok.shape), np.broadcast_to(enc.hi, ok.shape)
            ok &= (lo >= self._lo[c]) & (hi <= self._hi[c])  # NaN: not proven
            half = 0.5 * (self._hi[c] - self._lo[c])
            if math.isfinite(half):
                m = 1.0 - np.abs(pts[c] - 0.5 * (self._hi[c] + self._lo[c])) / half
                marg[:, c] = np.where(np.isnan(m), -np.inf, m)
        # from grid point c on: the level proven on every interval, the reference's smallest margin
        ok_from = np.flip(np.logical_and.accumulate(np.flip(ok, axis=1), axis=1), axis=1)
        marg_from = np.flip(np.minimum.accumulate(np.flip(marg, axis=0), axis=0), axis=0)
        t_err = 12.0 / min(float(np.min(np.abs(lp.eigenvalues.real))) for lp in self.loops.values())
        # candidate cuts: the first coarse point from each fraction on (the coarse decision stops at one)
        ci = self._coarse
        cuts = np.unique(ci[np.minimum(np.searchsorted(self.times_s[ci], t_err * np.array(_CUT_FRACTIONS)),
                                       ci.size - 1)])
        cuts = cuts[(cuts > 0) & (cuts < k - 1)]
        return _TailCertificate(cuts, ok_from[:, cuts], marg_from[cuts])

    def _channel_scale(self) -> np.ndarray:
        """(12,) the tail boxes' radius per channel per unit ``rho``: each channel's gain from the modal
        coordinates (``max_i |c^T v_i|``; the norm gain for a defective loop), so that one ``rho`` fits the
        way the error actually spreads over a loop's derivatives."""
        out = np.empty(12)
        for j in range(12):
            out[j] = float(self._w0[j][0].max()) if j in self._w0 else float(self._kappa_inf[j])
        return np.maximum(out, 1e-300)

    def _cuts(self, e0: np.ndarray) -> np.ndarray:
        """(N,) per start: the earliest certified cut (a grid index; -1: none, decide the whole grid)."""
        tail = self._tail
        n = e0.shape[0]
        cuts = tail.cuts
        if cuts.size == 0:
            return np.full(n, -1)
        blocks = {"z": e0[:, 0:2], "psi": e0[:, 2:4], "x": e0[:, 4:8], "y": e0[:, 8:12]}
        xi0 = {name: np.abs(blk @ self._modal[name][0].T)
               for name, blk in blocks.items() if name in self._modal}
        scale = self._channel_scale()
        eps = np.zeros((n, cuts.size))  # sup over t >= t_c of every channel's error part, over its scale
        for j, (name, _) in enumerate(self._signals):
            if j in self._w0:
                w0, decay = self._w0[j]
                e = xi0[name] @ (decay[cuts] * w0).T
            else:
                st = np.einsum("kij,nj->nki", self._phi[name][cuts], blocks[name])
                e = self._kappa_inf[j] * np.sqrt(np.einsum("nki,nki->nk", st, st))
            np.maximum(eps, e / scale[j], out=eps)
        level = np.searchsorted(_RHO_LADDER, eps)  # the smallest ladder radius >= eps
        valid = np.zeros((n, cuts.size), dtype=bool)
        inside = level < _RHO_LADDER.size
        cols = np.broadcast_to(np.arange(cuts.size), level.shape)
        valid[inside] = tail.proven[level[inside], cols[inside]]
        has = valid.any(axis=1)
        first = np.argmax(valid, axis=1)
        return np.where(has, cuts[first], -1)

    def _decide(self, e0: np.ndarray, cut: int | None = None, coarse: bool = False) -> MembershipResult:
        """Decide on the grid points ``0..cut`` (all, with the rest ``[t_K, inf)``, when ``cut`` is None).

        With a cut (from :meth:`_cuts`), the intervals after ``t_cut`` are certified by the tail
        certificate, which also gives the reference's margin there. ``coarse`` (tracking, with a cut):
        on the coarse grid's points up to the cut instead, each interval's total enclosed by the error's
        enclosure plus the reference's hull over the fine intervals it spans.
        """
        n = e0.shape[0]
        kp = self.times_s.size if cut is None else cut + 1
        sel = slice(0, kp)
        if coarse:
            sel = self._coarse[:int(np.searchsorted(self._coarse, cut)) + 1]
            kp = sel.size
        times = self.times_s[sel]
        steps = np.diff(times)
        kappa2 = self._kappa2_coarse if coarse else self._kappa2
        blocks = {"z": e0[:, 0:2], "psi": e0[:, 2:4], "x": e0[:, 4:8], "y": e0[:, 8:12]}
        norms = {}
        xi0 = {}
        for name, blk in blocks.items():
            if name in self._modal:
                xi0[name] = np.abs(blk @ self._modal[name][0].T)
            else:
                st = np.einsum("kij,nj->nki", self._phi[name][sel], blk)
                norms[name] = np.sqrt(np.einsum("nki,nki->nk", st, st))
        pts = []
        ivs = []
        hh8 = 0.125 * steps * steps
        half_h = 0.5 * steps
        for j, (name, _) in enumerate(self._signals):
            blk_e = blocks[name] @ self._rows[j][sel].T  # (N, K)
            r = self._ref[sel, j]
            tot = blk_e + r
            pts.append(tot)
            wm = self._wmodal[j]
            if wm is not None:
                bound4 = xi0[name] @ wm[0][sel].T  # sup |e^(4)| over each interval (from its start), (N, K)
                tail = xi0[name] @ wm[1]
            else:
                nrm = norms[name]
                bound4 = kappa2[j] * nrm
                tail = self._kappa_inf[j] * nrm[:, -1]
            # sup|f| on [a, b] <= max(|f(a)|, |f(b)|) + (b - a)/2 sup|f'|, twice: sup |e''| per interval
            r2, r3 = self._rows23[j]
            d3 = np.abs(blocks[name] @ r3[sel].T)
            d2 = np.abs(blocks[name] @ r2[sel].T)
            s3 = np.maximum(d3[:, :-1], d3[:, 1:]) + half_h * bound4[:, :-1]
            bound2 = np.maximum(d2[:, :-1], d2[:, 1:]) + half_h * s3
            if coarse:  # error enclosure + the reference's hull (both contain their part on the interval)
                w = bound2 * hh8
                lo = np.minimum(blk_e[:, :-1], blk_e[:, 1:]) - w + self._coarse_ref[0][:kp - 1, j]
                hi = np.maximum(blk_e[:, :-1], blk_e[:, 1:]) + w + self._coarse_ref[1][:kp - 1, j]
            else:
                w = bound2 * hh8 + self._ref_margin[:kp - 1, j]
                lo = np.minimum(tot[:, :-1], tot[:, 1:]) - w
                hi = np.maximum(tot[:, :-1], tot[:, 1:]) + w
            if cut is None:
                lo = np.concatenate([lo, (r[-1] - tail)[:, None]], axis=1)
                hi = np.concatenate([hi, (r[-1] + tail)[:, None]], axis=1)
            else:  # after t_cut: certified; the cut's own point stands in (checked as a point anyway)
                lo = np.concatenate([lo, tot[:, -1:]], axis=1)
                hi = np.concatenate([hi, tot[:, -1:]], axis=1)
            ivs.append(Iv.hull(lo, hi))
        with np.errstate(all="ignore"):
            pv = self._nonlinear(pts)
            iv_out = self._nonlinear(ivs)
        nc = len(CONSTRAINTS)
        k = kp
        viol = np.zeros((n, nc, k), dtype=bool)
        unproven = np.zeros((n, nc, k), dtype=bool)
        margin = np.empty((n, nc))
        lo_b, hi_b = self._lo, self._hi
        for c in range(nc):
            v = pv[c]
            viol[:, c, :] = ~((v >= lo_b[c]) & (v <= hi_b[c]))  # NaN counts as a violation
            enc = iv_out[c]
            unproven[:, c, :] = ~((enc.lo >= lo_b[c]) & (enc.hi <= hi_b[c]))
            half = 0.5 * (hi_b[c] - lo_b[c]) if math.isfinite(hi_b[c] - lo_b[c]) else math.inf
            mid = 0.5 * (hi_b[c] + lo_b[c]) if math.isfinite(half) else 0.0
            with np.errstate(invalid="ignore"):
                m = 1.0 - np.abs(v - mid) / half if math.isfinite(half) else np.ones_like(v)
            margin[:, c] = np.where(np.isnan(m), -np.inf, m).min(axis=1)
        if self.constant_reference:
            self._exact_linear(blocks, viol, unproven, margin)
        if cut is not None:  # after the cut the error is below the certified radius: the reference's margin
            np.minimum(margin, self._tail.margin[int(np.searchsorted(self._tail.cuts, cut))], out=margin)
        any_v = viol.any(axis=1)  # (N, K)
        any_u = unproven.any(axis=1)
        status = np.full(n, FEASIBLE)
        constraint = np.full(n, -1)
        time_s = np.full(n, np.nan)
        has_v = any_v.any(axis=1)
        first_v = np.argmax(any_v, axis=1)
        idx = np.nonzero(has_v)[0]
        status[idx] = VIOLATED
        time_s[idx] = times[first_v[idx]]
        constraint[idx] = np.argmax(viol[idx, :, first_v[idx]], axis=1)
        has_u = ~has_v & any_u.any(axis=1)
        first_u = np.argmax(any_u, axis=1)
        idx = np.nonzero(has_u)[0]
        status[idx] = UNPROVEN
        time_s[idx] = times[first_u[idx]]
        constraint[idx] = np.argmax(unproven[idx, :, first_u[idx]], axis=1)
        return MembershipResult(status, constraint, time_s, margin)

    def _exact_linear(self, blocks: dict, viol: np.ndarray, unproven: np.ndarray, margin: np.ndarray) -> None:
        """Constant reference: u0, u0', u0'', u1 decided exactly over t >= 0 (closed-form extrema)."""
        # (constraint index, loop, derivative order, reference value)
        chans = ((0, "z", 2, self.g), (1, "z", 3, 0.0), (2, "z", 4, 0.0), (3, "psi", 2, 0.0))
        for c, name, order, ref in chans:
            lp = self.loops[name]
            kind, lam = self._kind[name]
            blk = blocks[name]
            y0 = blk @ lp.functional(order)
            y1 = blk @ lp.functional(order + 1)
            if kind == "real":
                l1, l2 = lam[0].real, lam[1].real
                alpha = (y1 - l2 * y0) / (l1 - l2)
                beta = y0 - alpha
            elif kind == "repeated":
                alpha, beta = y0, y1 - lam[0].real * y0
            else:
                s, w = lam[0].real, abs(lam[0].imag)
                alpha, beta = y0, (y1 - s * y0) / w
            sup, inf = extrema_2(lam, alpha, beta, kind)
            # rounding: the coefficients, the critical time and the candidates carry a few dozen roundings of
            # magnitude |alpha| + |beta| (|beta| / |l| for the repeated kind's t e^{lt}); widened outward by
            # _EXTREMA_ROUND of that, and the sum with the reference by _ROUND_SUM, a start whose extreme lies
            # that close to a bound is neither proven nor violated
            size = np.abs(alpha) + np.abs(beta) / (abs(lam[0].real) if kind == "repeated" else 1.0)
            err_hi = _EXTREMA_ROUND * size + _ROUND_SUM * (abs(ref) + np.abs(sup))
            err_lo = _EXTREMA_ROUND * size + _ROUND_SUM * (abs(ref) + np.abs(inf))
            ok = (ref + sup + err_hi <= self._hi[c]) & (ref + inf - err_lo >= self._lo[c])
            bad = (ref + sup - err_hi > self._hi[c]) | (ref + inf + err_lo < self._lo[c])
            unproven[:, c, :] = False
            viol[:, c, :] = False
            unproven[~ok & ~bad, c, 0] = True
            viol[bad, c, 0] = True  # a violation somewhere in t >= 0 (time from the grid below)
            if bad.any():
                # the witness time: first grid point where the sampled response crosses, else t = 0
                e = blk[bad] @ self._rows[[0, 1, 2, 5][c]].T + ref
                out = (e > self._hi[c]) | (e < self._lo[c])
                viol[bad, c, 0] = False
                first = np.where(out.any(axis=1), np.argmax(out, axis=1), 0)
                viol[np.nonzero(bad)[0], c, first] = True
            half = 0.5 * (self._hi[c] - self._lo[c])
            if math.isfinite(half):
                mid = 0.5 * (self._hi[c] + self._lo[c])
                margin[:, c] = 1.0 - np.maximum(np.abs(ref + sup - mid), np.abs(ref + inf - mid)) / half

    def verdict(self, e0: np.ndarray) -> Verdict:
        """One start (12,) decided, in words."""
        res = self.decide(np.asarray(e0, dtype=float).reshape(1, 12))
        st = int(res.status[0])
        c = int(res.constraint[0])
        return Verdict(
            _STATUS_NAMES[st],
            None if c < 0 else CONSTRAINTS[c],
            None if st == FEASIBLE else float(res.time_s[0]),
            {name: float(res.margin[0, i]) for i, name in enumerate(CONSTRAINTS)},
        )


def error_of_state(controller: object, state: object, reference: ReferenceSample) -> np.ndarray:
    """The start ``E0`` (12,) (:data:`ERROR_COLUMNS`, model frame) of a vehicle state and a reference sample.

    ``X''`` and ``X'''`` come from the model at the controller's own ``u0, u0'`` (its
    diagnostics), as the closed loop has them; ``controller`` is a
    :class:`~ucfas_mav.control.ucfas.UCFASController` (it is reset and called once).
    """
    from ucfas_mav.core.kinematics import euler_rates

    controller.reset()  # type: ignore[attr-defined]
    out = controller.compute(state, reference)  # type: ignore[attr-defined]
    d = out.diagnostics
    px, py, pz = state.position_ned_m  # type: ignore[attr-defined]
    vx, vy, vz = state.velocity_ned_mps  # type: ignore[attr-defined]
    roll, pitch, yaw = state.euler_rad  # type: ignore[attr-defined]
    p, q, r = state.rates_frd_radps  # type: ignore[attr-defined]
    rx, ry, rz = reference.position_ned_m
    rvx, rvy, rvz = reference.velocity_ned_mps
    rax, ray, _ = reference.acceleration_ned_mps2
    rjx, rjy, _ = reference.jerk_ned_mps3
    _, _, psid_m = euler_rates(roll, -pitch, (p, -q, -r), "zyx")
    epsi = math.remainder(-yaw + reference.yaw_rad, 2.0 * math.pi)
    xdd, ydd = d.accel_model_mps2
    xddd, yddd = d.jerk_model_mps3
    return np.array([rz - pz, rvz - vz, epsi, psid_m + reference.yaw_rate_radps,
                     px - rx, vx - rvx, xdd - rax, xddd - rjx,
                     ry - py, rvy - vy, ydd + ray, yddd + rjy])
