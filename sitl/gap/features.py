"""Sim-to-real gap diagnosis, features-only mode: per-trial initial conditions and observed
event features (e.g. the thesis's Appendix A), no flight logs.

For each trial the simulator re-flies the collision from its initial conditions
(``sitl.studies.reconstruct``); the residuals simulated − observed of each feature show *where*
the gap is (mean, a sign test across trials for consistency, and the trend with speed and ζ). Then
each candidate effect, a physically bounded one-parameter change of the contact model, is fitted by
leave-one-out across trials: for each held-out trial the parameter is chosen on the others
(on a grid of simulated values shared by all folds, so that every fold is fitted the same way),
and the held-out residual is kept. The ranking is by the held-out gap's shrink; the verdict
names an effect only if it halves the held-out gap, says *no effect needed* when the residuals
are not systematic, and *unexplained* otherwise.

Run it with ``crp gap --vehicle navi|spiri`` or ``crp gap --features CSV``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from sitl.runner import Runner, Workers

# feature: (observed column, simulated summary key, scale for the combined residual)
FEATURES = {
    "delta_init": ("exp_delta_init_m", "delta_init", 1e-3),  # 1 mm
    "first_contact_duration": ("exp_duration_s", "first_contact_duration", 2e-3),  # 2 ms: a
    # frame of the thesis's 500 frame/s camera
}
# candidate: its parameters, each (vehicle field, "scale" (multiples of nominal) or "abs",
# start grid, physical bounds in the same terms)
CANDIDATES = {
    "contact stiffness k (×)": (
        ("k_contact", "scale", np.geomspace(0.25, 16.0, 13), (0.05, 50.0)),
    ),
    "contact exponent n": (("n_contact", "abs", np.linspace(0.4, 1.6, 13), (0.2, 3.0)),),
    "contact stiffness and exponent (k ×, n)": (
        ("k_contact", "scale", np.geomspace(0.5, 4.0, 4), (0.05, 50.0)),
        ("n_contact", "abs", np.linspace(0.4, 1.0, 4), (0.2, 3.0)),
    ),
    "restitution e": (("restitution", "abs", np.linspace(0.1, 0.95, 12), (0.02, 0.99)),),
    "wall friction μ_C": (("mu_c", "abs", np.linspace(0.0, 0.8, 9), (0.0, 1.5)),),
}
FIT_BUDGET = 14  # least-squares evaluations (each every trial) per search box and parameter


def _sim(task) -> tuple[float, float]:
    from sitl.trial import run_trial
    from sitl.vehicle import load_vehicle

    vehicle_name, values, sc = task
    v = load_vehicle(vehicle_name)
    if values:
        v = replace(v, **dict(values))
    s = run_trial(v, sc).summary
    return (s.get("delta_init", math.nan), s.get("first_contact_duration", math.nan))


def _simulate_all(tasks, runner: Runner):
    return runner.map(_sim, tasks, "features-only gap", leave=False)


def _rms(r: np.ndarray, scale: np.ndarray) -> float:
    """RMS of the scaled residuals over trials and features."""
    return float(np.sqrt(np.nanmean((r / scale) ** 2)))


def _trial_loss(r: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """(n_trials,) mean squared scaled residual of each trial (inf where nothing simulated)."""
    with np.errstate(invalid="ignore"):
        loss = np.nanmean((r / scale) ** 2, axis=-1)
    return np.where(np.isfinite(loss), loss, np.inf)


def _fit(name, spec, vehicle, nominal, scs, obs, scale, before, runner: Runner) -> dict:
    """One candidate: its start grid, a continuous bounded fit from the best grid point
    (``sitl.gap.fit.optimize``, on the summed squared scaled residual), and leave-one-out
    folds over every simulated point, so that each reported value was simulated."""
    import itertools

    from sitl.gap import fit as gapfit

    fields = [f for f, *_ in spec]
    nominal_values = {f: float(getattr(nominal, f)) for f in fields}

    def absolute(values: dict[str, float]) -> dict[str, float]:
        return {
            f: values[f] * nominal_values[f] if kind == "scale" else values[f]
            for f, kind, *_ in spec
        }

    def simulate(points: list[dict[str, float]]) -> np.ndarray:
        tasks = [(vehicle, tuple(absolute(p).items()), sc) for p in points for sc in scs]
        return np.array(_simulate_all(tasks, runner)).reshape(len(points), len(scs), len(FEATURES))

    axes = []
    for f, kind, grid, _ in spec:
        nom = 1.0 if kind == "scale" else nominal_values[f]
        axes.append(sorted({*map(float, grid), nom}))
    grid = [dict(zip(fields, pt, strict=True)) for pt in itertools.product(*axes)]
    nominal_point = {f: 1.0 if kind == "scale" else nominal_values[f] for f, kind, *_ in spec}
    sims = {i: s for i, s in enumerate(simulate(grid))}
    losses = np.array([_trial_loss(sims[i] - obs, scale) for i in range(len(grid))])
    start = gapfit.leave_one_out(name, grid, losses, grid.index(nominal_point), relative=False)
    limits = {f: (float(lo), float(hi)) for f, _, _, (lo, hi) in spec}
    extra: list[np.ndarray] = []

    def evaluate(values: dict[str, float]) -> gapfit.Evaluation:
        if values in grid:  # the search's start: simulated already
            s = sims[grid.index(values)]
        else:
            s = simulate([values])[0]
            extra.append(s)
        z = (s - obs) / scale
        return _trial_loss(s - obs, scale), list(z)

    union, search = gapfit.optimize(start, evaluate, limits, FIT_BUDGET * len(spec), probes=True)
    all_sims = [sims[i] for i in range(len(grid))] + extra
    held = np.array([all_sims[k][i] - obs[i] for i, k in enumerate(union.fold_choice)])
    after = _rms(held, scale)
    params = {}
    for f, kind, *_ in spec:
        unit = "× nominal" if kind == "scale" else ""
        folds = [v[f] for v in union.fold_values]
        value = union.best_values[f]
        nom = nominal_point[f]
        params[f] = {
            "value": value * nominal_values[f] if kind == "scale" else value,
            "fitted": value,
            "unit": unit,
            "std": gapfit.jackknife(folds),
            "folds": [min(folds), max(folds)],
            "bounds": list(limits[f]),
            "searched": list(search.box[f]),
            "at_bound": gapfit.at_bound(value, limits[f], nom),
            "folds_at_bound": sum(gapfit.at_bound(x, limits[f], nom) is not None for x in folds),
            "widened": f in search.widened,
            "nominal": nominal_values[f],
        }
    return {
        "effect": name,
        "params": params,
        "heldout_gap_before": before,
        "heldout_gap_after": after,
        "shrink": 1.0 - after / before if before > 0 else 0.0,
        "simulations": len(scs) * (len(grid) + len(extra)),
    }


def _sign_test(r: np.ndarray) -> float:
    """Two-sided sign test p-value that residuals are centred on 0."""
    r = r[np.isfinite(r) & (r != 0)]
    n, k = len(r), int(np.sum(r > 0))
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(0, min(k, n - k) + 1)) / 2**n
    return min(1.0, 2 * tail)


def diagnose(vehicle: str = "navi", jobs: int | None = None, limit: int | None = None,
             candidates: tuple[str, ...] | None = None, features: str | None = None,
             scheduler=None, progress: bool = False) -> dict:  # fmt: skip
    """The report (see module docstring); ``limit`` trials and some ``candidates`` for a quick
    look (and the tests); ``features``: a CSV of the same columns as
    params/experiments/navi_appendix_a.csv instead of the thesis's own trials."""
    with Runner(Workers(jobs, scheduler), progress) as runner:
        return _diagnose(runner, vehicle, limit, candidates, features)


