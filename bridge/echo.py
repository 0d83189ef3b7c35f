"""A minimal companion for lockstep runs: answers every HIGHRES_IMU with a CRP_STATUS.

It is what the SITL's lockstep clock needs from a companion and nothing more (no pipeline), for
benchmarks and for tests of clients that fly the SITL in lockstep. It can also run a callback on
each message, so a test script can fly the vehicle while the echo keeps the clock going.
"""

from __future__ import annotations

import math
import select
import threading
from collections import Counter
from collections.abc import Callable

from bridge.dialect import load as load_dialect
from bridge.framing import encode
from bridge.links import Link


class EchoCompanion:
    """Listens on ``url`` (e.g. ``udpin:127.0.0.1:14540``) as system 1, component 191."""

    def __init__(self, url: str, on_message: Callable | None = None, system: int = 1,
                 component: int = 191):  # fmt: skip
        self.dialect = load_dialect()
        self.link = Link(url, self.dialect, system, component)
        self.mav = self.dialect.MAVLink(None, srcSystem=system, srcComponent=component)
        self.on_message = on_message
        self.answered = 0
        self.dropped: dict = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def send(self, msg) -> None:
        self.link.write(encode(msg, self.mav))

    def poll(self, timeout: float = 0.05) -> int:
        """Wait up to ``timeout`` s for input, then handle all of it; returns how many."""
        fd = self.link.fileno()
        if fd is not None and timeout > 0.0:
            select.select([fd], [], [], timeout)
        dropped = Counter()
        handled = 0
        for msg in self.link.receive(dropped):
            handled += 1
            if self.on_message is not None:
                self.on_message(self, msg)
            if msg.get_type() == "HIGHRES_IMU":
                nan = math.nan
                self.send(self.mav.crp_status_encode(msg.time_usec, nan, [nan, nan, nan], 0, 0))
                self.answered += 1
        for k, v in dropped.items():
            self.dropped[k] = self.dropped.get(k, 0) + v
        return handled

    def start(self) -> EchoCompanion:
        """Answer in a background thread until :meth:`stop`."""

        def loop():
            # Blocked in select until a datagram arrives (a wake-up costs tens of µs): polling
            # in a loop would take the core that the SITL needs to compute the next sample.
            while not self._stop.is_set():
                self.poll(0.02)

        self._thread = threading.Thread(target=loop, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.link.close()
