"""The bus and its typed topics (crp_onboard.bus, crp_onboard.topics)."""

from __future__ import annotations

import numpy as np
import pytest

from crp_onboard import topics
from crp_onboard.bus import Bus
from crp_onboard.messages import Phase, Sample


def _sample(t: int = 0) -> Sample:
    return Sample(t, np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))


def test_topics_are_declared_once_with_distinct_names():
    names = [t.name for t in topics.TOPICS]
    assert len(names) == len(set(names))
    declared = {v for v in vars(topics).values() if isinstance(v, topics.Topic)}
    assert declared == set(topics.TOPICS)


def test_delivery_is_in_order_and_typed():
    bus = Bus(keep_log=True)
    got = []
    bus.subscribe(topics.SAMPLE, lambda s: got.append(("a", s.time_usec)))
    bus.subscribe(topics.SAMPLE, lambda s: bus.publish(topics.RECOVERED, Phase.RECOVERED))
    bus.subscribe(topics.RECOVERED, lambda p: got.append(("r", int(p))))
    bus.publish(topics.SAMPLE, _sample(1))
    bus.publish(topics.SAMPLE, _sample(2))
    bus.spin()
    assert got == [("a", 1), ("a", 2), ("r", 5), ("r", 5)]
    assert [t for t, _ in bus.log] == [topics.SAMPLE, topics.SAMPLE, topics.RECOVERED,
                                       topics.RECOVERED]  # fmt: skip


def test_a_message_of_the_wrong_type_is_refused():
    bus = Bus()
    with pytest.raises(TypeError, match="setpoint carries AttitudeSetpoint, not Sample"):
        bus.publish(topics.SETPOINT, _sample())
    with pytest.raises(TypeError, match="not 'sample'"):
        bus.subscribe("sample", print)


def test_remapping_keeps_the_type_and_redirects():
    bus = Bus()
    view = bus.remapped({topics.SAMPLE: topics.DETECTION_SAMPLE})
    seen = []
    view.subscribe(topics.SAMPLE, seen.append)  # the node's code says SAMPLE
    bus.publish(topics.SAMPLE, _sample(1))  # not delivered to it
    bus.publish(topics.DETECTION_SAMPLE, _sample(2))
    bus.spin()
    assert [s.time_usec for s in seen] == [2]
    with pytest.raises(TypeError, match="cannot remap sample to phase"):
        bus.remapped({topics.SAMPLE: topics.PHASE})
