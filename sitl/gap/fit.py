"""Which effect: grid fits, leave-one-out held-out gaps, ranking, forward selection, verdict.

Every candidate is simulated at every point of its grid for every trial, once; the per-trial
gaps G[g, j] (``sitl.gap.residuals.trial_gap``) then give every fold's fit without another
simulation: fold j fits on the other trials and is scored on trial j at that point. A fit
minimizes the sum over trials of each trial's log gap ratio to its nominal gap,
log((1 + G[g, i]) / (1 + G[nominal, i])) (:func:`_relative`): every trial weighs the same, so
one trial far from every simulation cannot pull the fit to where it helps that trial alone.
The held-out gap before
and after is the systematic RMS over the held-out trials (``residuals.systematic``), and the
shrink is ``1 − after/before``.

The leading candidates are then fitted continuously (:func:`optimize`: bounded least squares
on the bins' residuals over growing horizons after first contact, the search box widened
towards the physical bounds when a fit lands on its edge); the folds choose again among every
simulated point, so each reported value was simulated. Uncertainty is the jackknife spread of
the folds' values (:func:`jackknife`); a value on a physical bound is flagged
(:func:`at_bound`). Nothing is named unless the held-out data support it (:func:`verdict`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sitl.gap.residuals import systematic

NOISE_GAP = 0.25  # systematic RMS (noise units) below which no effect is needed
NAME_SHRINK = 0.5  # held-out shrink for a confident name ...
NAME_P = 0.05  # ... with the held-out improvement this consistent across trials (Fit.p)
TENTATIVE_SHRINK = 0.2  # below this, "unexplained"
ADD_SHRINK = 0.5  # forward selection: an added effect must shrink the remaining gap this much
MAX_EFFECTS = 3
NULL_Z = 2.5  # the trials' combined z against their noise replicas (Stouffer) for a gap


def sign_test_greater(k: int, n: int) -> float:
    """One-sided sign test: P(at least k of n improve | each improves with probability ½)."""
    return float(sum(math.comb(n, i) for i in range(k, n + 1)) / 2.0**n) if n else 1.0


def sign_test_two_sided(x) -> tuple[float, int, int]:
    """(p, positives, n) of the two-sided sign test on the non-zero, finite values of x."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x) & (x != 0.0)]
    n, k = len(x), int((x > 0).sum())
    if n == 0:
        return 1.0, 0, 0
    tail = sum(math.comb(n, i) for i in range(0, min(k, n - k) + 1)) / 2.0**n
    return min(1.0, 2.0 * tail), k, n


def wilcoxon_greater(d) -> float:
    """One-sided Wilcoxon signed-rank test that the differences d are > 0 (zeros dropped)."""
    from scipy import stats

    d = np.asarray(d, dtype=float)
    d = d[np.isfinite(d) & (np.abs(d) > 1e-9)]
    if len(d) == 0:
        return 1.0
    return float(stats.wilcoxon(d, alternative="greater").pvalue)


@dataclass
class Fit:
    """One candidate's (or combination's) held-out result."""

    effect: str
    grid: list[dict[str, float]]
    gaps: np.ndarray  # (n_grid, n_trials) per-trial gaps
    nominal: int  # grid index of the nominal point
    fold_choice: np.ndarray  # (n_trials,) grid index each fold chose
    best: int  # grid index fitted on all trials
    before: np.ndarray  # (n_trials,) held-out gap per trial with the nominal model
    after: np.ndarray  # (n_trials,) held-out gap per trial with the fold's fit
    fold_values: list[dict[str, float]]  # each fold's fitted values
    best_values: dict[str, float]  # fitted on all trials
    refined: bool = False  # fitted continuously beyond the grid (``optimize``)
    # each trial's log gap ratio to its nominal gap in the fits' loss (``_relative``), so that
    # every trial weighs the same; False: the plain sum of the trials' gaps
    relative: bool = True
    # screened on its first points only: hopeless there (``sitl.gap.diagnose._fit_candidate``)
    screen_stopped: bool = False

    @property
    def heldout_before(self) -> float:
        return systematic(self.before)

    @property
    def heldout_after(self) -> float:
        return systematic(self.after)

    @property
    def shrink(self) -> float:
        b = self.heldout_before
        return 1.0 - self.heldout_after / b if b > 0 else 0.0

    @property
    def improved(self) -> int:
        return int((self.after < self.before - 1e-12).sum())

    @property
    def sign_p(self) -> float:
        return sign_test_greater(self.improved, len(self.after))

    @property
    def p(self) -> float:
        """One-sided Wilcoxon signed-rank p of the held-out improvement, per trial relative to
        its nominal gap: small when the fit helps held-out trials consistently (one trial that
        a fit barely changes counts little, unlike in the sign test)."""
        return wilcoxon_greater((self.before - self.after) / np.maximum(np.abs(self.before), 1.0))


