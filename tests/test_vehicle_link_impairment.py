"""The lossy-link model: statistics of loss, duplication and reordering for a seed, delay and
order, reproducibility, option parsing; then the vehicle behind it over real UDP."""

from __future__ import annotations

import math
import socket
import struct
import subprocess
import time

import pytest
from conftest import PYTHON, REPO

from sim_vehicle.link_impairment import (
    REORDER_MAX_HOLD_US,
    ImpairedQueue,
    ImpairmentError,
    ImpairmentSpec,
    LinkImpairment,
    impairment_from_options,
)
from sim_vehicle.mavlink_io import mavlink2

N = 20_000


def _run(spec: ImpairmentSpec, n: int = N, seed: int = 1, spacing_us: int = 1000) -> list[tuple[int, int]]:
    """Push n datagrams (their index) every spacing_us; return (delivery time, index) in order."""
    q = ImpairedQueue(spec, seed, "down")
    out: list[tuple[int, int]] = []
    t = 0
    for k in range(n):
        t = k * spacing_us
        q.push(t, k)
        out += [(t, item) for _, item in q.pop_due(t)]
    t += 10 * REORDER_MAX_HOLD_US
    out += [(t, item) for _, item in q.pop_due(t)]
    return out


def _binomial_ok(count: int, n: int, p: float) -> bool:
    """count within 5 standard deviations of n p."""
    return abs(count - n * p) <= 5 * math.sqrt(n * p * (1 - p)) + 1


def test_a_perfect_link_is_inactive_and_passes_everything_at_once() -> None:
    assert not LinkImpairment().active and not ImpairmentSpec().active
    out = _run(ImpairmentSpec(), n=100)
    assert out == [(k * 1000, k) for k in range(100)]


def test_loss_rate_matches_its_probability() -> None:
    out = _run(ImpairmentSpec(loss=0.05))
    lost = N - len(out)
    assert _binomial_ok(lost, N, 0.05), lost
    idx = [k for _, k in out]
    assert idx == sorted(idx) and len(set(idx)) == len(idx)  # loss alone: no copies, in order


def test_duplication_rate_matches_its_probability() -> None:
    out = _run(ImpairmentSpec(duplicate=0.2))
    extra = len(out) - N
    assert _binomial_ok(extra, N, 0.2), extra
    assert {k for _, k in out} == set(range(N))


def test_reordering_delivers_a_held_datagram_right_after_the_next_one() -> None:
    out = _run(ImpairmentSpec(reorder=0.1))
    idx = [k for _, k in out]
    assert sorted(idx) == list(range(N))
    swaps = [i for i in range(1, len(idx)) if idx[i] < idx[i - 1]]
    # A held datagram k comes right after k + 1; it is never held twice in a row.
    assert all(idx[i] == idx[i - 1] - 1 for i in swaps)
    # Held with p, but not while one is already held: rate p / (1 + p).
    assert _binomial_ok(len(swaps), N, 0.1 / 1.1), len(swaps)


def test_latency_and_jitter_delay_in_order_within_bounds() -> None:
    spec = ImpairmentSpec(latency_us=10_000, jitter_us=3_000)
    q = ImpairedQueue(spec, 7, "up")
    sent: dict[int, int] = {}
    got: list[tuple[int, int]] = []
    for k in range(2000):
        t = k * 4000
        sent[k] = t
        q.push(t, k)
        got += q.pop_due(t)
    got += q.pop_due(10**9)
    assert [k for _, k in got] == list(range(2000))  # jitter alone never reorders
    delays = [due - sent[k] for due, k in got]
    assert min(delays) >= 7_000 and max(delays) <= 13_000 + 4_000  # FIFO may hold one behind
    mean = sum(delays) / len(delays)
    assert abs(mean - 10_000) < 300
    # Over 13 ms only by waiting behind an earlier one (the draw itself spans [7, 13] ms).
    assert sum(d <= 13_000 for d in delays) > 0.95 * len(delays)


def test_nothing_is_delivered_before_it_is_due() -> None:
    q = ImpairedQueue(ImpairmentSpec(latency_us=5000), 0, "down")
    q.push(0, "a")
    assert q.pop_due(4999) == [] and q.next_due_us() == 5000
    assert q.pop_due(5000) == [(5000, "a")] and q.next_due_us() is None


def test_a_held_datagram_goes_out_when_nothing_overtakes_it() -> None:
    q = ImpairedQueue(ImpairmentSpec(reorder=1.0), 0, "down")
    q.push(0, "a")
    assert q.pop_due(0) == [] and q.next_due_us() == REORDER_MAX_HOLD_US
    assert [i for _, i in q.pop_due(REORDER_MAX_HOLD_US)] == ["a"]