def _diagnose(runner: Runner, vehicle: str, limit: int | None,
              candidates: tuple[str, ...] | None, features: str | None) -> dict:  # fmt: skip
    from sitl.studies.reconstruct import load_experiments, scenario_for
    from sitl.vehicle import load_vehicle

    trials = load_experiments(vehicle, features)[:limit]
    scs = [scenario_for(vehicle, t) for t in trials]
    obs = np.array([[t[FEATURES[f][0]] for f in FEATURES] for t in trials], dtype=float)
    scale = np.array([FEATURES[f][2] for f in FEATURES])
    nominal = load_vehicle(vehicle)

    base = np.array(_simulate_all([(vehicle, (), sc) for sc in scs], runner))
    resid = base - obs
    where = {}
    speed = np.array([t["speed_m_s"] for t in trials])
    zeta = np.array([t["zeta_deg"] for t in trials])
    for j, f in enumerate(FEATURES):
        r = resid[:, j]
        where[f] = {
            "mean_residual": float(np.nanmean(r)),
            "positive_in": f"{int(np.sum(r > 0))}/{int(np.sum(np.isfinite(r)))}",
            "sign_test_p": _sign_test(r),
            "slope_per_m_s": float(np.polyfit(speed, r, 1)[0]),
            "slope_per_deg_zeta": float(np.polyfit(zeta, r, 1)[0]),
        }
    systematic = any(w["sign_test_p"] < 0.01 for w in where.values())
    before = _rms(resid, scale)
    ranking = []
    for name, spec in CANDIDATES.items():
        if candidates is not None and name not in candidates:
            continue
        ranking.append(_fit(name, spec, vehicle, nominal, scs, obs, scale, before, runner))
    ranking.sort(key=lambda r: -r["shrink"])
    best = ranking[0]
    if not systematic:
        verdict = None
        reason = "no effect needed: the residuals are not systematic (sign test p >= 0.01)"
    elif best["shrink"] >= 0.5:
        verdict = best["effect"]
        reason = f"{best['effect']} halves the held-out gap ({100 * best['shrink']:.0f}% shrink)"
        # a rival of another family (no parameter in common: k alone and (k, n) are one
        # family) as good: these data cannot tell them apart, say so rather than pick one
        rivals = [
            r["effect"]
            for r in ranking[1:]
            if r["shrink"] >= best["shrink"] - 0.05 and not set(r["params"]) & set(best["params"])
        ]
        if rivals:
            reason += f"; low confidence: {' and '.join(rivals)} as good within 5 points"
    else:
        verdict = None
        reason = "unexplained: no candidate halves the held-out gap"
    warnings = [
        f"{r['effect']}: {f} = {p['value']:.4g} is on its {p['at_bound'] or 'bound in some folds'}"
        f" bound [{p['bounds'][0]:g}, {p['bounds'][1]:g}]{' ' + p['unit'] if p['unit'] else ''}"
        f" ({p['folds_at_bound']}/{len(trials)} folds on a bound)"
        for r in ranking
        for f, p in r["params"].items()
        if p["at_bound"] is not None or p["folds_at_bound"]
    ]
    return {"vehicle": vehicle, "trials": len(trials), "where": where, "ranking": ranking,
            "verdict": verdict, "reason": reason, "warnings": warnings}  # fmt: skip


