"""Which effect: grid fits, leave-one-out held-out gaps, ranking, forward selection, verdict.

Every candidate is simulated at every point of its grid for every trial, once; the per-trial
gaps G[g, j] (``sitl.gap.residuals.trial_gap``) then give every fold's fit without another
simulation: fold j fits on the other trials and is scored on trial j at that point. A fit
minimizes the sum over trials of each trial's gap relative to its nominal gap,
G[g, i] / max(G[nominal, i], 1): every trial weighs the same, so one trial far from every
simulation cannot pull the fit to where it helps that trial alone. The held-out gap before
and after is the systematic RMS over the held-out trials (``residuals.systematic``), and the
shrink is ``1 − after/before``.

Fitted values are refined between grid points by a parabola through the summed gap and its two
neighbours along each axis; their uncertainty is the jackknife spread of the folds' refined
fits. Nothing is named unless the held-out data support it (:func:`verdict`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.gap.residuals import systematic

NOISE_GAP = 0.25  # systematic RMS (noise units) below which no effect is needed
NAME_SHRINK = 0.5  # held-out shrink for a confident name ...
NAME_P = 0.05  # ... with the held-out improvement this consistent across trials (Fit.p)
TENTATIVE_SHRINK = 0.2  # below this, "unexplained"
ADD_SHRINK = 0.5  # forward selection: an added effect must shrink the remaining gap this much
MAX_EFFECTS = 3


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
    refined: bool = False  # fold fits refined between grid points and re-simulated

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


def leave_one_out(effect: str, grid: list[dict], gaps: np.ndarray, nominal: int) -> Fit:
    """Fit ``grid`` (per-trial gaps ``gaps``) fold by fold, leaving one trial out each time."""
    n = gaps.shape[1]
    g = _relative(gaps, nominal)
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
    )


def refined_folds(fit: Fit, axes: dict[str, list[float]]) -> tuple[list[dict], dict]:
    """(each fold's, all trials') fitted values refined between grid points, axis by axis."""
    g = _relative(fit.gaps, fit.nominal)
    total = g.sum(axis=1)
    n = g.shape[1]
    folds = [total - g[:, j] for j in range(n)] if n > 1 else [total]
    per_fold = [{a: _refine(fit.grid, f, a, ax) for a, ax in axes.items()} for f in folds]
    return per_fold, {a: _refine(fit.grid, total, a, ax) for a, ax in axes.items()}


def _relative(gaps: np.ndarray, nominal: int) -> np.ndarray:
    g = np.where(np.isfinite(gaps), gaps, np.inf)
    return g / np.maximum(gaps[nominal], 1.0)[None, :]


def refined_values(fit: Fit, axes: dict[str, list[float]]) -> dict[str, dict[str, float]]:
    """Fitted parameter values on all trials, refined between grid points, with the jackknife
    standard deviation over the folds (same unit as the grid)."""
    g = _relative(fit.gaps, fit.nominal)
    total = g.sum(axis=1)
    n = g.shape[1]
    folds = [total - g[:, j] for j in range(n)] if n > 1 else [total]
    out = {}
    for name, axis in axes.items():
        best = _refine(fit.grid, total, name, axis)
        ests = np.array([_refine(fit.grid, f, name, axis) for f in folds])
        std = math.sqrt((n - 1) / n * float(np.sum((ests - ests.mean()) ** 2))) if n > 1 else 0.0
        out[name] = {"value": best, "std": std}
    return out


def _refine(grid: list[dict], loss: np.ndarray, name: str, axis: list[float]) -> float:
    """Minimum of a parabola through the best grid point and its neighbours along ``name``."""
    k = int(np.argmin(loss))
    here = grid[k]
    line = {}
    for i, pt in enumerate(grid):
        if all(pt[o] == here[o] for o in pt if o != name) and math.isfinite(loss[i]):
            line[pt[name]] = loss[i]
    xs = sorted(line)
    i = xs.index(here[name])
    if i == 0 or i == len(xs) - 1:
        return float(here[name])
    x0, x1, x2 = xs[i - 1], xs[i], xs[i + 1]
    y0, y1, y2 = line[x0], line[x1], line[x2]
    denom = (x0 - x1) * (x0 - x2) * (x1 - x2)
    a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / denom
    b = (x2**2 * (y0 - y1) + x1**2 * (y2 - y0) + x0**2 * (y1 - y2)) / denom
    if a <= 0:
        return float(x1)
    return float(min(max(-b / (2 * a), x0), x2))


def confidence(fit: Fit) -> str:
    if fit.shrink >= NAME_SHRINK and fit.p <= NAME_P:
        return "high"
    if fit.shrink >= TENTATIVE_SHRINK and fit.p <= 2 * NAME_P:
        return "low"
    return "none"


def verdict(
    baseline_gap: float, ranking: list[dict], selected: list[str]
) -> tuple[str | None, str, str]:
    """(effect or None, status, explanation) from the baseline gap and the ranking."""
    if not baseline_gap > NOISE_GAP:
        return (
            None,
            "no effect needed",
            (
                f"the systematic gap is {baseline_gap:.2f} noise σ (below {NOISE_GAP}): the "
                "simulation agrees with the logs within their noise"
            ),
        )
    if not ranking:
        return None, "unexplained", "no candidate could be evaluated"
    best = ranking[0]
    shrink = 100.0 * best["shrink"]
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
                f"(needs {100 * NAME_SHRINK:.0f}% and p ≤ {NAME_P})"
            ),
        )
    return (
        None,
        "unexplained",
        (
            f"the gap ({baseline_gap:.2f} noise σ) is systematic, but no candidate shrinks it "
            f"consistently on held-out trials (best: {best['effect']}, {shrink:.0f}%, "
            f"p = {best['p']:.3g}): an effect outside the library, or several"
        ),
    )