def test_same_seed_same_outcome_and_streams_are_independent() -> None:
    spec = ImpairmentSpec(latency_us=2000, jitter_us=1500, loss=0.1, duplicate=0.1, reorder=0.1)
    assert _run(spec, 3000, seed=5) == _run(spec, 3000, seed=5)
    assert _run(spec, 3000, seed=5) != _run(spec, 3000, seed=6)
    # Wall-paced traffic (heartbeats) draws from its own stream: interleaving it anywhere
    # leaves what happens to the main stream unchanged.
    lossy = ImpairmentSpec(latency_us=3000, loss=0.1, duplicate=0.1)
    a = ImpairedQueue(lossy, 5, "down")
    b = ImpairedQueue(lossy, 5, "down")
    got_a: list[object] = []
    got_b: list[object] = []
    for k in range(3000):
        t = k * 1000
        a.push(t, k)
        b.push(t, k)
        if k % 97 == 0:
            b.push(t, "hb", wall_paced=True)
        got_a += a.pop_due(t)
        got_b += [x for x in b.pop_due(t) if x[1] != "hb"]
    got_a += a.pop_due(10**9)
    got_b += [x for x in b.pop_due(10**9) if x[1] != "hb"]
    assert got_a == got_b and 2500 < len(got_a) < 3500


def test_counters_add_up() -> None:
    spec = ImpairmentSpec(loss=0.05, duplicate=0.2, reorder=0.1)
    q = ImpairedQueue(spec, 2, "down")
    for k in range(N):
        q.push(k * 1000, k)
        q.pop_due(k * 1000)
    q.pop_due(10**9)
    c = q.counters
    assert c.offered == N and c.delivered == N - c.lost + c.duplicated and len(q) == 0


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"loss": "1.5"}, "--link-loss"),
        ({"loss": "nan"}, "--link-loss"),
        ({"latency_ms": "-1"}, "--link-latency-ms"),
        ({"latency_ms": "1,2,3"}, "--link-latency-ms"),
        ({"jitter_ms": "abc"}, "--link-jitter-ms"),
        ({"duplicate": "inf"}, "--link-duplicate"),
        ({"reorder": "-0.1"}, "--link-reorder"),
        ({"seed": -3}, "--link-seed"),
    ],
)
def test_bad_options_are_refused_by_name(kwargs: dict, needle: str) -> None:
    with pytest.raises(ImpairmentError, match=needle):
        impairment_from_options(**kwargs)


def test_options_take_one_value_or_down_up() -> None:
    imp = impairment_from_options(latency_ms="10,2.5", loss="0.05", seed=4)
    assert imp.down.latency_us == 10_000 and imp.up.latency_us == 2_500
    assert imp.down.loss == imp.up.loss == 0.05 and imp.seed == 4 and imp.active
    assert not impairment_from_options(latency_ms="0", loss="0,0").active


# ---------------------------------------------------------------- the vehicle behind it

def _vehicle(*extra: str) -> tuple[subprocess.Popen, socket.socket, tuple[str, int]]:
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    cmd = [PYTHON, "-m", "sim_vehicle", "--bind-host", "127.0.0.1", "--bind-port", "0",
           "--remote-port", str(client.getsockname()[1]), "--quiet", *extra]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()  # type: ignore[union-attr]
    port = int(line.split("udp ")[1].split(",")[0].rsplit(":", 1)[1])
    return proc, client, ("127.0.0.1", port)


def _timesync_rtt_s(
    client: socket.socket, addr: tuple[str, int], mav: mavlink2.MAVLink, n: int
) -> list[float]:
    client.settimeout(0.01)
    rtts = []
    for k in range(n):
        ts1 = 1000 + k
        t0 = time.monotonic()
        client.sendto(mav.timesync_encode(0, ts1).pack(mav), addr)
        deadline = t0 + 1.0
        while time.monotonic() < deadline:
            try:
                data = client.recv(65535)
            except TimeoutError:
                continue
            msgs = mav.parse_buffer(data) or []
            if any(m.get_type() == "TIMESYNC" and m.ts1 == ts1 and m.tc1 != 0 for m in msgs):
                rtts.append(time.monotonic() - t0)
                break
    return rtts


def test_real_time_vehicle_delays_each_direction_by_its_latency() -> None:
    """Real time: DOWN 30 ms, UP 10 ms one way: a TIMESYNC round trip takes at least 40 ms."""
    proc, client, addr = _vehicle("--link-latency-ms", "30,10")
    try:
        mav = mavlink2.MAVLink(None, 255, 190)
        rtts = _timesync_rtt_s(client, addr, mav, 5)
        assert len(rtts) == 5
        assert min(rtts) >= 0.040 and sorted(rtts)[2] < 0.2, rtts
    finally:
        proc.terminate()
        proc.wait(5)
        client.close()


