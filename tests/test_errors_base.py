"""Every error class the project defines derives from the one base, ``UcfasError``."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import sim_vehicle
import ucfas_mav
from ucfas_mav.core.errors import UcfasError


def _modules():
    for pkg in (ucfas_mav, sim_vehicle):
        for info in pkgutil.walk_packages(pkg.__path__, prefix=pkg.__name__ + "."):
            if info.name.endswith("__main__"):
                continue
            yield importlib.import_module(info.name)


def test_every_project_exception_derives_from_the_base() -> None:
    found, stray = [], []
    for module in _modules():
        for name, obj in vars(module).items():
            if not (inspect.isclass(obj) and issubclass(obj, Exception)) or obj.__module__ != module.__name__:
                continue
            found.append(f"{module.__name__}.{name}")
            if not issubclass(obj, UcfasError):
                stray.append(f"{module.__name__}.{name}")
    assert len(found) >= 15, found
    assert not stray, f"error classes outside the UcfasError hierarchy: {stray}"


def test_value_errors_stay_value_errors() -> None:
    from ucfas_mav.core.params import ParamsError
    from ucfas_mav.mavlink.link import LinkError

    assert issubclass(ParamsError, ValueError) and issubclass(ParamsError, UcfasError)
    assert issubclass(LinkError, RuntimeError)
