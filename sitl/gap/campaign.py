"""The recovery campaign on the calibrated model beside the nominal: does the Collision Recovery
Pipeline still recover the vehicle as the logs showed it?

``crp gap`` flies ``crp montecarlo``'s full-pipeline campaign (§5.6.2: Table 5–2's draws, the SITL
with the onboard pipeline and characterization, success within 3 s of first contact) twice, on
the same draws and noise seeds: once on the vehicle file and once on ``OUT/model.toml``, with the
IMU's noise (the calibrated model's measured noise levels are part of it). The report shows
success rate, recovery time and drift of both side by side.
"""

from __future__ import annotations

from pathlib import Path

FIGURES = (
    ("success_rate", "success rate", ""),
    ("median_recovery_time_s", "median recovery time", "s"),
    ("median_horizontal_drift_m", "median horizontal drift", "m"),
    ("min_drift_away_from_wall_m", "least drift away from the wall", "m"),
    ("median_height_loss_m", "median height loss", "m"),
    ("failures", "failures", ""),
)


def recovery_campaign(model_path: Path, vehicle: str, trials: int, seed: int, jobs=None,
                      scheduler=None, progress: bool = False) -> dict:  # fmt: skip
    """Both campaigns' summaries (``sitl.studies.montecarlo.summarize``) and how to re-run
    them; the calibrated one is skipped (it is the nominal one) when the model holds no change."""
    from sitl.gap.model import load_model
    from sitl.studies.montecarlo import draw_trials, run_campaign, summarize

    model = load_model(model_path)
    same = not model.effects and model.noise == (1.0, 1.0)
    out: dict = {
        "trials": trials,
        "seed": seed,
        "noise": True,
        "commands": {
            "nominal": f"crp montecarlo --campaign full --trials {trials} --seed {seed} "
            f"--vehicle {vehicle} --noise",
            "calibrated": f"crp montecarlo --campaign full --trials {trials} --seed {seed} "
            f"--model {model_path} --noise",
        },
        "same_model": same,
    }
    runs = {"nominal": ""} if same else {"nominal": "", "calibrated": str(model_path)}
    for name, path in runs.items():
        drawn = draw_trials(trials, seed, "full", vehicle, True, True, model=path)
        rows = run_campaign(drawn, jobs=jobs, scheduler=scheduler, progress=progress)
        out[name] = summarize(rows)
    if same:
        out["calibrated"] = out["nominal"]
    return out


def format_campaign(c: dict) -> list[str]:
    """The console lines: each figure, nominal beside calibrated."""
    if not c:
        return []
    head = (f"recovery campaign ({c['trials']} full-pipeline trials of Table 5-2, seed "
            f"{c['seed']}, IMU noise on), nominal → calibrated model"
            + (" (the same model: nothing named)" if c["same_model"] else "") + ":")  # fmt: skip
    lines = [head]
    for key, label, unit in FIGURES:
        a, b = c["nominal"].get(key), c["calibrated"].get(key)
        if a is None and b is None:
            continue
        lines.append(f"  {label:32s} {_fmt(a, key)} → {_fmt(b, key)} {unit}".rstrip())
    return lines


def _fmt(x, key: str) -> str:
    if x is None:
        return "–"
    if key == "success_rate":
        return f"{100 * x:.0f} %"
    if key == "failures":
        return f"{int(x)}"
    return f"{x:.3f}"
