"""Type-1 Mamdani fuzzy inference for the Collision Characterization phase (thesis §5.3.3).

The thesis feeds four collision response indicators (§5.3.1) into a Mamdani fuzzy logic process
(FLP) whose crisp output is the Collision Response Intensity, CRI ∈ [−1, 1] (§5.3.2). It calls
the process "type-2", but every set it describes is an ordinary triangle or trapezoid with crisp
degrees of membership, so this module implements type-1 Mamdani inference:

* fuzzification (Step 1): piecewise-linear :class:`Trapezoid` sets (a triangle is ``b == c``);
* inference (Step 2): AND = min, a rule fires at ``weight × min(antecedent memberships)``,
  implication = min (the consequent set is clipped at the firing strength), aggregation = max
  over all rules; the two rule sets of Table 5–1 are "weighted equally", i.e. every rule has
  weight 1;
* defuzzification (Step 3): centroid of the aggregated set over the output universe.

Units are those of the variables (the CRI variables use deg, g, deg and rad/s for inputs 1-4 and
a dimensionless output); this module never converts them.

Speed. :meth:`MamdaniSystem.evaluate` runs at the indicator rate inside the flight process, so
everything that does not depend on the crisp inputs is precomputed: the output sets sampled on a
fixed grid together with exact piecewise-linear integration weights, and the rule tables. At run
time the handful of memberships and rule strengths are computed with plain Python floats (numpy
call overhead on arrays of 15-30 elements costs more than the arithmetic), and numpy is used for
the one step that is array-sized: clipping the sampled output sets and taking their centroid.

Imports only the standard library and numpy (the package must install on a small ARM board).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

__all__ = [
    "DEFAULT_RESOLUTION",
    "Evaluation",
    "FuzzyVariable",
    "MamdaniSystem",
    "Rule",
    "Trapezoid",
    "exact_centroid",
    "from_dict",
]

#: Default number of uniform grid points across the output universe (grid step = width / 1000).
#: See :class:`MamdaniSystem` for the resulting centroid error (≈ 2.5e-4 of the width).
DEFAULT_RESOLUTION = 1001


# --------------------------------------------------------------------------------------------
# Fuzzy sets and variables (Step 1, Figures 5–4 and 5–5)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Trapezoid:
    """A trapezoidal fuzzy set with vertices ``a ≤ b ≤ c ≤ d`` (in the unit of its variable).

    Membership rises linearly from 0 at ``a`` to 1 at ``b``, is 1 on ``[b, c]`` and falls
    linearly to 0 at ``d``. A triangle is ``b == c``. A vertical edge is a shoulder: ``a == b``
    means membership 1 for every ``x ≤ b`` (left shoulder) and ``c == d`` means membership 1 for
    every ``x ≥ c`` (right shoulder). :class:`FuzzyVariable` only accepts shoulders at the ends
    of its universe, where they make an indicator at or beyond the edge fully a member of the
    extreme set; a vertical edge inside the universe would be a crisp step that lets sensor
    noise flip the CRI.

    ``name`` is only a label for error messages.
    """

    a: float
    b: float
    c: float
    d: float
    name: str = ""

    def __post_init__(self) -> None:
        label = self.name or "<unnamed>"
        vertices = (self.a, self.b, self.c, self.d)
        for v in vertices:
            if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
                raise ValueError(f"fuzzy set {label!r}: vertices must be numbers, got {vertices!r}")
        if not all(math.isfinite(v) for v in vertices):
            raise ValueError(f"fuzzy set {label!r}: vertices must be finite, got {vertices!r}")
        if not (self.a <= self.b <= self.c <= self.d):
            raise ValueError(
                f"fuzzy set {label!r}: vertices must satisfy a <= b <= c <= d, "
                f"got (a, b, c, d) = {vertices!r}"
            )
        if self.a == self.d:
            raise ValueError(
                f"fuzzy set {label!r}: zero-width set (a == d == {self.a!r}); a singleton is "
                "not a triangle or trapezoid"
            )
        # Plain floats keep the hot path free of numpy scalar arithmetic.
        for attr, v in zip("abcd", vertices, strict=True):
            object.__setattr__(self, attr, float(v))

    @classmethod
    def triangle(cls, a: float, b: float, c: float, name: str = "") -> Trapezoid:
        """A triangle with feet ``a``, ``c`` and peak ``b``."""
        return cls(a, b, b, c, name)

    @property
    def is_left_shoulder(self) -> bool:
        """True when ``a == b``: membership 1 for every ``x ≤ b``."""
        return self.a == self.b

    @property
    def is_right_shoulder(self) -> bool:
        """True when ``c == d``: membership 1 for every ``x ≥ c``."""
        return self.c == self.d

    def membership(self, x: float) -> float:
        """Degree of membership ∈ [0, 1] of the crisp value ``x`` (unit of the variable)."""
        if x < self.b:
            if x <= self.a:
                return 1.0 if self.a == self.b else 0.0
            return (x - self.a) / (self.b - self.a)
        if x <= self.c:
            return 1.0
        if x >= self.d:
            return 1.0 if self.c == self.d else 0.0
        return (self.d - x) / (self.d - self.c)

    def _linear_form(self) -> tuple[float, float, float, float]:
        """(sr, or, sf, of) with membership = clip(min(x·sr + or, x·sf + of), 0, 1).

        A shoulder's edge becomes the constant 1 (slope 0), so the same two multiply-adds serve
        every set in the hot path.
        """
        if self.a == self.b:
            sr, o_r = 0.0, 1.0
        else:
            sr = 1.0 / (self.b - self.a)
            o_r = -self.a * sr
        if self.c == self.d:
            sf, of = 0.0, 1.0
        else:
            sf = -1.0 / (self.d - self.c)
            of = -self.d * sf
        return sr, o_r, sf, of


@dataclass(frozen=True, eq=False)
class FuzzyVariable:
    """A linguistic variable: a name, a universe ``(lo, hi)`` in ``unit``, and ordered sets.

    Crisp inputs outside the universe are clamped to it before fuzzification: an indicator
    beyond the designed range counts as the extreme set (e.g. an acceleration above the top of
    the input-2 universe is fully "high"), rather than falling off every set and firing no rule.

    Validation: ``lo < hi``; at least one set; every set's core ``[b, c]`` touches the universe;
    a left shoulder (``a == b``) only at or below ``lo`` and a right shoulder (``c == d``) only
    at or above ``hi``.
    """

    name: str
    universe: tuple[float, float]
    sets: Mapping[str, Trapezoid]
    unit: str = ""

    def __post_init__(self) -> None:
        name = self.name
        if not isinstance(name, str) or not name:
            raise ValueError(f"fuzzy variable name must be a non-empty string, got {name!r}")
        try:
            lo, hi = (float(v) for v in self.universe)
        except (TypeError, ValueError):
            raise ValueError(
                f"fuzzy variable {name!r}: universe must be (lo, hi), got {self.universe!r}"
            ) from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(
                f"fuzzy variable {name!r}: universe must be finite with lo < hi, "
                f"got {self.universe!r}"
            )
        if not isinstance(self.sets, Mapping) or not self.sets:
            raise ValueError(f"fuzzy variable {name!r}: needs at least one fuzzy set")
        for key, t in self.sets.items():
            where = f"fuzzy variable {name!r}, set {key!r}"
            if not isinstance(key, str) or not key:
                raise ValueError(f"fuzzy variable {name!r}: set names must be non-empty strings")
            if not isinstance(t, Trapezoid):
                raise ValueError(f"{where}: expected a Trapezoid, got {type(t).__name__}")
            if t.b > hi or t.c < lo:
                raise ValueError(
                    f"{where}: core [b, c] = [{t.b}, {t.c}] lies outside the universe [{lo}, {hi}]"
                )
            if t.a == t.b and t.a > lo:
                raise ValueError(
                    f"{where}: vertical left edge at a == b == {t.a} inside the universe "
                    f"[{lo}, {hi}]; a left shoulder must have a == b <= {lo}"
                )
            if t.c == t.d and t.d < hi:
                raise ValueError(
                    f"{where}: vertical right edge at c == d == {t.d} inside the universe "
                    f"[{lo}, {hi}]; a right shoulder must have c == d >= {hi}"
                )
        object.__setattr__(self, "universe", (lo, hi))
        object.__setattr__(self, "sets", MappingProxyType(dict(self.sets)))

    @property
    def lo(self) -> float:
        """Lower end of the universe."""
        return self.universe[0]

    @property
    def hi(self) -> float:
        """Upper end of the universe."""
        return self.universe[1]

    @property
    def width(self) -> float:
        """``hi − lo``."""
        return self.universe[1] - self.universe[0]

    @property
    def set_names(self) -> tuple[str, ...]:
        """Set names in definition order."""
        return tuple(self.sets)

    def clamp(self, x: float) -> float:
        """``x`` clamped to the universe (NaN raises ValueError: it is not beyond any edge)."""
        if x != x:
            raise ValueError(f"fuzzy variable {self.name!r}: input is NaN")
        return min(max(float(x), self.lo), self.hi)

    def memberships(self, x: float) -> dict[str, float]:
        """Degree of membership of the clamped crisp value in every set."""
        v = self.clamp(x)
        return {key: t.membership(v) for key, t in self.sets.items()}


# --------------------------------------------------------------------------------------------
# Rules (Step 2, Table 5–1)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Rule:
    """IF ``var₁ is set₁`` AND ... THEN output is ``consequent``, with a weight ∈ [0, 1].

    Firing strength = ``weight × min(memberships of the antecedents)``. ``rule_set`` is a label
    (e.g. "1" or "2" for the two tables of Table 5–1) so that a system can be restricted to one
    rule set, as in the thesis's §5.5.4 comparison of both/only-1/only-2.
    """

    antecedents: tuple[tuple[str, str], ...]
    consequent: str
    weight: float = 1.0
    rule_set: str = ""

    def __post_init__(self) -> None:
        try:
            ante = tuple((str(v), str(s)) for v, s in self.antecedents)
        except (TypeError, ValueError):
            raise ValueError(
                f"rule {self.antecedents!r} -> {self.consequent!r}: antecedents must be "
                "(variable, set) pairs"
            ) from None
        object.__setattr__(self, "antecedents", ante)
        if not ante:
            raise ValueError(f"rule -> {self.consequent!r}: needs at least one antecedent")
        w = self.weight
        if isinstance(w, bool) or not isinstance(w, int | float) or not (0.0 <= w <= 1.0):
            cond = " AND ".join(f"{v} is {s}" for v, s in ante)
            raise ValueError(
                f"rule IF {cond} THEN {self.consequent}: weight must be a number in [0, 1], "
                f"got {w!r}"
            )
        object.__setattr__(self, "weight", float(w))

    def __str__(self) -> str:
        cond = " AND ".join(f"{v} is {s}" for v, s in self.antecedents)
        tail = f" (rule set {self.rule_set})" if self.rule_set else ""
        return f"IF {cond} THEN {self.consequent} [weight {self.weight:g}]{tail}"


# --------------------------------------------------------------------------------------------
# Exact centroid of clipped, max-aggregated piecewise-linear sets (reference)
# --------------------------------------------------------------------------------------------


def _segment_integrals(x1: float, y1: float, x2: float, y2: float) -> tuple[float, float]:
    """Area and first moment of the line from (x1, y1) to (x2, y2) over [x1, x2]."""
    dx = x2 - x1
    return 0.5 * dx * (y1 + y2), dx * (y1 * (2.0 * x1 + x2) + y2 * (x1 + 2.0 * x2)) / 6.0


def exact_centroid(output: FuzzyVariable, levels: Sequence[float]) -> float | None:
    """Exact centroid of ``max_k min(levels[k], set_k(x))`` over the output universe.

    ``levels`` holds one clip level per output set, in ``output.sets`` order. Returns None when
    the aggregated set is empty. The aggregated function is piecewise linear; its kinks are the
    set vertices, the clip points, and the crossings of two clipped sets. Between consecutive
    kinks it is a straight line, so the area and moment are integrated exactly segment by
    segment. This is the reference against which the grid of :class:`MamdaniSystem` is
    checked; it is plain Python and not meant for the flight loop.
    """
    sets = list(output.sets.values())
    if len(levels) != len(sets):
        raise ValueError(f"expected {len(sets)} levels, got {len(levels)}")
    lo, hi = output.universe
    active = [(t, float(h)) for t, h in zip(sets, levels, strict=True) if h > 0.0]
    if not active:
        return None

    def clipped(t: Trapezoid, h: float, x: float) -> float:
        m = t.membership(x)
        return m if m < h else h

    knots = {lo, hi}
    for t, h in active:
        knots.update((t.a, t.b, t.c, t.d))
        if t.a < t.b and h < 1.0:
            knots.add(t.a + h * (t.b - t.a))
        if t.c < t.d and h < 1.0:
            knots.add(t.d - h * (t.d - t.c))
    pts = sorted(k for k in knots if lo <= k <= hi)

    # Every clipped set is linear between consecutive knots, so two of them can cross at most
    # once inside an interval: add each crossing where their difference changes sign.
    refined = [pts[0]]
    for p, q in itertools.pairwise(pts):
        fp = [clipped(t, h, p) for t, h in active]
        fq = [clipped(t, h, q) for t, h in active]
        cross = []
        for i in range(len(active)):
            for j in range(i + 1, len(active)):
                dp, dq = fp[i] - fp[j], fq[i] - fq[j]
                if dp * dq < 0.0:
                    cross.append(p + (q - p) * dp / (dp - dq))
        refined.extend(sorted(cross))
        refined.append(q)

    area = moment = 0.0
    y_prev = max(clipped(t, h, refined[0]) for t, h in active)
    for x1, x2 in itertools.pairwise(refined):
        y2 = max(clipped(t, h, x2) for t, h in active)
        da, dm = _segment_integrals(x1, y_prev, x2, y2)
        area += da
        moment += dm
        y_prev = y2
    if area <= 0.0:
        return None
    return moment / area


# --------------------------------------------------------------------------------------------
# The inference system
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Evaluation:
    """Everything :meth:`MamdaniSystem.evaluate_with_details` computed, for debugging and tests.

    ``inputs`` are the crisp inputs after clamping (units of the variables); ``memberships``
    maps variable → set → degree; ``rule_strengths`` are the firing strengths (weight applied)
    in rule order; ``output_levels`` the clip level of each output set (max over its rules);
    ``fired`` is False when every strength is 0, in which case ``output`` is the system's
    ``no_fire_output``.
    """

    inputs: tuple[float, ...]
    memberships: dict[str, dict[str, float]]
    rule_strengths: tuple[float, ...]
    output_levels: dict[str, float]
    fired: bool
    output: float


class MamdaniSystem:
    """Type-1 Mamdani inference: min AND, min implication, max aggregation, centroid.

    Parameters
    ----------
    inputs:
        Input variables; crisp inputs are passed to :meth:`evaluate` in this order.
    output:
        Output variable (for the CRP: the CRI on [−1, 1], sets AB, AS, L, TS, TB of
        Figure 5–5).
    rules:
        The rules; each antecedent and consequent must name a variable and set defined above,
        or ValueError names the rule.
    resolution:
        Number of uniform grid points across the output universe (≥ 11). The centroid is
        taken on that grid merged with every vertex of every output set and every crossing of
        two output-set edges, with weights that integrate a piecewise-linear function exactly.
        The only error left comes from the kinks whose position depends on the firing levels
        (clip points, and a clip plateau meeting another set's edge), each confined to one grid
        cell, where a clip point can misplace at most about half a cell of area at its level.
        Measured against :func:`exact_centroid` over 20 000 random level vectors (sparse, with
        levels down to 1e-6, where a lone clipped set is worst), the error is about a quarter
        of the grid step (0.25-0.27 × step for 51-1001 points): 2.5e-4 of the universe width at
        the default 1001 points, 4× inside the 1e-3-of-width budget. It grows linearly with
        the step, so 401 points is the coarsest grid that still meets the budget (201 does
        not).
    no_fire_output:
        The "centroid of nothing": the output when no rule fires (every firing strength 0),
        e.g. for an input combination that no set covers. 0.0 is Level on the CRI scale, i.e.
        no re-orientation bias. Each such evaluation increments :attr:`no_fire_count`.

    Not thread-safe: :meth:`evaluate` reuses preallocated buffers.
    """

    def __init__(
        self,
        inputs: Sequence[FuzzyVariable],
        output: FuzzyVariable,
        rules: Sequence[Rule],
        resolution: int = DEFAULT_RESOLUTION,
        no_fire_output: float = 0.0,
    ) -> None:
        self.inputs: tuple[FuzzyVariable, ...] = tuple(inputs)
        self.output = output
        self.rules: tuple[Rule, ...] = tuple(rules)
        if not self.inputs:
            raise ValueError("MamdaniSystem needs at least one input variable")
        for v in (*self.inputs, output):
            if not isinstance(v, FuzzyVariable):
                raise ValueError(f"expected FuzzyVariable, got {type(v).__name__}")
        names = [v.name for v in self.inputs]
        if len(set(names)) != len(names):
            raise ValueError(f"input variable names must be unique, got {names}")
        if output.name in names:
            raise ValueError(f"output variable {output.name!r} has the name of an input")
        if not self.rules:
            raise ValueError("MamdaniSystem needs at least one rule")
        for r_i, rule in enumerate(self.rules):
            if not isinstance(rule, Rule):
                raise ValueError(f"rule {r_i}: expected Rule, got {type(rule).__name__}")
        if isinstance(resolution, bool) or not isinstance(resolution, int) or resolution < 11:
            raise ValueError(f"resolution must be an int >= 11, got {resolution!r}")
        self.resolution = resolution
        nfo = float(no_fire_output)
        if not (output.lo <= nfo <= output.hi):
            raise ValueError(
                f"no_fire_output {nfo} lies outside the output universe {output.universe}"
            )
        self.no_fire_output = nfo
        #: Number of evaluations (any method) in which no rule fired.
        self.no_fire_count = 0

        # ---- flat index of all input sets: membership vector layout -------------------------
        set_index: dict[tuple[str, str], int] = {}
        set_input: list[int] = []
        forms: list[tuple[float, float, float, float]] = []
        for i, var in enumerate(self.inputs):
            for key, t in var.sets.items():
                set_index[(var.name, key)] = len(forms)
                set_input.append(i)
                forms.append(t._linear_form())
        n_sets = len(forms)
        self._n_sets = n_sets
        out_index = {key: k for k, key in enumerate(output.sets)}

        # ---- rule tables (validated) ----------------------------------------------------------
        n_ante = max(2, max(len(r.antecedents) for r in self.rules))
        ante = np.full((len(self.rules), n_ante), n_sets, dtype=np.intp)  # pad → constant 1
        cons = np.empty(len(self.rules), dtype=np.intp)
        weights = np.empty(len(self.rules), dtype=float)
        for r_i, rule in enumerate(self.rules):
            for j, (vname, sname) in enumerate(rule.antecedents):
                if vname not in names:
                    raise ValueError(f"rule {r_i} ({rule}): unknown input variable {vname!r}")
                if (vname, sname) not in set_index:
                    raise ValueError(
                        f"rule {r_i} ({rule}): variable {vname!r} has no set {sname!r}"
                    )
                ante[r_i, j] = set_index[(vname, sname)]
            if rule.consequent not in out_index:
                raise ValueError(
                    f"rule {r_i} ({rule}): output {output.name!r} has no set {rule.consequent!r}"
                )
            cons[r_i] = out_index[rule.consequent]
            weights[r_i] = rule.weight
        #: (n_rules, n_antecedents) flat input-set indices; index n_sets is the constant-1 pad.
        self.rule_antecedents = ante
        #: (n_rules,) output-set index of each rule's consequent.
        self.rule_consequents = cons
        #: (n_rules,) rule weights.
        self.rule_weights = weights
        #: (n_sets,) input index of each flat set.
        self.set_inputs = np.asarray(set_input, dtype=np.intp)
        self._set_slopes = np.array([[f[0] for f in forms], [f[2] for f in forms]])
        self._set_offsets = np.array([[f[1] for f in forms], [f[3] for f in forms]])
        self._lo = np.array([v.lo for v in self.inputs])
        self._hi = np.array([v.hi for v in self.inputs])

        # ---- hot-path copies as plain Python objects ------------------------------------------
        self._fuzz = tuple(
            (v.lo, v.hi, tuple(forms[k] for k in range(n_sets) if set_input[k] == i))
            for i, v in enumerate(self.inputs)
        )
        self._rules_py = tuple(
            (tuple(int(a) for a in ante[r]), float(weights[r]), int(cons[r]))
            for r in range(len(self.rules))
        )
        self._rules2 = (
            tuple((a[0], a[1], w, k) for a, w, k in self._rules_py) if n_ante == 2 else None
        )
        self._n_inputs = len(self.inputs)
        self._n_out = len(output.sets)

        # ---- output grid and centroid weights -------------------------------------------------
        grid = self._output_grid()
        self.grid = grid
        self._grid_sets = np.array([[t.membership(g) for g in grid] for t in output.sets.values()])
        dx = np.diff(grid)
        w_area = np.zeros_like(grid)
        w_area[:-1] += 0.5 * dx
        w_area[1:] += 0.5 * dx
        w_moment = np.zeros_like(grid)
        w_moment[:-1] += dx * (2.0 * grid[:-1] + grid[1:]) / 6.0
        w_moment[1:] += dx * (grid[:-1] + 2.0 * grid[1:]) / 6.0
        self._weights = np.ascontiguousarray(np.vstack([w_area, w_moment]))
        self._levels_col = np.zeros((self._n_out, 1))
        self._clip_buf = np.empty_like(self._grid_sets)
        self._agg_buf = np.empty(grid.size)

    # ---- construction helpers -----------------------------------------------------------------

    def _output_grid(self) -> np.ndarray:
        """Uniform grid ∪ output-set vertices ∪ crossings of two output-set edges.

        Those are all kinks of the aggregated set whose position does not depend on the firing
        levels; putting them on the grid leaves only the level-dependent kinks inside cells.
        """
        lo, hi = self.output.universe
        pts = [np.linspace(lo, hi, self.resolution)]
        edges: list[tuple[float, float, float, float]] = []  # (slope, offset, x_from, x_to)
        for t in self.output.sets.values():
            pts.append(np.array([t.a, t.b, t.c, t.d]))
            if t.a < t.b:
                s = 1.0 / (t.b - t.a)
                edges.append((s, -t.a * s, t.a, t.b))
            if t.c < t.d:
                s = -1.0 / (t.d - t.c)
                edges.append((s, -t.d * s, t.c, t.d))
        cross = []
        for i, (s1, o1, f1, t1) in enumerate(edges):
            for s2, o2, f2, t2 in edges[i + 1 :]:
                if s1 != s2:
                    x = (o2 - o1) / (s1 - s2)
                    if max(f1, f2) <= x <= min(t1, t2):
                        cross.append(x)
        pts.append(np.array(cross, dtype=float))
        grid = np.unique(np.concatenate(pts))
        return grid[(grid >= lo) & (grid <= hi)]

    # ---- introspection --------------------------------------------------------------------------

    @property
    def input_names(self) -> tuple[str, ...]:
        """Input variable names, in the order :meth:`evaluate` expects the crisp inputs."""
        return tuple(v.name for v in self.inputs)

    @property
    def rule_sets(self) -> tuple[str, ...]:
        """The distinct ``Rule.rule_set`` labels, in first-appearance order."""
        return tuple(dict.fromkeys(r.rule_set for r in self.rules))

    # ---- restriction (thesis §5.5.4: both rule sets / only 1 / only 2) -------------------------

    def subset(self, rule_indices: Iterable[int]) -> MamdaniSystem:
        """A new system with only the rules at ``rule_indices`` (same variables and grid)."""
        idx = list(rule_indices)
        if not idx:
            raise ValueError("subset needs at least one rule index")
        if len(set(idx)) != len(idx):
            raise ValueError(f"subset: duplicate rule indices in {idx}")
        for i in idx:
            if isinstance(i, bool) or not isinstance(i, int | np.integer):
                raise ValueError(f"subset: rule index {i!r} is not an int")
            if not 0 <= i < len(self.rules):
                raise ValueError(f"subset: rule index {i} out of range 0..{len(self.rules) - 1}")
        return MamdaniSystem(
            self.inputs,
            self.output,
            [self.rules[i] for i in idx],
            resolution=self.resolution,
            no_fire_output=self.no_fire_output,
        )

    def fresh(self) -> MamdaniSystem:
        """A copy that shares this system's read-only tables (sets, rules, grid, weights) and
        has its own scratch buffers and a zero :attr:`no_fire_count`: the same numbers as a
        system built anew, without the construction's cost (sampling every output set on the
        grid in Python, ~2 ms)."""
        twin = object.__new__(MamdaniSystem)
        twin.__dict__.update(self.__dict__)
        twin.no_fire_count = 0
        twin._levels_col = np.zeros_like(self._levels_col)
        twin._clip_buf = np.empty_like(self._clip_buf)
        twin._agg_buf = np.empty_like(self._agg_buf)
        return twin

    def with_rule_sets(self, names: Iterable[str]) -> MamdaniSystem:
        """A new system with only the rules whose ``rule_set`` label is in ``names``."""
        wanted = [str(n) for n in names]
        unknown = [n for n in wanted if n not in self.rule_sets]
        if unknown:
            raise ValueError(f"unknown rule set(s) {unknown}; this system has {self.rule_sets}")
        return self.subset([i for i, r in enumerate(self.rules) if r.rule_set in wanted])

    # ---- evaluation -------------------------------------------------------------------------

    def _check_len(self, x: Sequence[float]) -> None:
        if len(x) != self._n_inputs:
            raise ValueError(
                f"expected {self._n_inputs} crisp inputs {self.input_names}, got {len(x)}"
            )

    def _centroid(self, levels: Sequence[float]) -> float:
        """Grid centroid of the output sets clipped at ``levels`` (at least one level > 0)."""
        col = self._levels_col
        col[:, 0] = levels
        np.minimum(self._grid_sets, col, out=self._clip_buf)
        self._clip_buf.max(axis=0, out=self._agg_buf)
        area, moment = self._weights @ self._agg_buf
        return float(moment / area)

    def evaluate(self, x: Sequence[float]) -> float:
        """Crisp output (CRI) for the crisp inputs ``x``, in :attr:`input_names` order.

        Inputs are in the units of their variables and are clamped to their universes; NaN
        raises ValueError (an undefined indicator, e.g. η with zero horizontal angular
        velocity, must be handled by the caller). Returns :attr:`no_fire_output` when no rule
        fires.
        """
        if len(x) != self._n_inputs:
            self._check_len(x)
        # Step 1, fuzzification: two multiply-adds and a clip per set, in Python floats.
        mu: list[float] = []
        put = mu.append
        for v, (lo, hi, forms) in zip(x, self._fuzz, strict=False):
            if not v >= lo:  # also catches NaN
                if v != v:
                    raise ValueError(f"crisp inputs {tuple(x)!r} contain NaN")
                v = lo
            elif v > hi:
                v = hi
            for sr, o_r, sf, of in forms:
                m = v * sr + o_r
                f = v * sf + of
                if f < m:
                    m = f
                put(1.0 if m >= 1.0 else (m if m > 0.0 else 0.0))
        put(1.0)  # the constant-1 pad used by rules with fewer antecedents than the widest
        # Step 2, inference: several rules share a consequent, and clipping one set at several
        # levels then taking the max equals clipping it once at the largest level.
        levels = [0.0] * self._n_out
        rules2 = self._rules2
        if rules2 is not None:
            for i, j, w, k in rules2:
                s = mu[i]
                t = mu[j]
                if t < s:
                    s = t
                s *= w
                if s > levels[k]:
                    levels[k] = s
        else:
            for idx, w, k in self._rules_py:
                s = min([mu[i] for i in idx]) * w
                if s > levels[k]:
                    levels[k] = s
        if max(levels) <= 0.0:
            self.no_fire_count += 1
            return self.no_fire_output
        # Step 3, centroid defuzzification.
        return self._centroid(levels)

    def _levels_vectorized(self, x: Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Clamped inputs, memberships and rule strengths via the numpy tables."""
        xa = np.asarray(x, dtype=float)
        if np.isnan(xa).any():
            raise ValueError(f"crisp inputs {tuple(x)!r} contain NaN")
        xa = np.minimum(np.maximum(xa, self._lo), self._hi)
        lin = xa[self.set_inputs] * self._set_slopes + self._set_offsets
        mu = np.clip(lin.min(axis=0), 0.0, 1.0)
        mu_ext = np.append(mu, 1.0)
        strengths = mu_ext[self.rule_antecedents].min(axis=1) * self.rule_weights
        return xa, mu, strengths

    def evaluate_with_details(self, x: Sequence[float]) -> Evaluation:
        """Like :meth:`evaluate`, returning every intermediate value.

        Computed along an independent path (vectorized over the numpy rule tables) that shares
        only the output grid with :meth:`evaluate`, so that tests can cross-check the two.
        """
        self._check_len(x)
        xa, mu, strengths = self._levels_vectorized(x)
        levels = np.zeros(self._n_out)
        np.maximum.at(levels, self.rule_consequents, strengths)
        fired = bool(levels.max() > 0.0)
        if fired:
            out = self._centroid(levels.tolist())
        else:
            self.no_fire_count += 1
            out = self.no_fire_output
        memberships: dict[str, dict[str, float]] = {}
        k = 0
        for var in self.inputs:
            memberships[var.name] = {}
            for key in var.sets:
                memberships[var.name][key] = float(mu[k])
                k += 1
        return Evaluation(
            inputs=tuple(float(v) for v in xa),
            memberships=memberships,
            rule_strengths=tuple(float(s) for s in strengths),
            output_levels={key: float(h) for key, h in zip(self.output.sets, levels, strict=True)},
            fired=fired,
            output=out,
        )

    def evaluate_exact(self, x: Sequence[float]) -> float:
        """Like :meth:`evaluate` but with the exact continuous centroid (slow; a reference)."""
        d = self.evaluate_with_details(x)
        if not d.fired:
            return self.no_fire_output
        c = exact_centroid(self.output, list(d.output_levels.values()))
        return self.no_fire_output if c is None else c


