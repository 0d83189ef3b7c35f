"""Tests of the onboard Mamdani engine (crp_onboard.fuzzy), thesis §5.3.3 and Table 5–1.

The reference is scikit-fuzzy (PyPI ``scikit-fuzzy``, import ``skfuzzy``; its control API also
needs ``networkx``), built from the same plain-data spec as ours. The set vertices below are
plausible stand-ins for the lost Figures 5–4 and 5–5, not the project's tuned parameters:
they only have to exercise every rule, shoulder and overlap.
"""

from __future__ import annotations

import copy
import itertools
import math
from typing import Any

import numpy as np
import pytest

from crp_onboard.fuzzy import (
    DEFAULT_RESOLUTION,
    FuzzyVariable,
    MamdaniSystem,
    Rule,
    Trapezoid,
    exact_centroid,
    from_dict,
)

# ---------------------------------------------------------------------------------------------
# The 4-input CRI system: indicators of §5.3.1, output of §5.3.2, rule tables of Table 5–1
# ---------------------------------------------------------------------------------------------

# Positive inclination is toward the wall (Table 5–3: trial set N-8..N-22 has positive mean
# input 1 and positive CRI).
INCLINATION = {
    "unit": "deg",
    "universe": [-45.0, 45.0],
    "sets": {
        "toward_steep": [12.0, 25.0, 45.0, 45.0],
        "toward_mild": [0.0, 12.0, 12.0, 25.0],
        "upright": [-6.0, 0.0, 0.0, 6.0],
        "away_mild": [-25.0, -12.0, -12.0, 0.0],
        "away_steep": [-45.0, -45.0, -25.0, -12.0],
    },
}
# §5.3.3 Step 1: 5 g is 0.5 Medium and 0.5 High.
ACCEL_XY = {
    "unit": "g",
    "universe": [0.0, 10.0],
    "sets": {
        "very_low": [0.0, 0.0, 0.5, 1.5],
        "low": [0.5, 1.5, 2.0, 3.5],
        "medium": [2.0, 3.5, 3.5, 6.5],
        "high": [3.5, 6.5, 10.0, 10.0],
    },
}
# Eq (5.6): η > 90° is flipping toward the wall.
FLIP_ANGLE = {
    "unit": "deg",
    "universe": [0.0, 180.0],
    "sets": {
        "toward": [90.0, 135.0, 180.0, 180.0],
        "sideways": [45.0, 90.0, 90.0, 135.0],
        "away": [0.0, 0.0, 45.0, 90.0],
    },
}
OMEGA_XY = {
    "unit": "rad/s",
    "universe": [0.0, 3.0],
    "sets": {
        "low": [0.0, 0.0, 0.3, 0.8],
        "medium": [0.3, 0.8, 1.2, 2.0],
        "high": [1.2, 2.0, 3.0, 3.0],
    },
}
# Figure 5–5 / §5.3.2: away big/small, level, toward small/big on [−1, 1].
CRI = {
    "name": "cri",
    "universe": [-1.0, 1.0],
    "sets": {
        "AB": [-1.0, -1.0, -1.0, -0.5],
        "AS": [-1.0, -0.5, -0.5, 0.0],
        "L": [-0.5, 0.0, 0.0, 0.5],
        "TS": [0.0, 0.5, 0.5, 1.0],
        "TB": [0.5, 1.0, 1.0, 1.0],
    },
}
# Table 5–1, rule set 1: rows = input 2 (accel_xy), columns = input 1 (inclination).
RULE_SET_1 = {
    "very_low": {
        "toward_steep": "L",
        "toward_mild": "L",
        "upright": "L",
        "away_mild": "L",
        "away_steep": "L",
    },
    "low": {
        "toward_steep": "TS",
        "toward_mild": "TS",
        "upright": "L",
        "away_mild": "AS",
        "away_steep": "AS",
    },
    "medium": {
        "toward_steep": "TB",
        "toward_mild": "TS",
        "upright": "L",
        "away_mild": "AS",
        "away_steep": "AB",
    },
    "high": {
        "toward_steep": "TB",
        "toward_mild": "TB",
        "upright": "L",
        "away_mild": "AB",
        "away_steep": "AB",
    },
}
# Table 5–1, rule set 2: rows = input 4 (omega_xy), columns = input 3 (flip_angle). The two
# "Flipping Sideways" cells of Med. and High are blank in the thesis; L, as the notes read it.
RULE_SET_2 = {
    "low": {"toward": "L", "sideways": "L", "away": "L"},
    "medium": {"toward": "TS", "sideways": "L", "away": "AS"},
    "high": {"toward": "TB", "sideways": "L", "away": "AB"},
}

