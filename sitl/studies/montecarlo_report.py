"""``crp montecarlo`` output: per-trial CSV, JSON summary, plots like Figures 5–6 to 5–16 and a
self-contained HTML report that shows them with the summary tables."""

from __future__ import annotations

import base64
import html
import json
import math
import os
import platform
import time
from pathlib import Path

import numpy as np

from sitl.studies.montecarlo import campaign_runner, draw_trials, run_campaign, summarize
from sitl.studies.tables import write_csv

# The thesis's figures for the same campaigns (§5.5.3–5.5.4, §5.6.2–5.6.6)
THESIS = {
    "phase": {"not_colliding": 33, "median_detection_delay_ms": 4.1,
              "median_wall_normal_error_deg": 0.27},
    "full_char": {"success_rate": 0.93, "median_recovery_time_s": 0.35,
                  "median_horizontal_drift_m": 0.24, "median_height_loss_m": 0.075},
    "full_nochar": {"success_rate": 0.91, "median_recovery_time_s": 0.30,
                    "median_horizontal_drift_m": 0.16, "median_height_loss_m": 0.079},
}  # fmt: skip
CATEGORY_COLOURS = {"AB": "tab:blue", "AS": "tab:cyan", "L": "tab:gray", "TS": "tab:orange",
                    "TB": "tab:red"}  # fmt: skip


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    return v


# ----- plots ---------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _col(rows, key):
    return np.array([r.get(key, math.nan) for r in rows if r.get("collided")], dtype=float)


def plot_phase(rows: list[dict], out: Path) -> list[Path]:
    plt = _plt()
    hit = [r for r in rows if r.get("collided")]
    paths = []
    fig, ax = plt.subplots(1, 2, figsize=(9, 4))
    ax[0].boxplot([_col(hit, "detection_delay_ms")], showfliers=True)
    ax[0].set_ylabel("t_D − t_C (ms)")
    ax[0].set_title("Time to detection (Fig. 5–6)")
    ax[0].set_xticks([1], ["Monte Carlo"])
    err = _col(hit, "wall_normal_error_deg")
    ax[1].boxplot([err[np.isfinite(err)]], showfliers=True)
    ax[1].set_ylabel("wall-normal error (deg)")
    ax[1].set_title("Wall-normal error (Fig. 5–7)")
    ax[1].set_xticks([1], ["Monte Carlo"])
    fig.tight_layout()
    paths.append(_save(fig, out / "fig5-6_5-7_detection.png"))

    fig, ax = plt.subplots(2, 2, figsize=(9, 6))
    inputs = (
        ("inclination_deg", "1: inclination ζ (deg)"),
        ("accel_xy_g", "2: ‖a_xy‖ (g)"),
        ("flip_angle_deg", "3: flip angle η (deg)"),
        ("omega_xy", "4: ‖ω_xy‖ (rad/s)"),
    )
    for a, (key, label) in zip(ax.flat, inputs, strict=True):
        v = _col(hit, key)
        a.hist(v[np.isfinite(v)], bins=30, color="tab:blue", alpha=0.8)
        a.set_xlabel(label)
    fig.suptitle("Fuzzy Logic Process inputs (Fig. 5–8)")
    fig.tight_layout()
    paths.append(_save(fig, out / "fig5-8_flp_inputs.png"))

    fig, ax = plt.subplots(1, 3, figsize=(12, 4), sharey=True)
    titles = {"cri": "both rule sets", "cri_rs1": "rule set 1 only", "cri_rs2": "rule set 2 only"}
    for a, (key, title) in zip(ax, titles.items(), strict=True):
        for cat, colour in CATEGORY_COLOURS.items():
            sel = [r for r in hit if r.get("category") == cat]
            a.scatter([r.get(key, math.nan) for r in sel], [r["omega_xy_peak"] for r in sel],
                      s=8, color=colour, label=cat)  # fmt: skip
        a.set_xlabel("CRI")
        a.set_title(title)
        a.set_xlim(-1, 1)
        a.grid(alpha=0.3)
    ax[0].set_ylabel("‖ω_xy‖ peak (rad/s)")
    ax[0].legend(fontsize=8)
    fig.suptitle("‖ω_xy‖ peak against CRI (Fig. 5–9)")
    fig.tight_layout()
    paths.append(_save(fig, out / "fig5-9_cri_omega.png"))
    return paths