def leave_one_out(
    effect: str, grid: list[dict], gaps: np.ndarray, nominal: int, relative: bool = True
) -> Fit:
    """Fit ``grid`` (per-trial gaps ``gaps``) fold by fold, leaving one trial out each time."""
    n = gaps.shape[1]
    g = _relative(gaps, nominal) if relative else np.where(np.isfinite(gaps), gaps, np.inf)
    total = g.sum(axis=1)
    choice = np.array(
        [int(np.argmin(total - g[:, j])) if n > 1 else int(np.argmin(total)) for j in range(n)]
    )
    after = np.array([gaps[choice[j], j] for j in range(n)])
    best = int(np.argmin(total))
    return Fit(
        effect=effect,
        grid=grid,
        gaps=gaps,
        nominal=nominal,
        fold_choice=choice,
        best=best,
        before=gaps[nominal].copy(),
        after=after,
        fold_values=[dict(grid[k]) for k in choice],
        best_values=dict(grid[best]),
        relative=relative,
    )


# the gap (mean z² less noise's, noise units²) up to which a trial's term of the fits' loss is
# about linear (``_relative``): the noise level itself, so that a trial within a few noise
# units of a point counts by how far it is, and one far from every point by its ratio only
# (docs/gap.md, "Measurements behind the settings", has the scale's choice)
LOG_SCALE = 1.0


def _scaled(gap):
    """LOG_SCALE + gap, the gap floored at 0: what the fits' log loss takes the log of."""
    return LOG_SCALE + np.maximum(gap, 0.0)


def _relative(gaps: np.ndarray, nominal: int) -> np.ndarray:
    """Each trial's term of the fits' loss: log((LOG_SCALE + gap) / (LOG_SCALE + nominal gap)),
    gaps floored at 0 (noise alone gives about 0). A trial's gap counts about linearly up to
    LOG_SCALE and logarithmically beyond, so a trial improved tenfold counts about the same
    whatever its size, and a trial that no point matches (a contact that diverges with the
    sensor noise at the true parameters as well) counts for little, where the gaps' sum let it
    choose the point: one that shares the misfit among all trials could score as well as the
    truth, which matches most trials to within noise and misses one."""
    g = np.where(np.isfinite(gaps), np.log(_scaled(gaps)), np.inf)
    return g - np.log(_scaled(gaps[nominal]))[None, :]


# ----- the continuous fit ----------------------------------------------------------------------
EDGE = 0.01  # a fitted value within this fraction of the span from an edge is on that edge
MAX_WIDEN = 3  # widenings of the search box towards the physical bounds


@dataclass
class Search:
    """What the continuous fit did: its search box per parameter, the physical bounds, which
    parameters it widened, and where the fitted values ended up."""

    box: dict[str, tuple[float, float]]
    limits: dict[str, tuple[float, float]]
    widened: list[str]
    evaluations: int
    converged: bool
    stopped_early: bool = False  # hopeless after the first stage (``HOPELESS_SHRINK``)


Evaluation = tuple[np.ndarray, list[np.ndarray]]
"""What one evaluated point gives: the (n_trials,) gaps and each trial's residuals z they come
from, (bins, signals) or (bins,), the same shape at every point: gap_i = nanmean(z_i²) − E₀_i
with E₀_i not depending on the point (NaN where a bin has no sample)."""