CRI_SPEC: dict[str, Any] = {
    "inputs": {
        "inclination": INCLINATION,
        "accel_xy": ACCEL_XY,
        "flip_angle": FLIP_ANGLE,
        "omega_xy": OMEGA_XY,
    },
    "output": CRI,
    "rule_sets": {
        "1": {"inputs": ["inclination", "accel_xy"], "weight": 1.0, "table": RULE_SET_1},
        "2": {"inputs": ["flip_angle", "omega_xy"], "weight": 1.0, "table": RULE_SET_2},
    },
}

CRI_WIDTH = 2.0
# Our documented grid-centroid budget is 1e-3 of the output width; scikit-fuzzy's own
# discretization (below) is far finer, so a disagreement beyond the budget is a real bug.
SKFUZZY_TOL = 1e-3 * CRI_WIDTH


def random_inputs(n: int, seed: int) -> np.ndarray:
    """Seeded crisp inputs covering each universe and a margin beyond it (clamping)."""
    rng = np.random.default_rng(seed)
    return np.column_stack(
        [
            rng.uniform(-55.0, 55.0, n),  # deg
            rng.uniform(-0.5, 12.0, n),  # g
            rng.uniform(-5.0, 185.0, n),  # deg
            rng.uniform(-0.1, 3.5, n),  # rad/s
        ]
    )


def grid_inputs() -> np.ndarray:
    """Every combination of set vertices and mid-points: lands on kinks and ties on purpose."""
    axes = []
    for spec in (INCLINATION, ACCEL_XY, FLIP_ANGLE, OMEGA_XY):
        v = sorted({x for s in spec["sets"].values() for x in s})
        mids = [(p + q) / 2 for p, q in itertools.pairwise(v)]
        axes.append(np.array(sorted(set(v) | set(mids))))
    # Too many to take all (≈ 19·15·11·13); a seeded subsample keeps the vertex coverage.
    mesh = np.array(np.meshgrid(*axes, indexing="ij")).reshape(4, -1).T
    rng = np.random.default_rng(7)
    return mesh[rng.choice(len(mesh), 1500, replace=False)]


@pytest.fixture(scope="module")
def cri_system() -> MamdaniSystem:
    return from_dict(CRI_SPEC)


# ---------------------------------------------------------------------------------------------
# (a) Trapezoid and FuzzyVariable
# ---------------------------------------------------------------------------------------------


def test_trapezoid_vertices_and_edges() -> None:
    t = Trapezoid(1.0, 2.0, 4.0, 8.0, name="t")
    assert t.membership(1.0) == 0.0
    assert t.membership(2.0) == 1.0
    assert t.membership(4.0) == 1.0
    assert t.membership(8.0) == 0.0
    assert t.membership(1.5) == pytest.approx(0.5)
    assert t.membership(3.0) == 1.0
    assert t.membership(6.0) == pytest.approx(0.5)
    assert t.membership(7.0) == pytest.approx(0.25)
    assert t.membership(0.0) == 0.0
    assert t.membership(100.0) == 0.0
    assert not t.is_left_shoulder and not t.is_right_shoulder


def test_triangle_peak() -> None:
    t = Trapezoid.triangle(-1.0, 0.5, 1.0, name="tri")
    assert (t.b, t.c) == (0.5, 0.5)
    assert t.membership(0.5) == 1.0
    assert t.membership(-0.25) == pytest.approx(0.5)
    assert t.membership(0.75) == pytest.approx(0.5)
    assert t.membership(-1.0) == 0.0 and t.membership(1.0) == 0.0


def test_shoulders_are_one_at_and_beyond_the_edge() -> None:
    left = Trapezoid(0.0, 0.0, 2.0, 4.0, name="left")
    right = Trapezoid(0.0, 2.0, 4.0, 4.0, name="right")
    assert left.is_left_shoulder and right.is_right_shoulder
    for x in (-1e9, -1.0, 0.0, 1.0, 2.0):
        assert left.membership(x) == 1.0
    assert left.membership(3.0) == pytest.approx(0.5)
    assert left.membership(4.0) == 0.0
    for x in (4.0, 5.0, 1e9):
        assert right.membership(x) == 1.0
    assert right.membership(1.0) == pytest.approx(0.5)
    assert right.membership(0.0) == 0.0
    # A triangle pinned to the edge of the universe (the CRI's AB set).
    ab = Trapezoid(-1.0, -1.0, -1.0, -0.5, name="AB")
    assert ab.membership(-1.0) == 1.0
    assert ab.membership(-0.75) == pytest.approx(0.5)
    assert ab.membership(-0.5) == 0.0


