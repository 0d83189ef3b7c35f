"""``crp gap plan`` (issue 27): the parts that need no re-simulation — the screening grid over
the set's envelope, the rivals read from a report, and the manifest to fly, which is the log
set's format and whose only problem is the logs still to be flown. (The whole plan, screen and
simulated diagnoses, is run on the benchmark's cases: docs/gap.md.)"""

from __future__ import annotations

import pytest

from sitl.gap.manifest import load_manifest
from sitl.gap.plan import _combined, _rivals, conditions
from sitl.gap.synthetic import SyntheticTrial, generate, hold_of
from sitl.paramfile import ParamError


def test_the_screen_spans_the_set_and_the_benchmark_envelope():
    rep = {"trials": [{"speed": 3.1, "zeta_deg": 2.0, "psi_deg": -40.0}]}
    grid = conditions(rep)
    assert len(grid) == 3 * 3 * 2
    assert min(c.speed for c in grid) == 1.2 and max(c.speed for c in grid) == 3.1
    assert min(c.psi_deg for c in grid) == -40.0 and max(c.psi_deg for c in grid) == 30.0
    assert len({c.seed for c in grid}) == len(grid)


def test_rivals_are_the_reports_then_the_families_that_shrank_the_gap():
    ranking = [{"effect": e, "shrink": s} for e, s in
               (("a", 0.9), ("b", 0.1), ("c", 0.5), ("d", 0.3))]  # fmt: skip
    assert [r["effect"] for r in _rivals({"ranking": ranking, "rivals": [{"effect": "b"}]})] == [
        "b",
        "c",
    ]
    assert [r["effect"] for r in _rivals({"ranking": ranking, "rivals": []})] == ["c", "d"]


def test_the_manifest_to_fly_is_the_sets_plus_the_new_trials(tmp_path):
    folder = generate(tmp_path / "logs", None, n=3, seed=5, noise=False)
    m = load_manifest(folder)
    new = [SyntheticTrial("p01", 2.4, 15.0, 20.0, 7), SyntheticTrial("p02", 2.6, 18.0, -30.0, 8)]
    path = _combined(m, new, tmp_path / "plan" / "manifest.toml", None)
    with pytest.raises(ParamError) as exc:
        load_manifest(path)
    problems = str(exc.value).splitlines()
    assert len(problems) == 2 and all("no such file" in p for p in problems)
    assert "p01.tlog" in problems[0] and "p02.tlog" in problems[1]
    text = path.read_text()
    assert "fly in at 2.4 m/s, zeta 15.0 deg, heading psi 20.0 deg" in text
    assert str(list(hold_of(new[0]))) in text.replace("hold_attitude_deg = ", "")
    for name in ("p01", "p02"):  # once flown (here: copied), the folder is a log set
        (tmp_path / "plan" / f"{name}.tlog").write_bytes((folder / "t01.tlog").read_bytes())
    assert [t.name for t in load_manifest(path).trials] == ["t01", "t02", "t03", "p01", "p02"]