def format_report(rep: dict) -> str:
    lines = [f"features-only gap diagnosis, {rep['vehicle']}, {rep['trials']} trials", "where:"]
    for f, w in rep["where"].items():
        lines.append(
            f"  {f}: mean sim - real {w['mean_residual']:+.4g}, positive in {w['positive_in']},"
            f" sign test p {w['sign_test_p']:.2g}, slope {w['slope_per_m_s']:+.3g} per m/s, "
            f"{w['slope_per_deg_zeta']:+.3g} per deg ζ"
        )
    lines.append(
        "ranking (leave-one-out held-out gap, scaled RMS; fitted value ± jackknife σ, the folds' "
        "range, the physical bounds):"
    )
    for r in rep["ranking"]:
        lines.append(
            f"  {r['effect']:<40} {r['heldout_gap_before']:7.2f} -> "
            f"{r['heldout_gap_after']:7.2f}  shrink {100 * r['shrink']:5.1f}%"
        )
        for f, p in r["params"].items():
            unit = f" {p['unit']}" if p["unit"] else ""
            flag = f"  ON ITS {p['at_bound'].upper()} BOUND" if p["at_bound"] else ""
            wid = "  (search widened)" if p["widened"] else ""
            lines.append(
                f"      {f} = {p['value']:.4g} ({p['fitted']:.4g} ± {p['std']:.2g}{unit}; folds "
                f"{p['folds'][0]:.4g}..{p['folds'][1]:.4g}; bounds {p['bounds'][0]:g}..."
                f"{p['bounds'][1]:g}; nominal {p['nominal']:.4g}){flag}{wid}"
            )
    for w in rep.get("warnings", []):
        lines.append(f"warning: {w}")
    lines.append(f"verdict: {rep['verdict']} ({rep['reason']})")
    return "\n".join(lines)


# ----- Spiri, Table 4–2: categories only ------------------------------------------------------
DIRECTION = {"AB": "away", "AS": "away", "L": "level", "TS": "toward", "TB": "toward"}
SPIRI_CANDIDATES = {
    # (fore τ, aft τ) of the rotor speeds' decay to zero after first contact (§4.1.4)
    "rotor shut-off after contact": [
        (f, a) for f in (0.02, 0.05, 0.1, 0.2) for a in (0.1, 0.2, 0.4, 0.8, 1.6)
    ],
    "contact stiffness k (×)": [("k_contact", s) for s in (0.25, 0.5, 2.0, 4.0, 8.0)],
    "restitution e": [("restitution", e) for e in (0.1, 0.3, 0.5, 0.7, 0.95)],
    "wall friction μ_C": [("mu_c", m) for m in (0.0, 0.15, 0.45, 0.6, 0.8)],
}


