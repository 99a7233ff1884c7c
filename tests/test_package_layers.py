"""The package's layers, as each subpackage's docstring states them, checked on every import.

An import is allowed when its target lies in one of the importing layer's allowed prefixes.
Function-level (lazy) imports count too: a layer that may not depend on another may not
reach it later either.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: layer -> the module prefixes it may import (itself included).
ALLOWED: dict[str, tuple[str, ...]] = {
    "ucfas_mav.core": ("ucfas_mav.core",),
    "ucfas_mav.control": ("ucfas_mav.core", "ucfas_mav.control"),
    "ucfas_mav.reference": ("ucfas_mav.core", "ucfas_mav.reference"),
    "ucfas_mav.mavlink": ("ucfas_mav.core", "ucfas_mav.mavlink"),
    "ucfas_mav.log": ("ucfas_mav.core", "ucfas_mav.mavlink", "ucfas_mav.log"),
    "ucfas_mav.flight": (
        "ucfas_mav.core", "ucfas_mav.control", "ucfas_mav.reference", "ucfas_mav.mavlink", "ucfas_mav.log",
        "ucfas_mav.flight",
    ),
    "ucfas_mav.analysis": (
        "ucfas_mav.core", "ucfas_mav.reference", "ucfas_mav.mavlink", "ucfas_mav.log", "ucfas_mav.analysis",
    ),
    "ucfas_mav.feasibility": (
        "ucfas_mav.core", "ucfas_mav.control", "ucfas_mav.reference", "ucfas_mav.simulation",
        "ucfas_mav.feasibility",
    ),
    # The bundled vehicle: the shared vocabulary, the PX4-style cascade it flies its own
    # manoeuvres with, the MAVLink layer and the recorder; never the bridge, the analysis
    # or the UC-FAS controller.
    "sim_vehicle": (
        "ucfas_mav.core", "ucfas_mav.control.px4_cascade", "ucfas_mav.mavlink", "ucfas_mav.log",
        "sim_vehicle",
    ),
}
#: Only these top-level modules of ucfas_mav may start or configure the bundled vehicle.
MAY_IMPORT_SIM_VEHICLE = ("ucfas_mav.bench", "ucfas_mav.commands")


def _module(path: Path, root: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> list[tuple[int, str, tuple[str, ...]]]:
    """(line, imported module, the names that import may also mean as submodules)."""
    out: list[tuple[int, str, tuple[str, ...]]] = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, ()) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module, tuple(f"{node.module}.{a.name}" for a in node.names)))
    return [o for o in out if o[1].split(".")[0] in ("ucfas_mav", "sim_vehicle")]


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def _violations(root: Path = REPO) -> list[str]:
    bad = []
    files = sorted([*root.glob("ucfas_mav/**/*.py"), *root.glob("sim_vehicle/**/*.py")])
    for path in files:
        mod = _module(path, root)
        layer = next((k for k in sorted(ALLOWED, key=len, reverse=True) if _within(mod, k)), None)
        for line, name, submodules in _imports(path):
            where = f"{path.relative_to(root)}:{line}: {mod} imports {name}"
            if name == "ucfas_mav":
                continue  # the package's version and lazy public names
            if layer is not None:
                ok = any(_within(name, p) for p in ALLOWED[layer]) or (
                    submodules and all(any(_within(s, p) for p in ALLOWED[layer]) for s in submodules)
                )
                if not ok:
                    bad.append(where)
            elif _within(name, "sim_vehicle") and not any(_within(mod, p) for p in MAY_IMPORT_SIM_VEHICLE):
                bad.append(where)
    return bad


def test_every_import_respects_the_layers() -> None:
    bad = _violations()
    assert not bad, "imports across the layers' rules:\n" + "\n".join(bad)


def test_every_layer_states_its_rule_in_its_docstring() -> None:
    for layer in ALLOWED:
        if not layer.startswith("ucfas_mav."):
            continue
        init = REPO / Path(*layer.split(".")) / "__init__.py"
        doc = ast.get_docstring(ast.parse(init.read_text())) or ""
        assert "Import rule" in doc, f"{init} does not state its import rule"


def test_the_checker_finds_wrong_arrows(tmp_path: Path) -> None:
    """On a small tree with one allowed and three wrong imports, exactly the wrong ones are reported."""
    files = {
        "ucfas_mav/core/a.py": "import math\nfrom ucfas_mav.core import b\n",
        "ucfas_mav/core/b.py": "def f():\n    from ucfas_mav.log import recorder\n",
        "ucfas_mav/mavlink/link.py": "from ucfas_mav.log.format import Direction\n",
        "ucfas_mav/simulation.py": "import sim_vehicle.config\n",
        "ucfas_mav/commands/fly.py": "from sim_vehicle.config import VehicleConfig\n",
        "sim_vehicle/server.py": (
            "from ucfas_mav.control import px4_cascade\nfrom ucfas_mav.control.ucfas import X\n"
        ),
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    bad = _violations(tmp_path)
    assert sorted(b.split(": ", 1)[1] for b in bad) == sorted([
        "ucfas_mav.core.b imports ucfas_mav.log",
        "ucfas_mav.mavlink.link imports ucfas_mav.log.format",
        "ucfas_mav.simulation imports sim_vehicle.config",
        "sim_vehicle.server imports ucfas_mav.control.ucfas",
    ])


#: mcap's public modules (its documented reading and writing API and record types).
MCAP_PUBLIC = ("mcap.reader", "mcap.writer", "mcap.records", "mcap.summary", "mcap.exceptions")
#: The one module allowed mcap's internals (the recorder's fast message path).
MCAP_INTERNALS_ALLOWED = "ucfas_mav/log/_mcap_sink.py"


def _mcap_imports(root: Path = REPO) -> list[str]:
    """Imports of mcap modules other than its public ones, outside the one module allowed them."""
    bad = []
    for path in sorted([*root.glob("ucfas_mav/**/*.py"), *root.glob("sim_vehicle/**/*.py")]):
        rel = path.relative_to(root).as_posix()
        if rel == MCAP_INTERNALS_ALLOWED:
            continue
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module] if node.module != "mcap" else [f"mcap.{a.name}" for a in node.names]
            for name in names:
                if _within(name, "mcap") and not any(_within(name, p) for p in MCAP_PUBLIC):
                    bad.append(f"{rel}:{node.lineno}: imports {name}")
    return bad


def test_mcap_internals_only_in_the_sink() -> None:
    """Record framing, opcodes and chunk parsing are ucfas_mav.log.scan's own; mcap's
    internals (its stream reader, data streams, opcodes) stay in _mcap_sink."""
    bad = _mcap_imports()
    assert not bad, "mcap internals outside " + MCAP_INTERNALS_ALLOWED + ":\n" + "\n".join(bad)


def test_the_mcap_checker_finds_internals(tmp_path: Path) -> None:
    files = {
        "ucfas_mav/log/reader.py": (
            "from mcap.reader import SeekingReader\nfrom mcap.stream_reader import breakup_chunk\n"
        ),
        "ucfas_mav/log/tools.py": "import mcap.opcode\nfrom mcap import data_stream, records\n",
        "ucfas_mav/log/_mcap_sink.py": "from mcap.opcode import Opcode\n",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    assert sorted(b.split(": ", 1)[1] for b in _mcap_imports(tmp_path)) == [
        "imports mcap.data_stream", "imports mcap.opcode", "imports mcap.stream_reader",
    ]