@pytest.mark.parametrize(
    "verts",
    [(0.0, 1.0, 2.0, 3.0), (0.0, 1.0, 1.0, 3.0), (-5.0, -5.0, 0.0, 3.0), (0.0, 2.0, 3.0, 3.0)],
)
def test_membership_is_continuous_inside_its_support(verts: tuple[float, ...]) -> None:
    t = Trapezoid(*verts, name="c")
    a, b, c, d = verts
    # Lipschitz with the steeper edge slope: no jump anywhere between the outer vertices.
    slopes = [1.0 / (b - a) if b > a else 0.0, 1.0 / (d - c) if d > c else 0.0]
    xs = np.linspace(a, d, 20001)
    m = np.array([t.membership(x) for x in xs])
    assert np.all((m >= 0.0) & (m <= 1.0))
    assert np.max(np.abs(np.diff(m))) <= max(slopes) * (xs[1] - xs[0]) * (1 + 1e-9)
    eps = 1e-9
    for v in verts:  # no step at any vertex, shoulders included
        for x in (v - eps, v + eps):
            assert abs(t.membership(x) - t.membership(v)) <= max(slopes) * eps * 1.01 + 1e-15


@pytest.mark.parametrize(
    ("verts", "what"),
    [
        ((1.0, 0.0, 2.0, 3.0), "a <= b <= c <= d"),
        ((0.0, 2.0, 1.0, 3.0), "a <= b <= c <= d"),
        ((0.0, 1.0, 2.0, 1.5), "a <= b <= c <= d"),
        ((1.0, 1.0, 1.0, 1.0), "zero-width"),
        ((0.0, 1.0, math.nan, 3.0), "finite"),
        ((0.0, 1.0, 2.0, math.inf), "finite"),
        ((0.0, "1", 2.0, 3.0), "numbers"),
    ],
)
def test_bad_vertices_raise_naming_the_set(verts: tuple[Any, ...], what: str) -> None:
    with pytest.raises(ValueError, match=r"inclination\.upright") as exc:
        Trapezoid(*verts, name="inclination.upright")
    assert what in str(exc.value)


def test_from_dict_names_variable_and_set_of_bad_vertices() -> None:
    spec = copy.deepcopy(CRI_SPEC)
    spec["inputs"]["accel_xy"]["sets"]["medium"] = [2.0, 3.5, 3.0, 6.5]
    with pytest.raises(ValueError, match=r"accel_xy\.medium"):
        from_dict(spec)


def test_variable_rejects_inner_vertical_edges_and_outside_sets() -> None:
    with pytest.raises(ValueError, match=r"set 'x'.*left shoulder"):
        FuzzyVariable("v", (0.0, 10.0), {"x": Trapezoid(2.0, 2.0, 3.0, 4.0)})
    with pytest.raises(ValueError, match=r"set 'x'.*right shoulder"):
        FuzzyVariable("v", (0.0, 10.0), {"x": Trapezoid(2.0, 3.0, 4.0, 4.0)})
    with pytest.raises(ValueError, match=r"set 'x'.*outside the universe"):
        FuzzyVariable("v", (0.0, 10.0), {"x": Trapezoid(11.0, 12.0, 13.0, 14.0)})
    with pytest.raises(ValueError, match="lo < hi"):
        FuzzyVariable("v", (1.0, 1.0), {"x": Trapezoid(0.0, 1.0, 1.0, 2.0)})
    with pytest.raises(ValueError, match="at least one"):
        FuzzyVariable("v", (0.0, 1.0), {})


def test_inputs_are_clamped_to_the_universe(cri_system: MamdaniSystem) -> None:
    accel = cri_system.inputs[1]
    assert accel.memberships(50.0) == accel.memberships(10.0)
    assert accel.memberships(50.0)["high"] == 1.0
    assert accel.memberships(-3.0) == accel.memberships(0.0)
    x_in = [45.0, 10.0, 180.0, 3.0]
    x_out = [90.0, 25.0, 400.0, 9.0]
    assert cri_system.evaluate(x_out) == cri_system.evaluate(x_in)
    assert cri_system.evaluate_with_details(x_out).inputs == tuple(x_in)
    with pytest.raises(ValueError, match="NaN"):
        cri_system.evaluate([0.0, math.nan, 90.0, 1.0])
    with pytest.raises(ValueError, match="NaN"):
        accel.memberships(math.nan)
    with pytest.raises(ValueError, match="4 crisp inputs"):
        cri_system.evaluate([0.0, 1.0, 2.0])


def test_thesis_example_5g_is_half_medium_half_high(cri_system: MamdaniSystem) -> None:
    # §5.3.3 Step 1.
    mu = cri_system.evaluate_with_details([0.0, 5.0, 90.0, 0.0]).memberships["accel_xy"]
    assert mu == pytest.approx({"very_low": 0.0, "low": 0.0, "medium": 0.5, "high": 0.5})


