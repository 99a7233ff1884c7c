"""Reading a TOML file, with every way it can fail as one line naming the file.

Every TOML input of the project (vehicle parameters, gains, vehicle configs, sweep
specs, scenarios) is read here, so a missing file, a directory, binary content, an
unreadable file and bad TOML say the same thing everywhere; each caller names its own
exception type and what the file should have been.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = ["read_toml"]


def read_toml(
    path: str | Path, error: type[Exception], what: str, *, table: str | None = None
) -> dict[str, Any]:
    """The parsed file; ``table``: if the file has that table, the table's content instead.

    Args:
        path: the file.
        error: the exception type to raise (called with one message string).
        what: what the file should be, for the messages (e.g. ``"parameter file"``).
        table: a top-level table that wraps the content, when present (e.g. ``"vehicle"``).

    Raises:
        error: ``no such <what>: <path>``, ``<path> is a directory, not a <what>``,
            ``<path>: not a UTF-8 text file``, ``<path>: cannot read: <reason>`` or
            ``<path>: not valid TOML: <reason>``.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise error(f"no such {what}: {p}") from exc
    except IsADirectoryError as exc:
        raise error(f"{p} is a directory, not a {what}") from exc
    except UnicodeDecodeError as exc:
        raise error(f"{p}: not a UTF-8 text file") from exc
    except OSError as exc:
        raise error(f"{p}: cannot read: {exc.strerror or exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{p}: not valid TOML: {exc}") from exc
    if table is not None and isinstance(data.get(table), dict):
        data = data[table]
    return data
