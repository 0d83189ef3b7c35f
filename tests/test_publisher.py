"""What the companion publishes each sample (bridge.companion.publisher): the NAMED_VALUE_FLOAT
mirrors at 10 Hz each, one a sample, with a round at once when the flag or phase changes."""

from __future__ import annotations

import numpy as np

from bridge.companion.publisher import Publisher
from bridge.dialect import load as load_dialect
from crp_onboard.messages import Phase, Status


def _mirrors(pub: Publisher, statuses: list[Status]) -> list[list[tuple[str, float]]]:
    out = []
    for st in statuses:
        msgs = pub.status(st)
        assert msgs[0].get_type() == "CRP_STATUS"  # every sample, first
        out.append([(m.name, m.value) for m in msgs[1:] if m.get_type() == "NAMED_VALUE_FLOAT"])
    return out


def test_mirrors_go_one_a_sample_at_10_hz_and_a_change_starts_a_round_at_once():
    dialect = load_dialect()
    pub = Publisher(dialect.MAVLink(None, srcSystem=1, srcComponent=191))
    normal = np.full(3, np.nan)
    statuses = [Status(k * 5000, False, float("nan"), normal, Phase.IDLE) for k in range(57)]
    statuses += [Status(k * 5000, True, 0.4, normal, Phase.IDENTIFIED) for k in range(57, 100)]
    sent = _mirrors(pub, statuses)
    assert max(len(s) for s in sent) == 1  # never the three in one sample
    rounds = [k for k, s in enumerate(sent) if s and s[0][0] == "crp_flag"]
    assert rounds == [0, 20, 40, 57, 77, 97]  # 100 ms apart, and at the change (sample 57)
    for k in rounds:
        assert [s[0][0] for s in sent[k : k + 3]] == ["crp_flag", "crp_phase", "crp_cri"]
    # each carries the value of the sample it goes with
    assert sent[57] == [("crp_flag", 1.0)]
    assert sent[58] == [("crp_phase", float(Phase.IDENTIFIED))]
    assert abs(sent[59][0][1] - 0.4) < 1e-6
    # each name at 10 Hz: 6 rounds over 0.5 s
    names = [s[0][0] for s in sent if s]
    assert {n: names.count(n) for n in set(names)} == {"crp_flag": 6, "crp_phase": 6, "crp_cri": 6}