# ---------------------------------------------------------------------------------------------
# Rules, validation, weights, no-fire
# ---------------------------------------------------------------------------------------------


def _one_input_system(
    low: tuple[float, ...],
    high: tuple[float, ...],
    out_universe: tuple[float, float],
    out_a: tuple[float, ...],
    out_b: tuple[float, ...],
    resolution: int = DEFAULT_RESOLUTION,
) -> MamdaniSystem:
    x = FuzzyVariable("x", (0.0, 1.0), {"low": Trapezoid(*low), "high": Trapezoid(*high)})
    y = FuzzyVariable("y", out_universe, {"A": Trapezoid(*out_a), "B": Trapezoid(*out_b)})
    rules = [Rule((("x", "low"),), "A"), Rule((("x", "high"),), "B")]
    return MamdaniSystem([x], y, rules, resolution=resolution)


def test_rules_are_validated_against_variables() -> None:
    x = FuzzyVariable("x", (0.0, 1.0), {"low": Trapezoid(0.0, 0.0, 0.0, 1.0)})
    y = FuzzyVariable("y", (0.0, 1.0), {"A": Trapezoid(0.0, 0.5, 0.5, 1.0)})
    with pytest.raises(ValueError, match=r"rule 1 \(IF z is low THEN A.*unknown input variable"):
        MamdaniSystem([x], y, [Rule((("x", "low"),), "A"), Rule((("z", "low"),), "A")])
    with pytest.raises(ValueError, match=r"rule 0 \(IF x is medium.*no set 'medium'"):
        MamdaniSystem([x], y, [Rule((("x", "medium"),), "A")])
    with pytest.raises(ValueError, match=r"rule 0 .*output 'y' has no set 'TB'"):
        MamdaniSystem([x], y, [Rule((("x", "low"),), "TB")])
    with pytest.raises(ValueError, match="weight"):
        Rule((("x", "low"),), "A", weight=1.5)
    with pytest.raises(ValueError, match="at least one antecedent"):
        Rule((), "A")
    with pytest.raises(ValueError, match="at least one rule"):
        MamdaniSystem([x], y, [])


def test_rule_strength_is_weight_times_min(cri_system: MamdaniSystem) -> None:
    x = [8.0, 5.0, 120.0, 1.0]
    d = cri_system.evaluate_with_details(x)
    mu = d.memberships
    for rule, s in zip(cri_system.rules, d.rule_strengths, strict=True):
        expected = rule.weight * min(mu[v][k] for v, k in rule.antecedents)
        assert s == pytest.approx(expected, abs=1e-12)
    for key, level in d.output_levels.items():
        own = [
            s
            for r, s in zip(cri_system.rules, d.rule_strengths, strict=True)
            if r.consequent == key
        ]
        assert level == pytest.approx(max(own, default=0.0), abs=1e-12)

    half = copy.deepcopy(CRI_SPEC)
    half["rule_sets"]["2"]["weight"] = 0.5
    dh = from_dict(half).evaluate_with_details(x)
    n1 = sum(1 for r in cri_system.rules if r.rule_set == "1")
    assert dh.rule_strengths[:n1] == pytest.approx(d.rule_strengths[:n1])
    assert dh.rule_strengths[n1:] == pytest.approx([0.5 * s for s in d.rule_strengths[n1:]])


def test_no_fire_returns_level_and_is_counted() -> None:
    # The input sets leave (0.4, 0.6) uncovered, so no rule can fire there.
    sysm = _one_input_system(
        (0.0, 0.0, 0.2, 0.4),
        (0.6, 0.8, 1.0, 1.0),
        (-1.0, 1.0),
        (-1.0, -1.0, -1.0, 0.0),
        (0.0, 1.0, 1.0, 1.0),
    )
    assert sysm.no_fire_count == 0
    assert sysm.evaluate([0.5]) == 0.0
    d = sysm.evaluate_with_details([0.5])
    assert not d.fired and d.output == 0.0
    assert sysm.evaluate_exact([0.5]) == 0.0
    assert sysm.no_fire_count == 3
    assert sysm.evaluate([0.1]) < 0.0 < sysm.evaluate([0.9])
    assert sysm.no_fire_count == 3


# ---------------------------------------------------------------------------------------------
# (b) Hand-computable cases
# ---------------------------------------------------------------------------------------------


