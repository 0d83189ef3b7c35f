"""Numbers of thesis Chapter 3, reproduced by our model (tolerances stated per check)."""

from __future__ import annotations

import pytest

from sitl.scenario import CollisionScenario, load_scenario
from sitl.trial import run_trial


def test_most_direct_two_bumper_contact(navi, controllers):
    """§3.2: at 2.5 m/s the most direct two-bumper contact (ψ = 0°) deflects the bumper 20%
    of its diameter with a 53 N peak normal force (per bumper). Tolerance: ±2 points, ±10%."""
    s = run_trial(navi, CollisionScenario(8.4, 2.5, 0.0, duration=0.3), controllers).summary
    assert s["first_contact_bumpers"] == "14"
    assert s["delta_init_pct_diameter"] == pytest.approx(20.0, abs=2.0)
    assert s["peak_normal_force_bumper"] == pytest.approx(53.0, rel=0.10)


def test_most_direct_one_bumper_contact(navi, controllers):
    """§3.2: one bumper (ψ = 45°) at 2.5 m/s: 32% of the diameter and 72 N (±3 points, ±10%)."""
    s = run_trial(navi, CollisionScenario(8.4, 2.5, 45.0, duration=0.3), controllers).summary
    assert len(s["first_contact_bumpers"]) == 1
    assert s["delta_init_pct_diameter"] == pytest.approx(32.0, abs=3.0)
    assert s["peak_normal_force_bumper"] == pytest.approx(72.0, rel=0.10)


@pytest.mark.parametrize(
    ("preset", "category", "crash"),
    [
        ("fig3-4", "AB", True),
        ("fig3-5", "TB", False),
        ("fig3-6", "AB", True),
        ("fig3-7", "TB", True),
    ],
)
def test_four_example_runs(navi, controllers, preset, category, crash):
    """§3.5: AB and TB responses with and without friction. The TB run with friction crashes
    at ~1.3 s, after the 0.9 s crash window of §3.4, so it does not count as a crash there."""
    _, sc, _ = load_scenario(preset)
    s = run_trial(navi, sc, controllers).summary
    assert s["category"] == category
    assert s["crash"] is crash


def test_away_big_with_friction_crashes_at_the_thesis_time(navi, controllers):
    """Table 3–3: the AB run with friction crashes ~0.7 s after first contact (±0.1 s)."""
    _, sc, _ = load_scenario("fig3-4")
    s = run_trial(navi, sc, controllers).summary
    assert s["crash_time"] == pytest.approx(0.7, abs=0.1)
    assert s["crash_distance"] < 1.5  # away from the wall (thesis: 0.5 m; README explains)


def test_friction_lowers_the_angular_velocity_peak(navi, controllers):
    """§3.3: ‖ω_xy‖ peaks are lower with friction, for flips both ways."""
    for zeta in (-20.0, 25.0):
        with_f = run_trial(navi, CollisionScenario(zeta, 2.0, 0.0, duration=0.4), controllers)
        without = run_trial(
            navi, CollisionScenario(zeta, 2.0, 0.0, friction=0.0, duration=0.4), controllers
        )
        assert with_f.summary["omega_xy_peak"] < without.summary["omega_xy_peak"]


def test_flip_direction_changes_near_nine_degrees(navi, controllers):
    """§3.4: inclinations above ~9° flip toward the wall, below ~9° away (at 2 m/s, ψ = 0°)."""

    def flip(zeta):
        r = run_trial(
            navi, CollisionScenario(zeta, 2.0, 0.0, friction=0.0, duration=0.3), controllers
        )
        return r.summary["zeta_max_deg"] - zeta, zeta - r.summary["zeta_min_deg"]

    toward, away = flip(14.0)
    assert toward > away
    toward, away = flip(4.0)
    assert away > toward
