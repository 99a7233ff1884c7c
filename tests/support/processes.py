"""Memory and children of running processes, from Linux ``/proc`` (memory-slope test, soak benchmark)."""

from __future__ import annotations

from pathlib import Path


def rss_bytes(pid: int | None) -> int | None:
    """Resident set size of ``pid`` [bytes]; None when unknown or gone."""
    if pid is None:
        return None
    try:
        with open(f"/proc/{pid}/status") as f:
            return next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmRSS:"))
    except (OSError, StopIteration):
        return None


def vehicle_pid(parent: int) -> int | None:
    """The bundled vehicle: the child of ``parent`` (``ucfas-mav fly``) that runs ``sim_vehicle``."""
    try:
        children = Path(f"/proc/{parent}/task/{parent}/children").read_text().split()
    except OSError:
        return None
    for c in children:
        try:
            if b"sim_vehicle" in Path(f"/proc/{c}/cmdline").read_bytes():
                return int(c)
        except OSError:
            continue
    return None