def test_hand_computed_disjoint_clipped_triangles() -> None:
    # x = 0.25 on [0, 1]: low = 1 − x = 0.75, high = x = 0.25. Output on [0, 4]: A = tri(0, 1, 2)
    # and B = tri(2, 3, 4), disjoint. A triangle of base 2 and height 1 clipped at h is a
    # trapezoid of area h(2 − h), centred on its peak by symmetry: A → area 0.75·1.25 = 0.9375
    # at 1; B → area 0.25·1.75 = 0.4375 at 3. Centroid = (0.9375·1 + 0.4375·3) / 1.375 = 18/11.
    sysm = _one_input_system(
        (0.0, 0.0, 0.0, 1.0),
        (0.0, 1.0, 1.0, 1.0),
        (0.0, 4.0),
        (0.0, 1.0, 1.0, 2.0),
        (2.0, 3.0, 3.0, 4.0),
    )
    d = sysm.evaluate_with_details([0.25])
    assert d.output_levels == pytest.approx({"A": 0.75, "B": 0.25})
    assert sysm.evaluate_exact([0.25]) == pytest.approx(18 / 11, abs=1e-12)
    assert sysm.evaluate([0.25]) == pytest.approx(18 / 11, abs=1e-3 * 4.0)
    assert d.output == pytest.approx(sysm.evaluate([0.25]), abs=1e-12)


def test_hand_computed_overlap_uses_max_not_sum() -> None:
    # x = 0.25: low = 1 (shoulder core), high = 0.5. Output on [0, 3]: A = tri(0, 1, 2) at 1,
    # B = tri(1, 2, 3) clipped at 0.5. max(A, B') is: y = x on [0, 1]; y = 2 − x on [1, 1.5]
    # (A's fall meets B's rise and plateau at (1.5, 0.5)); 0.5 on [1.5, 2.5]; y = 3 − x on
    # [2.5, 3]. Areas 1/2 + 3/8 + 1/2 + 1/8 = 3/2. Moments ∫x·y: 1/3 + 11/24 + 1 + 1/3 =
    # 17/8. Centroid = (17/8)/(3/2) = 17/12. Summing the sets instead would give 1.5 − 1/18.
    sysm = _one_input_system(
        (0.0, 0.0, 0.5, 1.0),
        (0.0, 0.5, 1.0, 1.0),
        (0.0, 3.0),
        (0.0, 1.0, 1.0, 2.0),
        (1.0, 2.0, 2.0, 3.0),
    )
    assert sysm.evaluate_with_details([0.25]).output_levels == pytest.approx({"A": 1.0, "B": 0.5})
    assert sysm.evaluate_exact([0.25]) == pytest.approx(17 / 12, abs=1e-12)
    # Only one level-dependent kink (B's clip point at 2.5) falls inside a grid cell.
    assert sysm.evaluate([0.25]) == pytest.approx(17 / 12, abs=1e-5)


def test_grid_centroid_error_within_documented_budget() -> None:
    # One input per output set drives each clip level directly. Sparse vectors with levels
    # down to 1e-6 are the worst case (a lone, thin clipped set whose feet fall inside cells).
    out = from_dict(CRI_SPEC).output
    ins = [
        FuzzyVariable(f"x{k}", (0.0, 1.0), {"on": Trapezoid(0.0, 1.0, 1.0, 1.0)}) for k in range(5)
    ]
    rules = [Rule(((f"x{k}", "on"),), key) for k, key in enumerate(out.sets)]
    sysm = MamdaniSystem(ins, out, rules)
    rng = np.random.default_rng(2024)
    levels = rng.random((4000, 5))
    levels[rng.random(levels.shape) < 0.4] = 0.0
    tiny = rng.random(levels.shape) < 0.2
    levels[tiny] = 10.0 ** rng.uniform(-6.0, -1.0, tiny.sum())
    levels[levels.max(axis=1) == 0.0, 2] = 0.3
    err = max(abs(sysm.evaluate(lv) - exact_centroid(out, lv)) for lv in levels.tolist())
    step = out.width / (DEFAULT_RESOLUTION - 1)
    assert err < 0.3 * step
    assert err < 1e-3 * out.width


def test_fast_and_vectorized_paths_agree(cri_system: MamdaniSystem) -> None:
    # evaluate() (Python floats) and evaluate_with_details() (numpy tables) share only the grid.
    for x in np.vstack([random_inputs(500, 11), grid_inputs()[:300]]).tolist():
        d = cri_system.evaluate_with_details(x)
        assert cri_system.evaluate(x) == pytest.approx(d.output, abs=1e-12)
        var_sets = zip(cri_system.inputs, d.inputs, strict=True)
        for var, xv in var_sets:
            for key, t in var.sets.items():
                assert d.memberships[var.name][key] == pytest.approx(t.membership(xv), abs=1e-12)
    assert cri_system.no_fire_count == 0  # these sets cover every universe


# ---------------------------------------------------------------------------------------------
# from_dict
# ---------------------------------------------------------------------------------------------


