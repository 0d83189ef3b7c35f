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
from typing import Any, TypeVar

from crp_onboard.topics import Topic

M = TypeVar("M")
Callback = Callable[[Any], None]


class Bus:
    """Typed topics (:mod:`crp_onboard.topics`); with ``keep_log`` every message delivered is
    also kept in :attr:`log` (for tests and offline analysis; off in flight, where it would grow
    without bound)."""

    def __init__(self, keep_log: bool = False, max_per_spin: int = 10_000):
        self._subscribers: dict[Topic, list[Callback]] = {}
        self._queue: deque[tuple[Topic, Any]] = deque()
        self.log: list[tuple[Topic, Any]] | None = [] if keep_log else None
        self.max_per_spin = max_per_spin  # a guard against nodes that publish in a loop

    def subscribe(self, topic: Topic[M], callback: Callable[[M], None]) -> None:
        if not isinstance(topic, Topic):
            raise TypeError(f"bus: subscribe to a crp_onboard.topics.Topic, not {topic!r}")
        self._subscribers.setdefault(topic, []).append(callback)

    def publish(self, topic: Topic[M], message: M) -> None:
        if type(message) is not topic.message:
            raise TypeError(f"bus: {topic.name} carries {topic.message.__name__}, "
                            f"not {type(message).__name__}")  # fmt: skip
        self._queue.append((topic, message))

    def remapped(self, remap: dict[Topic, Topic]) -> RemappedBus:
        """This bus as a node sees it with topics replaced (ROS's remapping): a node built on
        ``bus.remapped({SAMPLE: DETECTION_SAMPLE})`` subscribes to DETECTION_SAMPLE where its
        code says SAMPLE, so the pipeline decides what it receives."""
        for old, new in remap.items():
            if old.message is not new.message:
                raise TypeError(f"bus: cannot remap {old.name} to {new.name}: "
                                f"{old.message.__name__} vs {new.message.__name__}")  # fmt: skip
        return RemappedBus(self, remap)

    def spin(self) -> int:
        """Deliver everything queued; returns how many messages were delivered."""
        queue, subscribers, log = self._queue, self._subscribers, self.log
        n = 0
        while queue:
            if n >= self.max_per_spin:
                raise RuntimeError(f"bus: more than {self.max_per_spin} messages in one spin")
            topic, message = queue.popleft()
            n += 1
            if log is not None:
                log.append((topic, message))
            for callback in subscribers.get(topic, ()):
                callback(message)
        return n


class RemappedBus:
    """A view of a :class:`Bus` whose topics are replaced by ``remap`` (old → new)."""

    def __init__(self, bus: Bus, remap: dict[Topic, Topic]):
        self._bus = bus
        self._remap = remap

    def subscribe(self, topic: Topic[M], callback: Callable[[M], None]) -> None:
        self._bus.subscribe(self._remap.get(topic, topic), callback)

    def publish(self, topic: Topic[M], message: M) -> None:
        self._bus.publish(self._remap.get(topic, topic), message)
