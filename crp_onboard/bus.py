"""A small deterministic in-process message bus (the equivalent of PX4's uORB topics).

Nodes subscribe callbacks to topics and publish messages. Delivery is synchronous and in a fixed
order: a published message is queued, and :meth:`Bus.spin` delivers the queue first-in first-out,
each message to the topic's subscribers in subscription order, including messages published
while spinning. Nothing depends on threads or clocks, so the same inputs give the same messages
in the same order, live, in replay and in a Monte Carlo run.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

Callback = Callable[[Any], None]


class Bus:
    """Topics by name; with ``keep_log`` every message delivered is also kept in :attr:`log`
    (for tests and offline analysis; off in flight, where it would grow without bound)."""

    def __init__(self, keep_log: bool = False, max_per_spin: int = 10_000):
        self._subscribers: dict[str, list[Callback]] = {}
        self._queue: deque[tuple[str, Any]] = deque()
        self.log: list[tuple[str, Any]] | None = [] if keep_log else None
        self.max_per_spin = max_per_spin  # a guard against nodes that publish in a loop

    def subscribe(self, topic: str, callback: Callback) -> None:
        self._subscribers.setdefault(topic, []).append(callback)

    def publish(self, topic: str, message: Any) -> None:
        self._queue.append((topic, message))

    def remapped(self, **topics: str) -> RemappedBus:
        """This bus as a node sees it with topics renamed (ROS's remapping): a node built on
        ``bus.remapped(sample="detection_sample")`` subscribes to ``detection_sample`` where
        its code says ``sample``, so the pipeline decides what it receives."""
        return RemappedBus(self, topics)

    def spin(self) -> list[tuple[str, Any]]:
        """Deliver everything queued; returns the (topic, message) pairs delivered, in order."""
        delivered = []
        while self._queue:
            if len(delivered) >= self.max_per_spin:
                raise RuntimeError(f"bus: more than {self.max_per_spin} messages in one spin")
            topic, message = self._queue.popleft()
            delivered.append((topic, message))
            for callback in self._subscribers.get(topic, ()):
                callback(message)
        if self.log is not None:
            self.log.extend(delivered)
        return delivered


class RemappedBus:
    """A view of a :class:`Bus` whose topic names are renamed by ``topics`` (old → new)."""

    def __init__(self, bus: Bus, topics: dict[str, str]):
        self._bus = bus
        self._topics = topics

    def subscribe(self, topic: str, callback: Callback) -> None:
        self._bus.subscribe(self._topics.get(topic, topic), callback)

    def publish(self, topic: str, message: Any) -> None:
        self._bus.publish(self._topics.get(topic, topic), message)
