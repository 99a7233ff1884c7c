"""Feasibility sets and regions of exponential attraction of the constrained UC-FAS.

* :mod:`.bounds`: the paper's constant input bounds (U0, U1, U2, tightened (b1), (b2))
  derived from the vehicle.
* :mod:`.response`: closed-form responses ``e^{Upsilon t} E0`` and their exact extrema.
* :mod:`.membership`: is a start (and a reference) inside R? Batched, provable.

Imports only ``ucfas_mav.core``, ``ucfas_mav.control`` and ``ucfas_mav.reference``.
"""

from ucfas_mav.feasibility.bounds import BoundsError, InputBounds, derive_bounds
from ucfas_mav.feasibility.membership import (
    CONSTRAINTS,
    ERROR_COLUMNS,
    FeasibilityProblem,
    MembershipResult,
    Verdict,
)

__all__ = [
    "CONSTRAINTS",
    "ERROR_COLUMNS",
    "BoundsError",
    "FeasibilityProblem",
    "InputBounds",
    "MembershipResult",
    "Verdict",
    "derive_bounds",
]