def plot_full(campaigns: dict[str, list[dict]], out: Path) -> list[Path]:
    plt = _plt()
    names = [n for n in ("full_char", "full_nochar") if n in campaigns]
    if not names:
        return []
    label = {"full_char": "with characterization", "full_nochar": "without characterization"}
    paths = []
    fig, ax = plt.subplots(1, len(names), figsize=(5 * len(names), 4), squeeze=False)
    for a, name in zip(ax[0], names, strict=True):
        hit = [r for r in campaigns[name] if r.get("collided")]
        for ok, marker, colour, text in ((True, "o", "tab:green", "success"),
                                         (False, "x", "tab:red", "failure")):  # fmt: skip
            sel = [r for r in hit if r["success"] == ok]
            a.scatter([r["zeta_deg"] for r in sel], [r["speed"] for r in sel], s=10,
                      marker=marker, color=colour, label=f"{text} ({len(sel)})")  # fmt: skip
        a.axvline(28.0, color="k", lw=0.5, ls=":")
        a.set_xlabel("initial inclination ζ (deg)")
        a.set_ylabel("incoming speed (m/s)")
        a.set_title(label[name])
        a.legend(fontsize=8)
    fig.suptitle("Recovery success and failure (Fig. 5–13)")
    fig.tight_layout()
    paths.append(_save(fig, out / "fig5-13_success.png"))

    fig, ax = plt.subplots(1, 3, figsize=(12, 4))
    for a, (key, ylabel, title) in zip(ax, (
        ("recovery_time", "recovery time (s)", "Fig. 5–14"),
        ("horizontal_drift", "horizontal drift (m)", "Fig. 5–15"),
        ("height_loss", "height loss (m)", "Fig. 5–16"),
    ), strict=True):  # fmt: skip
        data = []
        for name in names:
            v = _col([r for r in campaigns[name] if r.get("success")], key)
            data.append(v[np.isfinite(v)])
        a.boxplot(data, showfliers=True)
        a.set_xticks(range(1, len(names) + 1), [label[n].split()[0] for n in names])
        a.set_ylabel(ylabel)
        a.set_title(title)
        a.grid(alpha=0.3)
    fig.tight_layout()
    paths.append(_save(fig, out / "fig5-14_16_recovery.png"))
    return paths


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    _plt().close(fig)
    return path


# ----- report --------------------------------------------------------------------------------
def _fmt(v) -> str:
    if isinstance(v, float):
        return "—" if not math.isfinite(v) else f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"{k} {x}" for k, x in v.items())
    return str(v)


def summary_table(summaries: dict[str, dict]) -> str:
    """Markdown: every campaign's figures, the thesis's beside them where it gives one."""
    lines = ["| campaign | figure | thesis | ours |", "| --- | --- | --- | --- |"]
    for name, s in summaries.items():
        for key, value in s.items():
            thesis = THESIS.get(name, {}).get(key)
            lines.append(f"| {name} | {key} | {_fmt(thesis) if thesis is not None else ''} | "
                         f"{_fmt(value)} |")  # fmt: skip
    return "\n".join(lines)