# --------------------------------------------------------------------------------------------
# Building from plain data (params/pipeline/fuzzy.toml, loaded with tomllib by the caller)
# --------------------------------------------------------------------------------------------

_VAR_KEYS = {"unit", "universe", "sets", "note"}
_OUT_KEYS = {"name", "unit", "universe", "sets", "note"}
_RULE_SET_KEYS = {"inputs", "weight", "table", "note"}
_TOP_KEYS = {"inputs", "output", "rule_sets", "note"}


def _require_mapping(obj: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(obj, Mapping):
        raise ValueError(f"{where}: expected a table, got {type(obj).__name__}")
    return obj


def _check_keys(obj: Mapping[str, Any], allowed: set[str], required: set[str], where: str) -> None:
    extra = set(obj) - allowed
    if extra:
        raise ValueError(f"{where}: unknown key(s) {sorted(extra)}; allowed {sorted(allowed)}")
    missing = required - set(obj)
    if missing:
        raise ValueError(f"{where}: missing key(s) {sorted(missing)}")


def _variable_from_dict(name: str, d: Any, where: str, allowed: set[str]) -> FuzzyVariable:
    d = _require_mapping(d, where)
    _check_keys(d, allowed, {"universe", "sets"}, where)
    uni = d["universe"]
    if not isinstance(uni, Sequence) or isinstance(uni, str) or len(uni) != 2:
        raise ValueError(f"{where}.universe: expected [lo, hi], got {uni!r}")
    sets: dict[str, Trapezoid] = {}
    for key, verts in _require_mapping(d["sets"], f"{where}.sets").items():
        if not isinstance(verts, Sequence) or isinstance(verts, str) or len(verts) not in (3, 4):
            raise ValueError(
                f"{where}.sets.{key}: expected [a, b, c, d] (or [a, b, c] for a triangle), "
                f"got {verts!r}"
            )
        v = list(verts)
        if len(v) == 3:
            v = [v[0], v[1], v[1], v[2]]
        sets[key] = Trapezoid(*v, name=f"{name}.{key}")
    unit = d.get("unit", "")
    if not isinstance(unit, str):
        raise ValueError(f"{where}.unit: expected a string, got {unit!r}")
    return FuzzyVariable(name, (uni[0], uni[1]), sets, unit)


# Systems built from plain-data specs, by the spec's repr: a campaign builds the same system
# for every trial's pipeline; each caller gets its own :meth:`MamdaniSystem.fresh` copy.
_BUILT: dict[str, MamdaniSystem] = {}
_BUILT_MAX = 16


def from_dict(
    d: Mapping[str, Any],
    *,
    rule_sets: Iterable[str] | None = None,
    resolution: int = DEFAULT_RESOLUTION,
    no_fire_output: float = 0.0,
) -> MamdaniSystem:
    """Build a :class:`MamdaniSystem` from plain data (e.g. a TOML file read with tomllib).

    Layout::

        {"inputs": {"<name>": {"unit": "deg", "universe": [lo, hi],
                               "sets": {"<set>": [a, b, c, d], ...}}, ...},
         "output": {"name": "cri", "universe": [-1, 1], "sets": {"AB": [...], ...}},
         "rule_sets": {"<label>": {"inputs": ["<column variable>", "<row variable>"],
                                   "weight": 1.0,
                                   "table": {"<row set>": {"<column set>": "<output set>"}}}}}

    Input order for :meth:`MamdaniSystem.evaluate` is the order of ``inputs``. Each rule set is
    a 2-D table like Table 5–1: ``inputs[0]`` labels the columns and ``inputs[1]`` the rows
    (rule set 1: columns = input 1 inclination, rows = input 2 acceleration). Every row set ×
    column set cell must be filled: a blank cell of the thesis table has to be decided in the
    data file, not here. Each cell becomes one :class:`Rule` with the rule set's ``weight``
    (default 1.0; the thesis weights both sets equally) and label. A set given as ``[a, b, c]``
    is the triangle ``[a, b, b, c]``. Optional ``unit`` and ``note`` keys are accepted; any
    other unknown key is an error, so that a misspelt key cannot silently take a default.

    ``rule_sets`` restricts the system to those labels (e.g. ``["1"]``), for the thesis's
    §5.5.4 comparison; None keeps all.
    """
    selected = None if rule_sets is None else tuple(str(r) for r in rule_sets)
    # only plain data (dicts, lists, numbers, strings) has a repr that is its value
    key = repr((d, selected, resolution, no_fire_output)) if _plain(d) else None
    built = _BUILT.get(key) if key is not None else None
    if built is None:
        built = _from_dict(d, selected, resolution, no_fire_output)
        if key is not None:
            if len(_BUILT) >= _BUILT_MAX:
                _BUILT.clear()
            _BUILT[key] = built
    return built.fresh()


def _plain(obj: Any) -> bool:
    if type(obj) is dict:
        return all(type(k) is str and _plain(v) for k, v in obj.items())
    if type(obj) in (list, tuple):
        return all(_plain(v) for v in obj)
    return type(obj) in (str, int, float, bool)


def _from_dict(
    d: Mapping[str, Any],
    rule_sets: tuple[str, ...] | None,
    resolution: int,
    no_fire_output: float,
) -> MamdaniSystem:
    d = _require_mapping(d, "fuzzy system")
    _check_keys(d, _TOP_KEYS, {"inputs", "output", "rule_sets"}, "fuzzy system")
    in_d = _require_mapping(d["inputs"], "inputs")
    inputs = [
        _variable_from_dict(str(name), spec, f"inputs.{name}", _VAR_KEYS)
        for name, spec in in_d.items()
    ]
    by_name = {v.name: v for v in inputs}
    out_d = _require_mapping(d["output"], "output")
    _check_keys(out_d, _OUT_KEYS, {"name", "universe", "sets"}, "output")
    out_name = out_d["name"]
    if not isinstance(out_name, str) or not out_name:
        raise ValueError(f"output.name: expected a non-empty string, got {out_name!r}")
    output = _variable_from_dict(out_name, out_d, "output", _OUT_KEYS)

    rs_d = _require_mapping(d["rule_sets"], "rule_sets")
    if not rs_d:
        raise ValueError("rule_sets: needs at least one rule set")
    selected = None if rule_sets is None else list(rule_sets)
    if selected is not None:
        unknown = [r for r in selected if r not in rs_d]
        if unknown:
            raise ValueError(f"rule_sets {unknown} not defined; defined are {list(rs_d)}")

    rules: list[Rule] = []
    for label, spec in rs_d.items():
        where = f"rule_sets.{label}"
        spec = _require_mapping(spec, where)
        _check_keys(spec, _RULE_SET_KEYS, {"inputs", "table"}, where)
        pair = spec["inputs"]
        if not isinstance(pair, Sequence) or isinstance(pair, str) or len(pair) != 2:
            raise ValueError(
                f"{where}.inputs: expected [column variable, row variable], got {pair!r}"
            )
        col_name, row_name = (str(p) for p in pair)
        for n in (col_name, row_name):
            if n not in by_name:
                raise ValueError(f"{where}.inputs: unknown input variable {n!r}")
        if col_name == row_name:
            raise ValueError(f"{where}.inputs: column and row variable are both {col_name!r}")
        weight = spec.get("weight", 1.0)
        if isinstance(weight, bool) or not isinstance(weight, int | float):
            raise ValueError(f"{where}.weight: expected a number, got {weight!r}")
        col_var, row_var = by_name[col_name], by_name[row_name]
        table = _require_mapping(spec["table"], f"{where}.table")
        for row in table:
            if row not in row_var.sets:
                raise ValueError(
                    f"{where}.table: row {row!r} is not a set of {row_name!r} "
                    f"({list(row_var.set_names)})"
                )
        for row in row_var.sets:
            if row not in table:
                raise ValueError(f"{where}.table: row {row!r} of {row_name!r} is missing")
            cells = _require_mapping(table[row], f"{where}.table.{row}")
            for col in cells:
                if col not in col_var.sets:
                    raise ValueError(
                        f"{where}.table.{row}: column {col!r} is not a set of {col_name!r} "
                        f"({list(col_var.set_names)})"
                    )
            for col in col_var.sets:
                out_set = cells.get(col)
                if not isinstance(out_set, str) or not out_set:
                    raise ValueError(
                        f"{where}.table: cell (row {row!r}, column {col!r}) is blank or not a "
                        f"set name ({out_set!r}); fill it with one of {list(output.set_names)}"
                    )
                if out_set not in output.sets:
                    raise ValueError(
                        f"{where}.table: cell (row {row!r}, column {col!r}) = {out_set!r} is "
                        f"not an output set ({list(output.set_names)})"
                    )
                if selected is None or str(label) in selected:
                    rules.append(
                        Rule(
                            ((col_name, col), (row_name, row)),
                            out_set,
                            weight=float(weight),
                            rule_set=str(label),
                        )
                    )
    return MamdaniSystem(
        inputs, output, rules, resolution=resolution, no_fire_output=no_fire_output
    )
