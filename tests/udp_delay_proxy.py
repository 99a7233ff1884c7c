"""A UDP proxy that delays every datagram between a vehicle and a bridge (for link tests).

The vehicle sends to the proxy's port; the proxy forwards those datagrams to the bridge's
address and the bridge's answers (sent back to the proxy's port, as ``udpin`` answers its
sender) to the vehicle. Each datagram is released after ``delay_s`` plus a uniform jitter in
``[0, jitter_s]``, in release-time order (jitter reorders, as on a real network).
"""

from __future__ import annotations

import heapq
import random
import select
import socket
import threading
import time


class DelayProxy:
    """Delaying UDP relay on 127.0.0.1; ``port`` is where the vehicle must send."""

    def __init__(self, bridge_port: int, delay_s: float, jitter_s: float = 0.0, seed: int = 1) -> None:
        self.bridge = ("127.0.0.1", bridge_port)
        self.delay_s = delay_s
        self.jitter_s = jitter_s
        self._rng = random.Random(seed)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.vehicle: tuple[str, int] | None = None
        self.forwarded = 0
        self._queue: list[tuple[float, int, bytes, tuple[str, int]]] = []
        self._seq = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            while self._queue and self._queue[0][0] <= now:
                _, _, data, dest = heapq.heappop(self._queue)
                try:
                    self.sock.sendto(data, dest)
                    self.forwarded += 1
                except OSError:
                    pass
            wait = 0.005 if not self._queue else max(0.0, min(0.005, self._queue[0][0] - now))
            ready, _, _ = select.select([self.sock], [], [], wait)
            if not ready:
                continue
            try:
                data, src = self.sock.recvfrom(65535)
            except OSError:
                continue
            if src == self.bridge:
                if self.vehicle is None:
                    continue
                dest = self.vehicle
            else:
                self.vehicle = src
                dest = self.bridge
            release = time.monotonic() + self.delay_s + self._rng.uniform(0.0, self.jitter_s)
            self._seq += 1
            heapq.heappush(self._queue, (release, self._seq, data, dest))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


def inject(proxy: DelayProxy, data: bytes) -> None:
    """Send ``data`` to the bridge from the proxy's address, as if the vehicle had sent it
    (an unsigned link cannot tell them apart)."""
    proxy.sock.sendto(data, proxy.bridge)
