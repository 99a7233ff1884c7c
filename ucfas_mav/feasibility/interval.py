"""Interval arithmetic on numpy arrays, for provable enclosures of the nonlinear inputs.

``Iv(mid, rad)`` holds elementwise intervals ``[mid - rad, mid + rad]`` (midpoint-radius
form: a product costs three multiplications, not four and the min/max of four). Every
operation returns an interval that contains every value the operation takes on its
operand boxes, rounding included: every result's radius is widened by ``2^-50`` times
``|mid| + rad`` (outward rounding in midpoint-radius form: it covers the few roundings of
one operation's midpoint and radius, each at most half an ulp, and the at most one-ulp
error of numpy's ``sqrt``, ``arctan``, ``sin``, ``cos``). The same formulas run on plain
arrays (points) and on :class:`Iv` through :func:`sin`, :func:`cos`, :func:`atan`,
:func:`sqrt`, :func:`sqr`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Iv", "atan", "cos", "sin", "sqr", "sqrt"]

#: Relative widening per operation (2^-50: 8 units of roundoff of a double).
_ROUND = 2.0**-50


def _out(mid: np.ndarray, rad: np.ndarray) -> Iv:
    """The interval ``mid +- rad`` widened outward for the roundings that made ``mid`` and ``rad``."""
    out = np.abs(mid)
    out += rad
    out *= _ROUND
    out += rad
    return Iv(mid, out)


class Iv:
    """Elementwise interval ``[mid - rad, mid + rad]`` (numpy arrays of one shape, ``rad >= 0``)."""

    __slots__ = ("mid", "rad")
    __array_priority__ = 100  # ndarray op Iv -> Iv's reflected operator

    def __init__(self, mid: np.ndarray, rad: np.ndarray) -> None:
        self.mid = mid
        self.rad = rad

    @classmethod
    def hull(cls, lo: np.ndarray, hi: np.ndarray) -> Iv:
        """The interval ``[lo, hi]`` (widened for the rounding of its midpoint and radius)."""
        return _out(0.5 * (lo + hi), 0.5 * (hi - lo))

    @property
    def lo(self) -> np.ndarray:
        return self.mid - self.rad

    @property
    def hi(self) -> np.ndarray:
        return self.mid + self.rad

    def __add__(self, o: object) -> Iv:
        if isinstance(o, Iv):
            return _out(self.mid + o.mid, self.rad + o.rad)
        return _out(self.mid + o, self.rad)

    __radd__ = __add__

    def __neg__(self) -> Iv:
        return Iv(-self.mid, self.rad)

    def __sub__(self, o: object) -> Iv:
        if isinstance(o, Iv):
            return _out(self.mid - o.mid, self.rad + o.rad)
        return _out(self.mid - o, self.rad)

    def __rsub__(self, o: object) -> Iv:
        return _out(o - self.mid, self.rad)

    def __mul__(self, o: object) -> Iv:
        if isinstance(o, Iv):
            # (m1 + d1)(m2 + d2) = m1 m2 + m1 d2 + d1 m2 + d1 d2, |d_i| <= r_i
            rad = np.abs(o.mid)
            rad += o.rad
            rad *= self.rad
            rad += np.abs(self.mid) * o.rad
            return _out(self.mid * o.mid, rad)
        return _out(self.mid * o, self.rad * np.abs(o))

    __rmul__ = __mul__

    def recip(self) -> Iv:
        """1 / x; the whole line where the interval contains 0."""
        lo, hi = self.lo, self.hi
        ok = (lo > 0) | (hi < 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            a, b = 1.0 / hi, 1.0 / lo
        return _out(np.where(ok, 0.5 * (a + b), 0.0), np.where(ok, 0.5 * np.abs(b - a), np.inf))

    def __truediv__(self, o: object) -> Iv:
        if isinstance(o, Iv):
            return self * o.recip()
        return self * (1.0 / o)

    def __rtruediv__(self, o: object) -> Iv:
        return self.recip() * o


def sqr(x):
    """x^2."""
    if isinstance(x, Iv):
        am = np.abs(x.mid)
        hi = (am + x.rad) ** 2
        lo = np.where(am > x.rad, (am - x.rad) ** 2, 0.0)
        return Iv.hull(lo, hi)
    return x * x


def sqrt(x):
    """sqrt(x) for x >= 0 (monotone)."""
    if isinstance(x, Iv):
        return Iv.hull(np.sqrt(np.maximum(x.lo, 0.0)), np.sqrt(np.maximum(x.hi, 0.0)))
    return np.sqrt(x)


def atan(x):
    """arctan (monotone)."""
    if isinstance(x, Iv):
        return Iv.hull(np.arctan(x.lo), np.arctan(x.hi))
    return np.arctan(x)


def cos(x):
    """cos: |cos(m + d) - cos(m)| <= min(2, |sin m| r + r^2 / 2), and |cos| <= 1."""
    if isinstance(x, Iv):
        c = np.cos(x.mid)
        rad = np.minimum(np.abs(np.sin(x.mid)) * x.rad + 0.5 * x.rad * x.rad, 2.0)
        return _out(c, rad + _ROUND)
    return np.cos(x)


def sin(x):
    """sin: |sin(m + d) - sin(m)| <= min(2, |cos m| r + r^2 / 2)."""
    if isinstance(x, Iv):
        s = np.sin(x.mid)
        rad = np.minimum(np.abs(np.cos(x.mid)) * x.rad + 0.5 * x.rad * x.rad, 2.0)
        return _out(s, rad + _ROUND)
    return np.sin(x)
