"""``--trajectory-options JSON|@FILE.json``, shared by ``ucfas-mav fly`` and ``ucfas-mav simulate``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

HELP = (
    "options of the trajectory as a JSON object (or @FILE.json), e.g. '{\"radius_m\": 2}'; "
    "minsnap needs waypoints_ned_m and segment_times_s or average_speed_mps, e.g. "
    "'{\"waypoints_ned_m\": [[0,0,-2],[3,0,-2],[3,3,-3]], \"average_speed_mps\": 1}'"
)


def parse_trajectory_options(text: str | None) -> dict[str, Any]:
    """The options object of ``--trajectory-options`` (``{}`` for None).

    Raises:
        ValueError: unreadable file, invalid JSON, or not a JSON object (the message says which).
    """
    if text is None:
        return {}
    source = "--trajectory-options"
    if text.startswith("@"):
        source = text[1:]
        try:
            text = Path(source).read_text()
        except UnicodeDecodeError:
            raise ValueError(f"cannot read trajectory options {source}: not a UTF-8 text file") from None
        except OSError as exc:
            raise ValueError(f"cannot read trajectory options {source}: {exc.strerror or exc}") from None
    try:
        opts = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{source}: not valid JSON: {exc}") from None
    if not isinstance(opts, dict):
        raise ValueError(f"{source}: expected a JSON object of trajectory options")
    return opts
