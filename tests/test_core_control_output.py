"""``control_output``: the controller's fast builder gives the objects the constructors give."""

from __future__ import annotations

import dataclasses
import pickle

import pytest

from ucfas_mav.core.types import Command, ControlOutput, Limit, control_output


def test_same_objects_as_the_constructors() -> None:
    diag = {"u0": 9.81}
    fast = control_output(12.5, (0.1, -0.2, 0.03), Limit.THRUST_HIGH | Limit.TORQUE_Y, diag)
    slow = ControlOutput(Command(12.5, (0.1, -0.2, 0.03)), Limit.THRUST_HIGH | Limit.TORQUE_Y, diag)
    assert fast == slow and repr(fast) == repr(slow)
    assert type(fast) is ControlOutput and type(fast.command) is Command
    assert fast.diagnostics is diag
    assert hash(control_output(1.0, (0.0, 0.0, 0.0), Limit.NONE, None)) == hash(
        ControlOutput(Command(1.0, (0.0, 0.0, 0.0)), Limit.NONE, None)
    )
    assert pickle.loads(pickle.dumps(fast)) == slow
    assert dataclasses.replace(fast, limits=Limit.NONE) == ControlOutput(slow.command, Limit.NONE, diag)


def test_still_frozen() -> None:
    out = control_output(1.0, (0.0, 0.0, 0.0), Limit.NONE, None)
    with pytest.raises(dataclasses.FrozenInstanceError):
        out.limits = Limit.THRUST_LOW  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        out.command.thrust_n = 2.0  # type: ignore[misc]