def test_vehicle_refuses_bad_link_options_with_one_line() -> None:
    proc = subprocess.run([PYTHON, "-m", "sim_vehicle", "--link-loss", "2"], cwd=REPO,
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2 and proc.stderr.strip().startswith("error: --link-loss")
    assert "Traceback" not in proc.stderr


def _scripted_flight(*link: str, periods: int = 600) -> list[tuple[int, bytes, bytes]]:
    """A deterministic lockstep client over real UDP: answers every new state group with a
    SET_ACTUATOR_CONTROL_TARGET, switches to OFFBOARD and arms on the way (command sent just
    before the setpoint of the same state), climbs with a small roll torque. Returns
    (time_boot_ms, ATTITUDE payload, LOCAL_POSITION_NED payload) of every new state group."""
    proc, client, addr = _vehicle("--lockstep", "--lockstep-timeout", "5", *link)
    mav = mavlink2.MAVLink(None, 255, 190)
    mav.robust_parsing = True
    client.settimeout(5.0)
    got: list[tuple[int, bytes, bytes]] = []
    try:
        # LOCAL_POSITION_NED every period, as the bridge asks (acknowledged before streaming).
        client.sendto(mav.command_long_encode(1, 1, 511, 0, 32, 4000, 0, 0, 0, 0, 0).pack(mav), addr)
        while not any(m.get_type() == "COMMAND_ACK" for m in mav.parse_buffer(client.recv(65535)) or []):
            pass
        # The state group now (the first one went out with the acknowledgement).
        client.sendto(mav.command_long_encode(1, 1, 512, 0, 30, 0, 0, 0, 0, 0, 0).pack(mav), addr)
        att: dict[int, bytes] = {}
        last = -1
        deadline = time.monotonic() + 60
        while len(got) < periods:
            assert time.monotonic() < deadline, f"stuck after {len(got)} states"
            msgs = mav.parse_buffer(client.recv(65535)) or []
            for m in msgs:
                if m.get_type() == "ATTITUDE":
                    att[m.time_boot_ms] = bytes(m.get_msgbuf())[10:-2]
                elif m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms > last and m.time_boot_ms in att:
                    last = m.time_boot_ms
                    got.append((last, att[last], bytes(m.get_msgbuf())[10:-2]))
                    k = len(got)
                    if k == 300:
                        cmd = mav.command_long_encode(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)
                        client.sendto(cmd.pack(mav), addr)
                    if k == 310:
                        cmd = mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
                        client.sendto(cmd.pack(mav), addr)
                    thrust = 0.0 if k < 310 else 0.62
                    roll = 0.0 if k < 400 else 0.02
                    sp = mav.set_actuator_control_target_encode(
                        last * 1000, 0, 1, 1, [roll, 0.0, 0.0, thrust, 0.0, 0.0, 0.0, 0.0]
                    )
                    client.sendto(sp.pack(mav), addr)
    finally:
        proc.terminate()
        proc.wait(5)
        client.close()
    return got


def test_all_zero_link_options_leave_lockstep_bit_identical() -> None:
    zero = ("--link-latency-ms", "0", "--link-jitter-ms", "0,0", "--link-loss", "0",
            "--link-duplicate", "0", "--link-reorder", "0", "--link-seed", "9")
    a = _scripted_flight()
    b = _scripted_flight(*zero)
    assert a == b
    assert a[-1][2] != a[0][2]  # it flew: the position changed


def test_lockstep_link_delay_runs_on_vehicle_time_and_is_reproducible() -> None:
    lossy = ("--link-latency-ms", "10", "--link-jitter-ms", "2", "--link-loss", "0.05",
             "--link-duplicate", "0.2", "--link-reorder", "0.1", "--link-seed", "3")
    a = _scripted_flight(*lossy)
    b = _scripted_flight(*lossy)
    perfect = _scripted_flight()
    assert a == b
    assert a != perfect
    # The roll torque the client starts with its answer to state 400 shows in the roll rate
    # one period later on a perfect link; behind 10 +- 2 ms each way, about 20 ms later.
    onset = [_roll_onset_ms(run) - run[399][0] for run in (perfect, a)]
    assert onset[0] == 4 and 16 <= onset[1] <= 32, onset


def _roll_onset_ms(run: list[tuple[int, bytes, bytes]]) -> int:
    for t_ms, att, _ in run[399:]:
        rollspeed = struct.unpack("<f", (att + bytes(28))[16:20])[0]
        if abs(rollspeed) > 1e-6:
            return t_ms
    raise AssertionError("no roll response")


def test_expedite_makes_everything_due_now_in_order() -> None:
    q = ImpairedQueue(ImpairmentSpec(latency_us=50_000, reorder=0.5), 3, "down")
    for k in range(20):
        q.push(k * 1000, k)
    q.expedite(25_000)
    got = [i for _, i in q.pop_due(25_000)]
    assert sorted(got) == list(range(20)) and len(q) == 0
    q.push(25_000, "next")
    assert q.next_due_us() is None or q.next_due_us() >= 25_000
