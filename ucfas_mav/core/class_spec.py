"""Classes named in logs and configurations: ``"module:QualName"`` strings.

A log records which controller (and which inner controller, diagnostics type or encoder)
produced it as a class spec; replay and configuration round trips import the class back,
but only from the packages a caller allows, so a log file cannot make the reader import
arbitrary code.

Example::

    >>> from ucfas_mav.control.ucfas import UCFASController
    >>> class_spec(UCFASController)
    'ucfas_mav.control.ucfas:UCFASController'
    >>> import_controller_class(class_spec(UCFASController), ("ucfas_mav.control.",), ValueError).__name__
    'UCFASController'
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["MOVED_MODULES", "class_spec", "import_controller_class"]

#: Where the controllers of the flat package layout (logs written before the package had
#: layers name them so) live now: an old log's spec is read through this map.
MOVED_MODULES: dict[str, str] = {
    "ucfas_mav.controller": "ucfas_mav.control.ucfas",
    "ucfas_mav.baselines.cascade": "ucfas_mav.control.cascade",
    "ucfas_mav.baselines.geometric": "ucfas_mav.control.geometric",
}


def class_spec(cls: type) -> str:
    """``"module:QualName"`` of ``cls``."""
    return f"{cls.__module__}:{cls.__qualname__}"


def import_controller_class(
    spec: str, allowed: tuple[str, ...], error: type[Exception], refusal: str = ""
) -> type:
    """The controller class ``spec`` names: a class with ``from_config``, from a module whose
    name starts with one of ``allowed`` (a module of the flat layout: its new name,
    :data:`MOVED_MODULES`).

    Raises:
        error: (the caller's exception type) a malformed spec, a module outside ``allowed``
            (the message ends with ``refusal``, what the caller can do instead), an import
            that fails, or an object that is not a controller class.
    """
    module_name, _, qualname = spec.partition(":")
    if not module_name or not qualname:
        raise error(f"controller class {spec!r} is not of the form 'module:QualName'")
    module_name = MOVED_MODULES.get(module_name, module_name)
    if not module_name.startswith(allowed):
        raise error(f"controller class {spec!r} is outside {', '.join(allowed)}: not imported{refusal}")
    try:
        obj: Any = importlib.import_module(module_name)
        for part in qualname.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise error(f"cannot import controller class {spec!r}: {exc}") from None
    if not isinstance(obj, type) or not callable(getattr(obj, "from_config", None)):
        raise error(f"{spec!r} is not a controller class with from_config()")
    return obj