def test_from_dict_expands_table_5_1(cri_system: MamdaniSystem) -> None:
    assert cri_system.input_names == ("inclination", "accel_xy", "flip_angle", "omega_xy")
    assert cri_system.rule_sets == ("1", "2")
    assert len(cri_system.rules) == 5 * 4 + 3 * 3
    got = {(r.rule_set, r.antecedents): r.consequent for r in cri_system.rules}
    for row, cells in RULE_SET_1.items():
        for col, out in cells.items():
            assert got[("1", (("inclination", col), ("accel_xy", row)))] == out
    assert got[("2", (("flip_angle", "sideways"), ("omega_xy", "high")))] == "L"
    assert got[("1", (("inclination", "toward_steep"), ("accel_xy", "medium")))] == "TB"
    assert all(r.weight == 1.0 for r in cri_system.rules)
    assert cri_system.inputs[2].unit == "deg" and cri_system.inputs[3].unit == "rad/s"


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda s: s["rule_sets"]["2"]["table"]["high"].pop("sideways"), r"blank"),
        (lambda s: s["rule_sets"]["2"]["table"]["high"].update(sideways=""), r"blank"),
        (lambda s: s["rule_sets"]["2"]["table"].pop("medium"), r"row 'medium'.*missing"),
        (lambda s: s["rule_sets"]["1"]["table"]["low"].update(upright="XX"), r"'XX'"),
        (lambda s: s["rule_sets"]["1"]["table"]["low"].update(uprite="L"), r"'uprite'"),
        (lambda s: s["rule_sets"]["1"]["table"].update(huge={}), r"row 'huge'"),
        (lambda s: s["rule_sets"]["1"].update(inputs=["inclination", "acc"]), r"'acc'"),
        (lambda s: s["rule_sets"]["1"].update(weigth=0.5), r"unknown key.*weigth"),
        (lambda s: s["rule_sets"]["1"].update(weight=2.0), r"weight"),
        (lambda s: s["inputs"]["accel_xy"].update(universe=[0.0]), r"universe"),
        (lambda s: s["output"].pop("name"), r"missing key.*name"),
    ],
)
def test_from_dict_rejects_bad_data(edit: Any, match: str) -> None:
    spec = copy.deepcopy(CRI_SPEC)
    edit(spec)
    with pytest.raises(ValueError, match=match):
        from_dict(spec)


def test_rule_set_selection(cri_system: MamdaniSystem) -> None:
    only1 = from_dict(CRI_SPEC, rule_sets=["1"])
    only2 = cri_system.with_rule_sets(["2"])
    assert {r.rule_set for r in only1.rules} == {"1"} and len(only1.rules) == 20
    assert {r.rule_set for r in only2.rules} == {"2"} and len(only2.rules) == 9
    n1 = len(only1.rules)
    via_subset = cri_system.subset(range(n1))
    for x in random_inputs(50, 3).tolist():
        assert via_subset.evaluate(x) == only1.evaluate(x)
    with pytest.raises(ValueError, match="unknown rule set"):
        cri_system.with_rule_sets(["3"])
    with pytest.raises(ValueError, match="not defined"):
        from_dict(CRI_SPEC, rule_sets=["3"])
    with pytest.raises(ValueError, match="out of range"):
        cri_system.subset([0, 99])
    # The three combinations compared in §5.5.4 give different CRIs.
    xs = random_inputs(500, 5).tolist()
    both = np.array([cri_system.evaluate(x) for x in xs])
    one = np.array([only1.evaluate(x) for x in xs])
    two = np.array([only2.evaluate(x) for x in xs])
    assert np.max(np.abs(both - one)) > 0.2 and np.max(np.abs(both - two)) > 0.2
    assert np.mean(np.abs(both - one) > 1e-6) > 0.5 and np.mean(np.abs(both - two) > 1e-6) > 0.5


# ---------------------------------------------------------------------------------------------
# CRI signs follow Table 5–1
# ---------------------------------------------------------------------------------------------

TB_CENTROID = 5.0 / 6.0  # triangle (0.5, 1, 1): centroid (0.5 + 1 + 1) / 3


@pytest.mark.parametrize(
    ("x", "expected"),
    [
        # Steep toward, high accel, flipping toward, high ω: every rule firing says TB.
        ([40.0, 9.0, 170.0, 2.8], TB_CENTROID),
        ([-40.0, 9.0, 10.0, 2.8], -TB_CENTROID),
        # Upright, very low accel, low ω: all L, symmetric about 0.
        ([0.0, 0.2, 90.0, 0.1], 0.0),
    ],
)
def test_cri_extremes(cri_system: MamdaniSystem, x: list[float], expected: float) -> None:
    assert cri_system.evaluate(x) == pytest.approx(expected, abs=1e-9)
    assert cri_system.evaluate_exact(x) == pytest.approx(expected, abs=1e-12)


