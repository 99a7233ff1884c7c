"""Strict-JSON trees for reports (``--json`` outputs): JSON has no NaN or infinity.

The log's own reversible encoding of non-finite floats lives with the log format
(:func:`ucfas_mav.log.schemas.json_safe`); this one is for summaries a person or a script
reads, where "no value" is ``null``.
"""

from __future__ import annotations

import math


def strict_json(value: object) -> object:
    """A copy of ``value`` for strict JSON: dicts (keys as str), lists for tuples, None for
    non-finite floats, plain scalars kept (numpy scalars as Python ones), str() of anything else."""
    if isinstance(value, dict):
        return {str(k): strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, (bool, int, str)):
        return value
    item = getattr(value, "item", None)  # numpy scalars
    if callable(item) and getattr(value, "shape", None) == ():
        return strict_json(item())
    return str(value)