def write_html(summaries: dict[str, dict], images: list[Path], meta: dict, path: Path) -> Path:
    rows = []
    for name, s in summaries.items():
        for key, value in s.items():
            thesis = THESIS.get(name, {}).get(key)
            rows.append(f"<tr><td>{name}</td><td>{html.escape(key)}</td>"
                        f"<td>{'' if thesis is None else _fmt(thesis)}</td>"
                        f"<td>{html.escape(_fmt(value))}</td></tr>")  # fmt: skip
    figures = "".join(
        f'<figure><img alt="{p.stem}" src="data:image/png;base64,'
        f'{base64.b64encode(p.read_bytes()).decode()}"><figcaption>{p.stem}</figcaption></figure>'
        for p in images
    )
    meta_html = "".join(
        f"<li>{html.escape(k)}: {html.escape(str(v))}</li>" for k, v in meta.items()
    )
    path.write_text(f"""<!doctype html><html><head><meta charset="utf-8">
<title>crp Monte Carlo</title><style>body{{font-family:sans-serif;max-width:1100px;margin:auto}}
table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:2px 8px}}
img{{max-width:100%}}</style></head><body><h1>crp Monte Carlo campaigns (thesis §5.5, §5.6)</h1>
<ul>{meta_html}</ul><table><tr><th>campaign</th><th>figure</th><th>thesis</th><th>ours</th></tr>
{"".join(rows)}</table>{figures}</body></html>""")
    return path


# ----- command -------------------------------------------------------------------------------
def _airmode(args) -> int:
    a = getattr(args, "airmode", None)
    return -1 if a is None else int(a)


def run(args) -> int:
    """``crp montecarlo`` from parsed arguments."""
    from sitl.gap.model import load_for_command

    # a bad model file is refused before any trial flies
    model, vehicle = load_for_command(getattr(args, "model", None), args.vehicle)
    vehicle = vehicle or "navi"
    model_path = str(model.path) if model is not None else ""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plan = {"phase": [("phase", "phase", True)],
            "full": [("full_char", "full", True), ("full_nochar", "full", False)]}  # fmt: skip
    chosen = plan["phase"] + plan["full"] if args.campaign == "all" else plan[args.campaign]
    campaigns: dict[str, list[dict]] = {}
    summaries: dict[str, dict] = {}
    timings: dict[str, float] = {}
    # one pool of workers for every campaign of the run: their start-up is paid once
    runner = campaign_runner(args.jobs, args.scheduler, not args.quiet, vehicle)
    try:
        for name, kind, characterization in chosen:
            trials = draw_trials(args.trials, args.seed, kind, vehicle, characterization,
                                 args.noise, law=getattr(args, "law", None) or "",
                                 start=getattr(args, "start", "approach"),
                                 detector=getattr(args, "detector", None) or "",
                                 airmode=_airmode(args), model=model_path)  # fmt: skip
            t0 = time.perf_counter()
            rows = run_campaign(trials, runner=runner)
            timings[name] = time.perf_counter() - t0
            campaigns[name] = rows
            summaries[name] = summarize(rows)
            write_csv(rows, out / f"{name}.csv")
            if not args.quiet:
                print(f"{name}: {len(rows)} trials in {timings[name]:.1f} s")
    finally:
        runner.close()
    meta = {
        "seed": args.seed,
        "trials": args.trials,
        "vehicle": vehicle,
        "model": model.describe() if model is not None else None,
        "imu_noise": args.noise,
        "workers": args.scheduler or f"{args.jobs or 'all'} local processes",
        "wall_time_s": {k: round(v, 1) for k, v in timings.items()},
        "machine": f"{platform.machine()}, Python {platform.python_version()}",
        "command": f"crp montecarlo --campaign {args.campaign} --trials {args.trials} "
        f"--seed {args.seed} --vehicle {vehicle}"
        + (f" --model {model_path}" if model_path else "")
        + (" --noise" if args.noise else "")
        + (f" --law {args.law}" if getattr(args, "law", None) else "")
        + (f" --detector {args.detector}" if getattr(args, "detector", None) else "")
        + f" --start {getattr(args, 'start', 'approach')}"
        + (f" --airmode {_airmode(args)}" if _airmode(args) >= 0 else ""),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }
    (out / "summary.json").write_text(
        json.dumps({"meta": meta, "summaries": _clean(summaries), "thesis": THESIS}, indent=2)
    )
    images: list[Path] = []
    if not args.no_plots:
        if "phase" in campaigns:
            images += plot_phase(campaigns["phase"], out)
        images += plot_full(campaigns, out)
        write_html(summaries, images, meta, out / "report.html")
    print(summary_table(summaries))
    print(f"wrote {out}/: " + ", ".join(sorted(p.name for p in out.iterdir())))
    return 0