def test_cri_sign_follows_the_tables(cri_system: MamdaniSystem) -> None:
    # Steep toward + high accel, flipping toward with high ω → near TB; mirrored → near AB.
    assert cri_system.evaluate([35.0, 8.0, 150.0, 2.5]) > 0.75
    assert cri_system.evaluate([-35.0, 8.0, 30.0, 2.5]) < -0.75
    # Flipping sideways: rule set 2 says L with equal weight, which pulls the CRI toward 0
    # but does not flip its sign.
    assert 0.2 < cri_system.evaluate([35.0, 8.0, 90.0, 1.5]) < 0.5
    assert -0.5 < cri_system.evaluate([-35.0, 8.0, 90.0, 1.5]) < -0.2
    # Mild toward + low accel → TS region; mirrored → AS.
    assert 0.2 < cri_system.evaluate([12.0, 1.75, 90.0, 0.1]) < 0.6
    assert -0.6 < cri_system.evaluate([-12.0, 1.75, 90.0, 0.1]) < -0.2
    # Very low accel and low ω: level whatever the inclination and flip direction.
    for incl in (-40.0, -10.0, 10.0, 40.0):
        for eta in (10.0, 170.0):
            assert cri_system.evaluate([incl, 0.2, eta, 0.1]) == pytest.approx(0.0, abs=1e-9)
    # The Table 5–3 experimental means (N-1..N-7 and N-8..N-22) give the thesis's CRI signs.
    assert cri_system.evaluate([-4.3, 5.2, 63.0, 0.55]) < -0.1
    assert cri_system.evaluate([5.7, 6.2, 102.0, 0.79]) > 0.1
    # Mirror symmetry of Table 5–1 and of these sets: CRI(−ζ, η → 180° − η) = −CRI.
    for x in random_inputs(200, 9).tolist():
        mirrored = [-x[0], x[1], 180.0 - x[2], x[3]]
        assert cri_system.evaluate(mirrored) == pytest.approx(-cri_system.evaluate(x), abs=2e-3)


# ---------------------------------------------------------------------------------------------
# (c) Against scikit-fuzzy
# ---------------------------------------------------------------------------------------------


def _skfuzzy_universe(lo: float, hi: float, sets: dict[str, list[float]], n: int) -> np.ndarray:
    # skfuzzy samples each membership function on its universe and interpolates linearly
    # between samples, so the vertices must be samples or its sets are not the sets we mean.
    verts = [v for s in sets.values() for v in s if lo <= v <= hi]
    return np.unique(np.concatenate([np.linspace(lo, hi, n), verts]))


class SkfuzzyCri:
    """The same system in skfuzzy's control API, built from the same plain-data spec.

    The control API expresses everything honestly, so it is used rather than skfuzzy's
    lower-level functions: AND = fmin, accumulation = fmax, rule weights through
    ``term % weight`` (activation = firing × weight, then clip), centroid defuzzification over
    the consequent universe, and ``clip_to_bounds=True`` clamps inputs to the universes like
    ours. Its centroid adds the clip points to the sampled universe and integrates the
    piecewise-linear result exactly, so with ``n`` samples per universe it is an independent
    reference finer than our grid. Requires scikit-fuzzy and networkx.
    """

    def __init__(
        self, spec: dict[str, Any], rule_sets: list[str] | None = None, n: int = 2001
    ) -> None:
        import skfuzzy
        from skfuzzy import control as ctrl

        ants = {}
        for name, var in spec["inputs"].items():
            lo, hi = var["universe"]
            ant = ctrl.Antecedent(_skfuzzy_universe(lo, hi, var["sets"], n), name)
            for key, v in var["sets"].items():
                ant[key] = skfuzzy.trapmf(ant.universe, v)
            ants[name] = ant
        out = spec["output"]
        lo, hi = out["universe"]
        con = ctrl.Consequent(
            _skfuzzy_universe(lo, hi, out["sets"], n), out["name"], defuzzify_method="centroid"
        )
        for key, v in out["sets"].items():
            con[key] = skfuzzy.trapmf(con.universe, v)
        rules = []
        used: set[str] = set()
        for label, rs in spec["rule_sets"].items():
            if rule_sets is not None and label not in rule_sets:
                continue
            col, row = rs["inputs"]
            used.update((col, row))
            w = float(rs.get("weight", 1.0))
            for row_set, cells in rs["table"].items():
                for col_set, out_set in cells.items():
                    rule = ctrl.Rule(ants[col][col_set] & ants[row][row_set], con[out_set] % w)
                    rules.append(rule)
        self.sim = ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules), clip_to_bounds=True)
        # skfuzzy refuses inputs that no rule reads (one rule set alone reads two of four).
        self.inputs = [(i, name) for i, name in enumerate(spec["inputs"]) if name in used]
        self.output = out["name"]

    def evaluate(self, x: list[float]) -> float:
        for i, name in self.inputs:
            self.sim.input[name] = float(x[i])
        self.sim.compute()
        return float(self.sim.output[self.output])