FD_STEP = 0.04  # finite-difference step of the Jacobian, as a fraction of the search box
# the horizons (s after first contact) fitted in turn before all bins: a contact's response
# diverges with time (a small change of the CM moves the flip, then everything after it), so
# the loss over the whole trial is a narrow valley while the first tens of ms are a wide bowl
HORIZONS = (0.05, 0.15)
# on flight logs the stage on all bins runs up to this many times ``budget``: after the
# horizons it starts near the optimum but in a narrow valley, which takes more steps than the
# wide bowl of the horizons (docs/gap.md, "Measurements behind the settings")
FINAL_BUDGET = 2


class _SpentError(Exception):
    """The stage's evaluations are used up."""


# a candidate is hopeless, and its continuous fit ends after the first stage, when the folds'
# held-out shrink over the grid and that stage's end is below this: far below NAME_SHRINK
# (and ADD_SHRINK), which the later stages, refining a valley the first one found, do not
# bridge (docs/gap.md, "Speed", has the measurements)
HOPELESS_SHRINK = 0.1


class Optimizer:
    """The continuous fit of one candidate (:func:`optimize` runs it): bounded trust-region
    least squares (``scipy.optimize.least_squares``, method "trf", Jacobian by forward
    differences of FD_STEP of the box) of the residuals z of every bin and signal of every
    trial, each trial's weighted by 1/√(n_i w_i), n_i its count of finite residuals and w_i its
    misfit (mean z², floored at 1) where the run starts: the sum of squares is then, to first
    order about the start, the fits' log loss Σ_i log(1 + gap_i) (``relative``; without it
    w_i = 1, the gaps' sum). Each evaluation is a closed-loop re-simulation of every trial
    (``evaluate(values)`` → :data:`Evaluation`).

    Least squares, not a direct search on the loss: the residuals say in which direction every
    bin moves with each parameter, so a family of five parameters (the mass properties) is
    fitted in a few Jacobians, where a simplex search on the one number spends its evaluations
    learning the shape of the valley.

    Stages (:meth:`run`): with ``bin_tau`` (each trial's bins' start, s from first contact),
    :meth:`first_horizon` (the bins up to HORIZONS[0], from two starts), :meth:`horizons` (the
    later HORIZONS), then :meth:`final` (all bins), and :meth:`union` (the folds' choice among
    the simulated points). A candidate whose held-out shrink is still below HOPELESS_SHRINK
    after the first stage stops there (``early_stop``). Each stage is a :meth:`stage`: a
    least-squares run (:meth:`fit_box`) in the current search box, again from where it ended
    in a box widened towards the physical bounds (:meth:`widen`) while it ends on an edge.

    The box starts as the grid's span; a fit that ends on an edge of the box that is not a
    physical bound (``limits``) widens the box on that side (doubling its span there, up to the
    bound) and fits again from there with the same budget, at most MAX_WIDEN times a stage.
    The point each run ends on (with ``probes``, every point evaluated) joins the grid, and the
    folds are fitted again on the union (:func:`leave_one_out`): each fold picks the simulated
    point with the least gap on its own trials, so every reported value, fold's or all
    trials', is one that was simulated, and the held-out gap is that simulation's.
    ``budget``: evaluations of the final stage per box (a Jacobian costs one per parameter).
    """

    def __init__(
        self,
        f: Fit,
        evaluate: Callable[[dict[str, float]], Evaluation],
        limits: dict[str, tuple[float, float]],
        budget: int,
        bin_tau: list[np.ndarray] | None = None,
        probes: bool = False,
        early_stop: bool = True,
    ) -> None:
        self.f = f
        self.evaluate = evaluate
        self.limits = dict(limits)
        self.budget = budget
        self.bin_tau = bin_tau
        self.probes = probes
        self.early_stop = early_stop
        names = list(limits)
        self.points = [dict(pt) for pt in f.grid]
        self.gaps = [np.asarray(row, dtype=float) for row in f.gaps]
        self.zs: dict[int, list[np.ndarray]] = {}  # residuals of each point evaluated here
        self.ends: set[int] = set()  # the points each least-squares run ended on
        pts = self.points
        box = {a: (min(pt[a] for pt in pts), max(pt[a] for pt in pts)) for a in names}
        self.box = {
            a: (max(lo, limits[a][0]), min(hi, limits[a][1])) for a, (lo, hi) in box.items()
        }
        self.free = [a for a in names if self.box[a][1] > self.box[a][0]]
        self.widened: list[str] = []
        self.n_eval = 0
        self.converged = False
        self.stopped_early = False

    # ----- losses ------------------------------------------------------------------------------
    def loss_of(self, g: np.ndarray) -> float:
        """The fits' loss of the all-trial gaps ``g`` (``_relative``, or the plain sum)."""
        f = self.f
        if f.relative:
            r = _relative(np.array([g, f.gaps[f.nominal]], dtype=float), 1)[0]
        else:
            r = np.where(np.isfinite(g), g, np.inf)
        return float(np.sum(r)) if np.all(np.isfinite(r)) else 1e9

    def misfits(self, k: int, rows: list | None) -> np.ndarray:
        """Each trial's mean z² over the bins ``rows`` (all: None) at point ``k``; inf for a
        trial with no finite residual (a re-simulation that failed)."""
        out = []
        for i, zi in enumerate(self.zs[k]):
            zi = np.asarray(zi, dtype=float)
            if rows is not None:
                zi = zi[rows[i]]
            out.append(float(np.nanmean(zi**2)) if np.isfinite(zi).any() else math.inf)
        return np.array(out)

    def log_misfit(self, k: int, rows: list | None) -> float:
        """The log loss over the bins ``rows`` of point ``k``: Σ_i log(LOG_SCALE + mean z_i² − 1),
        the horizons' counterpart of ``_relative`` (a trial's mean z² is about 1 + its gap)."""
        m = self.misfits(k, rows)
        ok = np.isfinite(m)
        terms = np.log(_scaled(np.where(ok, m, 1.0) - 1.0))
        return float(np.sum(np.where(ok, terms, 1e9)))  # 1e9 a failed trial

    @staticmethod
    def vector(z: list[np.ndarray], rows: list | None, w: np.ndarray) -> np.ndarray:
        """The weighted residuals of every trial over the bins ``rows``, as one vector."""
        parts = []
        for i, (zi, wi) in enumerate(zip(z, w, strict=True)):
            zi = np.asarray(zi, dtype=float)
            if rows is not None:
                zi = zi[rows[i]]
            zi = zi.ravel()
            if not np.isfinite(zi).any():
                parts.append(np.full(zi.size, 1e3))  # a re-simulation that failed
                continue
            count = int(np.isfinite(zi).sum())
            parts.append(np.nan_to_num(zi, nan=0.0) / math.sqrt(count * wi))
        return np.concatenate(parts)

    # ----- one least-squares run ---------------------------------------------------------------
    def point(self, v: dict, run: dict) -> int:
        """The index of the point ``v``, re-simulated unless it was; a new point counts against
        the run's ``allowed`` evaluations (``run``: its ``spent`` and ``allowed``)."""
        pts = self.points
        k = pts.index(v) if v in pts else None
        if k is not None and k in self.zs:
            return k
        if k is None and run["spent"] >= run["allowed"]:
            raise _SpentError
        g, z = self.evaluate(v)  # a grid point's re-simulation is a cache hit
        if k is None:
            self.n_eval += 1
            run["spent"] += 1
            pts.append(v)
            self.gaps.append(np.asarray(g, dtype=float))
            k = len(pts) - 1
        self.zs[k] = z
        return k

    def fit_box(self, rows: list | None, w: np.ndarray | None, allowed: int, start: dict) -> dict:
        """One least-squares run in the current box from ``start`` on the bins ``rows`` (all:
        None) with trial weights ``w`` (None: each trial's misfit there at ``start``, floored
        at 1); the best point it saw, by the same loss."""
        from scipy.optimize import least_squares

        free, box = self.free, self.box
        lo = np.array([box[a][0] for a in free])
        span = np.array([box[a][1] - box[a][0] for a in free])
        u0 = (np.array([start[a] for a in free]) - lo) / span
        run = {"spent": 0, "allowed": allowed}
        seen: list[int] = []
        weights = [w]

        def values_of(u) -> dict[str, float]:
            v = dict(start)
            for a, ui, u0i, la, sa in zip(free, u, u0, lo, span, strict=True):
                # a coordinate at the start's (the solver nudges a start on a bound 1e-10
                # inside it) keeps the start's exact value: that point was simulated
                if abs(ui - u0i) > 1e-6:
                    v[a] = float(np.round(la + float(np.clip(ui, 0.0, 1.0)) * sa, 9))
            return v

        def residuals(u) -> np.ndarray:
            k = self.point(values_of(u), run)
            seen.append(k)
            if weights[0] is None:  # each trial weighed by its misfit at the stage's start
                # (only the log loss runs without weights given: a failed trial's weight is
                # unused, ``vector`` scores it 1e3 a bin)
                weights[0] = _scaled(self.misfits(k, rows) - 1.0)
            return self.vector(self.zs[k], rows, weights[0])

        def jacobian(u) -> np.ndarray:
            # forward differences of a fixed FD_STEP of the box, backwards near its top edge
            # (scipy's own steps are relative to |u|: nothing at all from a start at u = 0)
            r0 = residuals(u)
            cols = []
            for i in range(len(u)):
                h = FD_STEP if u[i] + FD_STEP <= 1.0 else -FD_STEP
                step = np.array(u, dtype=float)
                step[i] += h
                cols.append((residuals(step) - r0) / h)
            return np.column_stack(cols)

        try:
            res = least_squares(
                residuals,
                u0,
                jac=jacobian,
                bounds=(0.0, 1.0),
                method="trf",
                x_scale=1.0,
                xtol=1e-3,
                ftol=1e-3,
                max_nfev=allowed,
            )
            self.converged = bool(res.success)
        except _SpentError:
            self.converged = False
        if not seen:
            return start
        if self.f.relative:  # the log loss the weights stand for, not its linearization
            losses = [self.log_misfit(k, rows) for k in seen]
        else:
            losses = [float(np.sum(self.vector(self.zs[k], rows, weights[0]) ** 2)) for k in seen]
        k = seen[int(np.argmin(losses))]
        self.ends.add(k)
        return dict(self.points[k])

    def widen(self, at: dict) -> bool:
        """Grow the box on each side ``at`` sits on that is not a physical bound."""
        grown = False
        for a in self.free:
            lo_a, hi_a = self.box[a]
            edge = EDGE * (hi_a - lo_a)
            if at[a] >= hi_a - edge and hi_a < self.limits[a][1]:
                self.box[a] = (lo_a, min(self.limits[a][1], hi_a + (hi_a - lo_a)))
            elif at[a] <= lo_a + edge and lo_a > self.limits[a][0]:
                self.box[a] = (max(self.limits[a][0], lo_a - (hi_a - lo_a)), hi_a)
            else:
                continue
            grown = True
            self.widened.append(a)
        return grown

    def stage(self, rows: list | None, w: np.ndarray | None, allowed: int, start: dict) -> dict:
        """Least squares from ``start``, again from where it ended in a widened box while it
        ends on the box's edge (at most MAX_WIDEN times); on all bins (``rows`` None), where
        it ended is the best point simulated so far by the fits' loss."""
        end = start
        for _ in range(MAX_WIDEN + 1):
            end = self.fit_box(rows, w, allowed, start)
            if rows is None:
                k = int(np.argmin([self.loss_of(g) for g in self.gaps]))
                self.ends.add(k)
                end = dict(self.points[k])
            if not self.widen(end):
                break
            start = end
        return end

    # ----- the named stages --------------------------------------------------------------------
    def first_horizon(self) -> dict:
        """The bins up to HORIZONS[0], fitted from two starts, the nominal point and the grid
        point best there, going on from the better: the point best over the whole trial can
        sit in another valley (a star's axes' optima combined, each off by the others'
        absence), and on the CM shift so does the grid point best over the first horizon,
        while the bowl of the first tens of ms reaches back to "no change"."""
        f = self.f
        for k, v in enumerate(f.grid):
            if k not in self.zs:
                self.zs[k] = self.evaluate(v)[1]  # re-simulated already: cache hits
        rows = [np.asarray(t) < HORIZONS[0] for t in self.bin_tau]
        best_early = min(range(len(f.grid)), key=lambda k: self.log_misfit(k, rows))
        # each run weighs the trials by their misfit where it starts (the log loss's step): a
        # trial whose contact diverges with the sensor noise even at the true parameters
        # would otherwise pull the fit towards what suits it alone
        starts = sorted({f.nominal, best_early})
        tried = [self.stage(rows, None, self.half, dict(f.grid[k])) for k in starts]
        return min(tried, key=lambda v: self.log_misfit(self.points.index(v), rows))

    def horizons(self, start: dict) -> dict:
        """The later HORIZONS in turn, each from where the previous ended."""
        for horizon in HORIZONS[1:]:
            rows = [np.asarray(t) < horizon for t in self.bin_tau]
            start = self.stage(rows, None, self.half, start)
        return start

    def final(self, start: dict) -> None:
        """All bins: with the log loss (``relative``), each trial weighed by its misfit where
        the run starts, the least-squares step of that loss there (reweighted at each
        widening's restart); the plain sum of the gaps otherwise. On flight logs it runs
        FINAL_BUDGET times ``budget``: after the horizons it starts near the optimum, but in a
        narrow valley."""
        final = FINAL_BUDGET * self.budget if self.bin_tau is not None else self.budget
        norm = np.ones(self.f.gaps.shape[1])  # the plain sum's trial weights (features mode)
        self.stage(None, None if self.f.relative else norm, final, start)

    def union(self) -> Fit:
        """The folds' choice among the grid and where each run ended, not among the Jacobians'
        probes: on a narrow valley a held-out trial's gap jumps between points a probe's step
        apart, and a fold free to pick the probe that suits its own trials best would score
        the held-out trial on that luck. Where the loss is smooth in the parameters (a few
        features of every trial), the probes are the local grid each fold finds its own value
        on (``probes``; without them every fold picks the same point, a jackknife spread of 0)."""
        f = self.f
        pts = self.points
        kept = list(range(len(pts))) if self.probes else sorted(set(range(len(f.grid))) | self.ends)
        out = leave_one_out(
            f.effect, [pts[k] for k in kept], np.array([self.gaps[k] for k in kept]), f.nominal,
            f.relative,
        )  # fmt: skip
        out.refined = True
        return out

    def hopeless(self) -> bool:
        """The folds' held-out shrink over what has been simulated is below HOPELESS_SHRINK."""
        return self.early_stop and self.union().shrink < HOPELESS_SHRINK

    @property
    def half(self) -> int:
        """Evaluations of each horizon's stage: half the budget, at least a Jacobian and two."""
        return max(self.budget // 2, len(self.free) + 2)

    def run(self) -> tuple[Fit, Search]:
        start = dict(self.f.grid[self.f.best])
        if self.free and self.bin_tau is not None:
            start = self.first_horizon()
            if self.hopeless():
                self.stopped_early = True
                return self.result()
            start = self.horizons(start)
        if self.free:
            self.final(start)
        return self.result()

    def result(self) -> tuple[Fit, Search]:
        search = Search(
            self.box, dict(self.limits), sorted(set(self.widened)), self.n_eval, self.converged,
            self.stopped_early,
        )  # fmt: skip
        return self.union(), search


def optimize(
    f: Fit,
    evaluate: Callable[[dict[str, float]], Evaluation],
    limits: dict[str, tuple[float, float]],
    budget: int,
    bin_tau: list[np.ndarray] | None = None,
    probes: bool = False,
    early_stop: bool = True,
) -> tuple[Fit, Search]:
    """The candidate ``f`` fitted continuously from its best grid point (:class:`Optimizer`)."""
    return Optimizer(f, evaluate, limits, budget, bin_tau, probes, early_stop).run()


def at_bound(value: float, limits: tuple[float, float], nominal: float) -> str | None:
    """ "lower" or "upper" when ``value`` sits on that physical bound (and the bound is not the
    nominal value, where "no change" is a legitimate answer), else None."""
    lo, hi = limits
    edge = EDGE * (hi - lo)
    if value <= lo + edge and abs(lo - nominal) > edge:
        return "lower"
    if value >= hi - edge and abs(hi - nominal) > edge:
        return "upper"
    return None


def jackknife(values: list[float]) -> float:
    """Jackknife standard deviation of a statistic from its leave-one-out estimates."""
    x = np.asarray(values, dtype=float)
    n = len(x)
    return math.sqrt((n - 1) / n * float(np.sum((x - x.mean()) ** 2))) if n > 1 else 0.0


def confidence(fit: Fit) -> str:
    if meets_naming(fit.shrink, fit.p):
        return "high"
    if fit.shrink >= TENTATIVE_SHRINK and fit.p <= 2 * NAME_P:
        return "low"
    return "none"


def within_noise(baseline_gap: float, noise_z: float = math.inf) -> bool:
    """The nominal model agrees with the logs within their noise: the systematic gap is below
    NOISE_GAP, or the trials' gaps together are not distinguishable from what the model's
    own noise replicas give (``noise_z``, their combined z, below NULL_Z)."""
    return not baseline_gap > NOISE_GAP or not noise_z >= NULL_Z


def p_floor(n: int) -> float:
    """The least p the one-sided Wilcoxon signed-rank test can give on ``n`` held-out trials
    (every one improved: 2⁻ⁿ, exact), whatever the fit: a need below it cannot be met."""
    return 0.5 ** max(n, 0)


def trials_for(p: float) -> int:
    """The fewest held-out trials whose Wilcoxon p can reach ``p`` (2⁻ⁿ ≤ p)."""
    return max(1, math.ceil(math.log2(1.0 / p) - 1e-12))


def _floor_note(n: int, need: float) -> str:
    """Said when ``n`` trials cannot reach ``need``: what to fly to be able to name."""
    if p_floor(n) <= need:
        return ""
    return (
        f"; with {n} held-out trials p can be no lower than 2^-{n} = {p_floor(n):.3g}, above the "
        f"{need:.2g} naming needs, whatever the effect: fly at least {trials_for(need)} trials"
    )


def meets_naming(shrink: float, p: float, need: float = NAME_P) -> bool:
    """What naming asks of a candidate: held-out shrink ≥ NAME_SHRINK with p ≤ ``need``
    (NAME_P, or ``quiet_name_p`` where the gap is within noise)."""
    return shrink >= NAME_SHRINK and p <= need


def quiet_name_p(n_candidates: int) -> float:
    """The held-out p a candidate needs to be named when the gap is within noise by its size:
    NAME_P shared by the candidates tried (Bonferroni), so that over the whole library noise
    alone names one with probability at most NAME_P."""
    return NAME_P / max(n_candidates, 1)


def rivals(ranking: list[Fit], selected: list[str]) -> list[dict]:
    """The other families that also explain the gap (confidence "high") and that the leader
    does not beat on the held-out trials: the one-sided Wilcoxon signed-rank test that the
    leader's held-out gaps are the smaller, trial by trial (relative to each trial's nominal
    gap), gives p > NAME_P. Effects forward selection added on top of the leader are not
    rivals (they explain something else)."""
    if not ranking:
        return []
    best = ranking[0]
    scale = np.maximum(np.abs(best.before), 1.0)
    out = []
    for f in ranking[1:]:
        if f.effect in selected or confidence(f) != "high":
            continue
        p = wilcoxon_greater((f.after - best.after) / scale)
        if p > NAME_P:
            out.append({"effect": f.effect, "shrink": f.shrink, "p": f.p, "leader_better_p": p})
    return out


def verdict(
    baseline_gap: float,
    ranking: list[dict],
    selected: list[str],
    noise_z: float = math.inf,
    rival: list[dict] | None = None,
) -> tuple[str | None, str, str]:
    """(effect or None, status, explanation) from the baseline gap, the trials' combined z
    against their noise replicas, and the ranking.

    A gap within noise by its size (``within_noise``) is not yet "no effect needed": an effect
    small against the noise in every 25 ms bin (a constant accelerometer offset) can still be
    the same on every trial, and a candidate that removes it from held-out trials shows that.
    Within noise, the best candidate is named only when its held-out shrink is ≥ NAME_SHRINK
    and its p clears NAME_P divided among all the candidates tried (``quiet_name_p``).

    ``rival``: other families that explain the gap as well (``rivals``): then the logs do not
    tell the leader from them, and nothing is named ("low confidence")."""
    if within_noise(baseline_gap, noise_z):
        why = (
            f"the systematic gap is {baseline_gap:.2f} noise σ (below {NOISE_GAP})"
            if not baseline_gap > NOISE_GAP
            else (
                f"the systematic gap is {baseline_gap:.2f} noise σ, but the trials' gaps "
                f"together are {noise_z:.1f} σ from what the model's own noise gives (needs "
                f"{NULL_Z:g})"
            )
        )
        best = ranking[0] if ranking else None
        need = quiet_name_p(len(ranking))
        if best is not None and meets_naming(best["shrink"], best["p"], need):
            return (
                best["effect"],
                "named",
                (
                    f"{why}, but {best['effect']} ({best['subsystem']}) removes "
                    f"{100 * best['shrink']:.0f}% of it from held-out trials (improves "
                    f"{best['improved_trials']}/{best['n']}, Wilcoxon p = {best['p']:.3g} ≤ "
                    f"{need:.2g}, {NAME_P:g} shared by the {len(ranking)} candidates tried): "
                    "small against the noise, but the same on every trial"
                ),
            )
        floor = _floor_note(best["n"], need) if best is not None else ""
        return (
            None,
            "no effect needed",
            f"{why}: the simulation agrees with the logs within their noise{floor}",
        )
    if not ranking:
        return None, "unexplained", "no candidate could be evaluated"
    best = ranking[0]
    shrink = 100.0 * best["shrink"]
    if best["confidence"] == "high" and rival:
        others = ", ".join(
            f"{r['effect']} ({100 * r['shrink']:.0f}%, p = {r['p']:.3g}; the leader better on "
            f"held-out trials with p = {r['leader_better_p']:.2g})"
            for r in rival
        )
        return (
            None,
            "low confidence",
            (
                f"{best['effect']} shrinks the held-out gap by {shrink:.0f}% "
                f"(p = {best['p']:.3g}), but {others} explains it too: these logs do not tell "
                "them apart"
            ),
        )
    if best["confidence"] == "high":
        also = f"; forward selection adds {', '.join(selected[1:])}" if len(selected) > 1 else ""
        return (
            best["effect"],
            "named",
            (
                f"{best['effect']} ({best['subsystem']}) shrinks the held-out gap by {shrink:.0f}% "
                f"(improves {best['improved_trials']}/{best['n']} held-out trials, Wilcoxon "
                f"p = {best['p']:.3g}){also}"
            ),
        )
    if best["confidence"] == "low":
        return (
            None,
            "low confidence",
            (
                f"the best candidate, {best['effect']}, shrinks the held-out gap by {shrink:.0f}% "
                f"with p = {best['p']:.3g} over the held-out trials: not enough to name it "
                f"(needs {100 * NAME_SHRINK:.0f}% and p ≤ {NAME_P}){_floor_note(best['n'], NAME_P)}"
            ),
        )
    return (
        None,
        "unexplained",
        (
            f"the gap ({baseline_gap:.2f} noise σ) is systematic, but no candidate shrinks it "
            f"consistently on held-out trials (best: {best['effect']}, {shrink:.0f}%, "
            f"p = {best['p']:.3g}): an effect outside the library, or several"
            f"{_floor_note(best['n'], NAME_P)}"
        ),
    )