def _spiri_sim(task) -> str:
    from sitl.studies.reconstruct import scenario_for
    from sitl.trial import run_trial
    from sitl.vehicle import load_vehicle

    trial, effect, value = task
    v = load_vehicle("spiri")
    sc = scenario_for("spiri", trial, shutoff=False)
    if effect == "rotor shut-off after contact":
        fore, aft = value
        sc = replace(sc, rotor_shutoff=(fore, aft, aft, fore))
    elif effect is not None:
        field, x = value
        v = replace(v, **{field: getattr(v, field) * x if field == "k_contact" else x})
    return run_trial(v, sc).summary.get("category", "none")


def diagnose_spiri(jobs: int | None = None, scheduler=None, progress: bool = False) -> dict:
    """Which effect makes Spiri's simulated categories agree with Table 4–2's experiments:
    leave-one-out on the flip direction (toward, away, level) of each trial."""
    from sitl.studies.reconstruct import load_experiments

    trials = load_experiments("spiri")
    truth = [DIRECTION[t["exp_category"]] for t in trials]
    with Runner(Workers(jobs, scheduler), progress) as pool:
        base = pool.map(
            _spiri_sim, [(t, None, None) for t in trials], "Spiri, no effect", leave=False
        )
        n = len(trials)

        def rate(cats, idx) -> float:
            return sum(DIRECTION.get(cats[i], "none") != truth[i] for i in idx) / len(idx)

        before = rate(base, range(n))
        ranking = []
        for effect, grid in SPIRI_CANDIDATES.items():
            tasks = [(t, effect, g) for g in grid for t in trials]
            cats = pool.map(_spiri_sim, tasks, f"Spiri, {effect}", leave=False)
            table = [cats[k * n:(k + 1) * n] for k in range(len(grid))]  # fmt: skip
            held, chosen = [], []
            for i in range(n):
                train = [k for k in range(n) if k != i]
                k_best = min(range(len(grid)), key=lambda k: rate(table[k], train))
                chosen.append(grid[k_best])
                held.append(DIRECTION.get(table[k_best][i], "none") != truth[i])
            after = sum(held) / n
            ranking.append({
                "effect": effect, "chosen_per_fold": chosen,
                "heldout_gap_before": before, "heldout_gap_after": after,
                "shrink": 1.0 - after / before if before > 0 else 0.0,
                "categories_at_the_most_chosen": table[max(
                    range(len(grid)), key=lambda k: chosen.count(grid[k]))],
            })  # fmt: skip
    ranking.sort(key=lambda r: -r["shrink"])
    best = ranking[0]
    if before == 0:
        verdict, reason = None, "no effect needed: the directions already agree"
    elif best["shrink"] >= 0.5:
        verdict = best["effect"]
        reason = f"{verdict} removes {100 * best['shrink']:.0f}% of the held-out disagreement"
        rivals = [r["effect"] for r in ranking[1:] if r["shrink"] >= best["shrink"] - 0.05]
        if rivals:
            reason += f"; low confidence: {' and '.join(rivals)} as good"
    else:
        verdict, reason = None, "unexplained: no candidate halves the held-out disagreement"
    return {
        "vehicle": "spiri",
        "trials": n,
        "experiment": [t["exp_category"] for t in trials],
        "without_effect": base,
        "ranking": ranking,
        "verdict": verdict,
        "reason": reason,
    }


def format_spiri(rep: dict) -> str:
    lines = [f"Spiri, Table 4-2 ({rep['trials']} trials), flip direction vs experiment:",
             f"  experiment:     {' '.join(rep['experiment'])}",
             f"  ours, no effect: {' '.join(rep['without_effect'])}"]  # fmt: skip
    for r in rep["ranking"]:
        lines.append(f"  {r['effect']:<30} held-out disagreement {r['heldout_gap_before']:.2f} -> "
                     f"{r['heldout_gap_after']:.2f} (shrink {100 * r['shrink']:.0f}%): "
                     f"{' '.join(r['categories_at_the_most_chosen'])}")  # fmt: skip
    lines.append(f"verdict: {rep['verdict']} ({rep['reason']})")
    return "\n".join(lines)