@pytest.fixture(scope="module")
def skf() -> None:
    pytest.importorskip("skfuzzy")
    pytest.importorskip("networkx")  # skfuzzy.control imports it but does not declare it


# skfuzzy 0.5 calls np.maximum with a positional out argument, deprecated by numpy 2.
pytestmark = pytest.mark.filterwarnings(
    "ignore:Passing more than 2 positional arguments:DeprecationWarning"
)


RULE_SETS = [None, ["1"], ["2"]]
RULE_SET_IDS = ["both", "only1", "only2"]


def _agree_with_skfuzzy(rule_sets: list[str] | None, n_random: int, n_grid: int) -> None:
    ours = from_dict(CRI_SPEC, rule_sets=rule_sets)
    ref = SkfuzzyCri(CRI_SPEC, rule_sets)
    # random points, clamped ones, and vertex/kink ones (skfuzzy takes ~10 ms a point)
    xs = np.vstack([random_inputs(n_random, 42), grid_inputs()[:n_grid]]).tolist()
    diffs = np.array([ours.evaluate(x) - ref.evaluate(x) for x in xs])
    worst = int(np.argmax(np.abs(diffs)))
    assert np.max(np.abs(diffs)) < SKFUZZY_TOL, (xs[worst], diffs[worst])
    # Typical agreement is far tighter than the budget; a systematic offset would show here.
    assert abs(float(np.mean(diffs))) < 1e-4


@pytest.mark.parametrize("rule_sets", RULE_SETS, ids=RULE_SET_IDS)
def test_matches_skfuzzy(skf: None, rule_sets: list[str] | None) -> None:
    """250 points a rule set: 150 at vertices and kinks of the sets, 100 random ones."""
    _agree_with_skfuzzy(rule_sets, n_random=100, n_grid=150)


@pytest.mark.slow
@pytest.mark.parametrize("rule_sets", RULE_SETS, ids=RULE_SET_IDS)
def test_matches_skfuzzy_in_full(skf: None, rule_sets: list[str] | None) -> None:
    """750 points a rule set (2250 in all)."""
    _agree_with_skfuzzy(rule_sets, n_random=500, n_grid=250)


def test_skfuzzy_rule_weights_agree(skf: None) -> None:
    spec = copy.deepcopy(CRI_SPEC)
    spec["rule_sets"]["1"]["weight"] = 0.7
    spec["rule_sets"]["2"]["weight"] = 0.4
    ours = from_dict(spec)
    ref = SkfuzzyCri(spec)
    xs = random_inputs(150, 8).tolist()
    diffs = [ours.evaluate(x) - ref.evaluate(x) for x in xs]
    assert max(abs(d) for d in diffs) < SKFUZZY_TOL
    plain = from_dict(CRI_SPEC)
    assert max(abs(ours.evaluate(x) - plain.evaluate(x)) for x in xs) > 0.05


def test_from_dict_systems_of_one_spec_are_independent_and_equal_a_new_build() -> None:
    """from_dict builds a spec once per process and hands out copies: each gives the numbers
    of a system constructed anew, and has its own buffers and no-fire count."""
    from crp_onboard.fuzzy import _from_dict

    a, b = from_dict(CRI_SPEC), from_dict(copy.deepcopy(CRI_SPEC))
    built = _from_dict(CRI_SPEC, None, DEFAULT_RESOLUTION, 0.0)
    assert a is not b and a._agg_buf is not b._agg_buf and a._clip_buf is not b._clip_buf
    xs = np.vstack([random_inputs(300, seed=11), grid_inputs()[:300]])
    got_a = [a.evaluate(x) for x in xs]
    got_b = [b.evaluate(x) for x in xs[::-1]][::-1]  # another order: no state carried over
    want = [built.evaluate(x) for x in xs]
    assert got_a == want and got_b == want
    # a rule subset of the same spec is its own system, not the full one
    rs1 = from_dict(CRI_SPEC, rule_sets=["1"])
    assert len(rs1.rules) < len(a.rules) and len(from_dict(CRI_SPEC).rules) == len(a.rules)
    before = b.no_fire_count
    a.no_fire_count += 3
    assert b.no_fire_count == before and from_dict(CRI_SPEC).no_fire_count == 0
