"""Interval arithmetic on numpy arrays, for provable enclosures of the nonlinear inputs.

``Iv(mid, rad)`` holds elementwise intervals ``[mid - rad, mid + rad]`` (midpoint-radius
form: a product costs three multiplications, not four and the min/max of four). Every
operation returns an interval that contains every value the operation takes on its
operand boxes, up to floating-point rounding of the bounds (no outward rounding: far
below the margins the membership test works with). The same formulas run on plain
arrays (points) and on :class:`Iv` through :func:`sin`, :func:`cos`, :func:`atan`,
:func:`sqrt`, :func:`sqr`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Iv", "atan", "cos", "sin", "sqr", "sqrt"]


class Iv:
    """Elementwise interval ``[mid - rad, mid + rad]`` (numpy arrays of one shape, ``rad >= 0``)."""

    __slots__ = ("mid", "rad")
    __array_priority__ = 100  # ndarray op Iv -> Iv's reflected operator

    def __init__(self, mid: np.ndarray, rad: np.ndarray) -> None:
        self.mid = mid
        self.rad = rad

    @classmethod
    def hull(cls, lo: np.ndarray, hi: np.ndarray) -> Iv:
        """The interval ``[lo, hi]``."""
        return cls(0.5 * (lo + hi), 0.5 * (hi - lo))

    @property
    def lo(self) -> np.ndarray:
        return self.mid - self.rad

    @property
    def hi(self) -> np.ndarray:
        return self.mid + self.rad

    def __add__(self, o: object) -> Iv:
        if isinstance(o, Iv):
            return Iv(self.mid + o.mid, self.rad + o.rad)
        return Iv(self.mid + o, self.rad)

    __radd__ = __add__

    def __neg__(self) -> Iv:
        return Iv(-self.mid, self.rad)

    def __sub__(self, o: object) -> Iv:
        if isinstance(o, Iv):
            return Iv(self.mid - o.mid, self.rad + o.rad)
        return Iv(self.mid - o, self.rad)

    def __rsub__(self, o: object) -> Iv:
        return Iv(o - self.mid, self.rad)

    def __mul__(self, o: object) -> Iv:
        if isinstance(o, Iv):
            # (m1 + d1)(m2 + d2) = m1 m2 + m1 d2 + d1 m2 + d1 d2, |d_i| <= r_i
            return Iv(self.mid * o.mid, np.abs(self.mid) * o.rad + self.rad * (np.abs(o.mid) + o.rad))
        return Iv(self.mid * o, self.rad * np.abs(o))

    __rmul__ = __mul__

    def recip(self) -> Iv:
        """1 / x; the whole line where the interval contains 0."""
        lo, hi = self.lo, self.hi
        ok = (lo > 0) | (hi < 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            a, b = 1.0 / hi, 1.0 / lo
        return Iv(np.where(ok, 0.5 * (a + b), 0.0), np.where(ok, 0.5 * np.abs(b - a), np.inf))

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
        return Iv(c, rad)
    return np.cos(x)


def sin(x):
    """sin: |sin(m + d) - sin(m)| <= min(2, |cos m| r + r^2 / 2)."""
    if isinstance(x, Iv):
        s = np.sin(x.mid)
        rad = np.minimum(np.abs(np.cos(x.mid)) * x.rad + 0.5 * x.rad * x.rad, 2.0)
        return Iv(s, rad)
    return np.sin(x)
