"""A scripted synthetic run, recorded to MCAP, with every analysis number known in closed form.

``write_synthetic_log(path, spec)`` records the run with the real recorder
(:class:`ucfas_mav.log.recorder.Recorder`: real pymavlink frames, real StepRecords) and the
other analysis tests check ``ucfas-mav analyze`` against the numbers :class:`SynthSpec`
promises. The benchmark builds its large log with it too.
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")


from support.synthetic_log import (
    SynthSpec,
    write_synthetic_log,
)

T0_NS = 1_765_000_000_000_000_000  # host wall time of the first step [ns since epoch]

# PX4 custom modes (main << 16 | sub << 24)
PX4_POSCTL = 3 << 16
PX4_OFFBOARD = 6 << 16
PX4_AUTO_LOITER = (4 << 16) | (3 << 24)
PX4_AUTO_LAND = (4 << 16) | (6 << 24)
def test_synthetic_log_has_the_scripted_content(tmp_path: Path) -> None:
    """The generator writes what it promises: one step per period, frames decoded per topic."""
    from mcap.reader import make_reader

    spec = SynthSpec(preflight_s=0.4, takeoff_s=0.4, track_s=0.4, hold_s=0.4, land_s=0.4,
                     missed=(), near_miss=(), seq_skips={}, other_seq_skips={})
    path = tmp_path / "s.mcap"
    write_synthetic_log(path, spec)
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _, channel, _ in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        meta: dict[str, dict[str, str]] = {}
        for m in reader.iter_metadata():  # records of a name merge in file order
            meta.setdefault(m.name, {}).update(m.metadata)
    n = spec.steps
    assert n == 500
    assert counts["/ucfas/step"] == n
    assert counts["/mavlink/rx/ATTITUDE"] == n
    assert counts["/mavlink/rx/LOCAL_POSITION_NED"] == n
    assert counts["/mavlink/tx/SET_ACTUATOR_CONTROL_TARGET"] == n
    assert counts["/mavlink/rx/HEARTBEAT"] == 2 * 2  # vehicle and camera at 0 s and 1 s
    assert counts["/mavlink/raw"] == 3 * n + 3 * 2
    assert meta["run"]["rate_hz"] == "250.0"
