"""``crp gap`` output: ``OUT/report.json`` and a self-contained ``OUT/report.html``.

The diagnosis itself is computed elsewhere (``where``, ``fit``); this module only writes it. The
JSON is the report dict made strict (NaN and ±inf become ``null``, numpy scalars and arrays
become Python numbers and lists). The HTML shows, from the same dict and the aligned time series,
the verdict, a heat map of where the simulation disagrees, the residuals against time per signal,
real-against-simulated scatters of the event features, the ranking of candidate effects and the
forward selection, each with its table. Every plot is an embedded base64 PNG and every string is
HTML-escaped; the page loads nothing from outside.

Units: time in s (``series[trial]["t"]`` is relative to first contact), ``elapsed_s`` in s,
``shrink`` a fraction (shown in %), gaps and z values in noise units (dimensionless); every other
quantity carries its own ``unit`` in the dict.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
import warnings
from collections.abc import Iterable
from pathlib import Path

import numpy as np

# Edges of the post-contact windows (s since first contact): "first contact" starts at 0, then
# 0–50 ms, 50–150 ms, 150–500 ms and "recovery" after 0.5 s.
WINDOW_EDGES_S = (0.0, 0.05, 0.15, 0.5)
DPI = 90
CONFIDENCE_COLOURS = {"high": "tab:green", "low": "tab:orange", "none": "tab:gray"}
STATUS_COLOURS = {
    "named": "#1a7f37",
    "no effect needed": "#0969da",
    "unexplained": "#cf222e",
    "low confidence": "#bf8700",
}
DASH = "–"


# ----- JSON ----------------------------------------------------------------------------------
def _jsonable(v):
    """``v`` with NaN/±inf as None, numpy scalars/arrays as Python numbers/lists, tuples and sets
    as lists, paths as strings and dict keys as strings."""
    if v is None or isinstance(v, (bool, str)):
        return v
    if isinstance(v, np.generic):  # before float: np.float64 is a float subclass
        item = v.item()
        return _jsonable(item) if not isinstance(item, np.generic) else str(item)
    if isinstance(v, int):
        return v
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, dict):
        return {k if isinstance(k, str) else str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, set, frozenset)):
        return [_jsonable(x) for x in v]
    if isinstance(v, os.PathLike):
        return os.fspath(v)
    return str(v)


def write_json(report: dict, out_dir: Path) -> Path:
    """Write ``out_dir/report.json`` (indent 2, UTF-8) and return its path.

    NaN and ±inf anywhere in ``report`` become ``null``; numpy scalars and arrays become Python
    floats/ints and lists, so the file parses with any strict JSON reader. Units are those of the
    report dict (see the module docstring); nothing is rescaled.
    """
    path = Path(out_dir) / "report.json"
    text = json.dumps(_jsonable(report), indent=2, allow_nan=False, ensure_ascii=False)
    path.write_text(text + "\n", encoding="utf-8")
    return path


# ----- formatting ----------------------------------------------------------------------------
def _e(v) -> str:
    return html.escape(str(v), quote=True)


def _num(v) -> float:
    """``v`` as a float; NaN for None and non-numbers."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _f(v, spec: str = ".3g") -> str:
    """A number for a table cell; "–" for None, NaN, inf and non-numbers (not escaped)."""
    if v is None or isinstance(v, bool):
        return DASH if v is None else ("yes" if v else "no")
    x = _num(v)
    if not math.isfinite(x):
        return DASH
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return format(x, spec)


def _pct(v) -> str:
    x = _num(v)
    return DASH if not math.isfinite(x) else f"{100.0 * x:.1f} %"


def _yes(v) -> str:
    return DASH if v is None else ("yes" if v else "no")


def _with_unit(text: str, unit) -> str:
    return text if not unit or text == DASH else f"{text} {unit}"


def _mean_ci(mean, ci, unit=None) -> str:
    """ "mean [lo, hi] unit" (95 % CI), escaped."""
    text = _f(mean)
    if text != DASH and isinstance(ci, (list, tuple, np.ndarray)) and len(ci) == 2:
        text += f" [{_f(ci[0])}, {_f(ci[1])}]"
    return _e(_with_unit(text, unit))


def _r_p(dep) -> str:
    if not isinstance(dep, dict) or _f(dep.get("r")) == DASH:
        return DASH
    return f"{_f(dep.get('r'), '.2f')} (p {_f(dep.get('p'), '.2g')})"


def _params(params) -> str:
    if not isinstance(params, dict) or not params:
        return DASH
    parts = []
    for name, p in params.items():
        if isinstance(p, dict):
            text = _f(p.get("value"))
            if _f(p.get("std")) != DASH:
                text += f" ± {_f(p.get('std'), '.2g')}"
            parts.append(f"{name} = {_with_unit(text, p.get('unit'))}")
        else:
            parts.append(f"{name} = {_f(p)}")
    return "; ".join(parts)


def _table(header: list[str], rows: list[list[str]], row_classes: list[str] | None = None) -> str:
    """An HTML table; ``header`` is plain text (escaped here), ``rows`` hold escaped HTML."""
    head = "".join(f"<th>{_e(h)}</th>" for h in header)
    classes = row_classes or [""] * len(rows)
    body = "".join(
        (f'<tr class="{cls}">' if cls else "<tr>") + "".join(f"<td>{c}</td>" for c in r) + "</tr>"
        for r, cls in zip(rows, classes, strict=True)
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _note(text: str) -> str:
    return f'<p class="note">{_e(text)}</p>'


# ----- plots ---------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _mpl(s) -> str:
    """A label for matplotlib: "$" would start mathtext."""
    return str(s).replace("$", r"\$")


def _png(fig) -> str:
    """The figure as base64 PNG (dpi ``DPI``); closes it."""
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=DPI)
    finally:
        _plt().close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _img(data: str | None, alt: str) -> str:
    if data is None:
        return ""
    return f'<figure><img alt="{_e(alt)}" src="data:image/png;base64,{data}"></figure>'


def _arr(v) -> np.ndarray:
    """``v`` (list with None/NaN, array, None) as a 1-D float array."""
    if v is None:
        return np.array([], dtype=float)
    try:
        return np.asarray(v, dtype=float).ravel()
    except (TypeError, ValueError):
        return np.array([_num(x) for x in v], dtype=float)


def _ordered(first: Iterable, more: Iterable) -> list:
    out: list = []
    for x in (*first, *more):
        if x is not None and x not in out:
            out.append(x)
    return out


def plot_heatmap(where: dict) -> str | None:
    """Heat map signals × windows of the cell z values (noise units); systematic cells get an
    asterisk and a black border. Base64 PNG, or None without cells."""
    cells = [c for c in (where.get("cells") or []) if isinstance(c, dict)]
    if not cells:
        return None
    signals = _ordered(where.get("signals") or [], (c.get("signal") for c in cells))
    windows = _ordered(where.get("windows") or [], (c.get("window") for c in cells))
    if not signals or not windows:
        return None
    z = np.full((len(signals), len(windows)), np.nan)
    systematic = np.zeros(z.shape, dtype=bool)
    for c in cells:
        if c.get("signal") in signals and c.get("window") in windows:
            i, j = signals.index(c["signal"]), windows.index(c["window"])
            z[i, j] = _num(c.get("z"))
            systematic[i, j] = bool(c.get("systematic"))
    finite = np.abs(z[np.isfinite(z)])
    vmax = max(3.0, float(np.percentile(finite, 95))) if finite.size else 3.0
    plt = _plt()
    from matplotlib.patches import Rectangle

    cmap = plt.get_cmap("RdBu_r").with_extremes(bad="#dddddd")
    fig, ax = plt.subplots(figsize=(3.0 + 1.1 * len(windows), 1.6 + 0.34 * len(signals)))
    im = ax.imshow(np.ma.masked_invalid(z), cmap=cmap, vmin=-vmax, vmax=vmax, aspect="auto")
    for i in range(len(signals)):
        for j in range(len(windows)):
            text = DASH if not math.isfinite(z[i, j]) else f"{z[i, j]:.1f}"
            if systematic[i, j]:
                text += "*"
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="k", lw=1.8))
            dark = math.isfinite(z[i, j]) and abs(z[i, j]) > 0.6 * vmax
            ax.text(
                j,
                i,
                text,
                ha="center",
                va="center",
                fontsize=7,
                color="white" if dark else "black",
                fontweight="bold" if systematic[i, j] else "normal",
            )
    ax.set_xticks(range(len(windows)), [_mpl(w) for w in windows], rotation=25, ha="right")
    ax.set_yticks(range(len(signals)), [_mpl(s) for s in signals])
    fig.colorbar(im, ax=ax, extend="both", label="z (residual mean / noise)")
    title = "real − simulated, z per signal and window (* systematic)"
    if where.get("subsystem"):
        title += f"\nsubsystem: {_mpl(where['subsystem'])}"
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return _png(fig)


def _median_residuals(series: dict, signal: str):
    """Common time grid (s) and the medians across trials of real − before, real − after (None
    if no trial has "after") and of the band half-width; None if no trial has the signal."""
    trials = []
    for tr in series.values():
        if not isinstance(tr, dict):
            continue
        sig = (tr.get("signals") or {}).get(signal)
        t = _arr(tr.get("t"))
        if not isinstance(sig, dict) or np.isfinite(t).sum() < 2:
            continue
        real, before = _arr(sig.get("real")), _arr(sig.get("before"))
        after = None if sig.get("after") is None else _arr(sig.get("after"))
        band = _arr(sig.get("band"))
        n = min(t.size, real.size, before.size)
        if n == 0:
            continue
        band = np.abs(band[:n]) if band.size >= n else np.full(n, np.nan)
        res_a = real[:n] - after[:n] if after is not None and after.size >= n else None
        trials.append((t[:n], real[:n] - before[:n], res_a, band))
    if not trials:
        return None
    t0 = trials[0][0]
    same = all(tr[0].size == t0.size and np.allclose(tr[0], t0, equal_nan=True) for tr in trials)
    if same:
        grid = t0
    else:
        steps = np.concatenate([np.diff(np.sort(tr[0][np.isfinite(tr[0])])) for tr in trials])
        steps = steps[steps > 0]
        lo = min(float(np.nanmin(tr[0])) for tr in trials)
        hi = max(float(np.nanmax(tr[0])) for tr in trials)
        dt = float(np.median(steps)) if steps.size else (hi - lo) / 200 or 1.0
        grid = np.linspace(lo, hi, int(min(4000, max(2, round((hi - lo) / dt) + 1))))

    def on_grid(t, y):
        if same:
            return y
        m = np.isfinite(t)
        order = np.argsort(t[m])
        return np.interp(grid, t[m][order], y[m][order], left=np.nan, right=np.nan)

    def median(ys):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns
            return np.nanmedian(np.vstack(ys), axis=0)

    res_b = median([on_grid(tr[0], tr[1]) for tr in trials])
    afters = [on_grid(tr[0], tr[2]) for tr in trials if tr[2] is not None]
    res_a = median(afters) if afters else None
    band = median([on_grid(tr[0], tr[3]) for tr in trials])
    return grid, res_b, res_a, band


def plot_residuals(series: dict, signals: list[str], units: dict, after_label: str) -> str | None:
    """Grid of small plots, one per signal: against time since first contact (s), the median
    across trials of real − before and real − after, a grey ±band (median 1-σ noise half-width)
    around zero and vertical lines at the window edges. Base64 PNG, or None without data."""
    data = {}
    for s in signals:
        m = _median_residuals(series, s)
        if m is not None and (
            np.isfinite(m[1]).any() or (m[2] is not None and np.isfinite(m[2]).any())
        ):
            data[s] = m
    if not data:
        return None
    plt = _plt()
    ncols = min(4, len(data))
    nrows = math.ceil(len(data) / ncols)
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(3.1 * ncols, 2.1 * nrows + 0.6), sharex=True, squeeze=False
    )
    handles = None
    for ax, (s, (t, res_b, res_a, band)) in zip(axes.flat, data.items(), strict=False):
        if np.isfinite(band).any():
            ax.fill_between(t, -band, band, color="0.8", lw=0, label="±1σ noise band")
        ax.axhline(0.0, color="0.5", lw=0.5)
        for edge in WINDOW_EDGES_S:
            ax.axvline(edge, color="k", lw=0.5, ls=":")
        ax.plot(t, res_b, color="tab:red", lw=1.0, label="real − nominal sim")
        if res_a is not None:
            ax.plot(t, res_a, color="tab:blue", lw=1.0, label=f"real − sim + {_mpl(after_label)}")
        ax.set_title(_mpl(s), fontsize=8)
        ax.tick_params(labelsize=7)
        if units.get(s):
            ax.set_ylabel(_mpl(units[s]), fontsize=7)
        if handles is None:
            handles = ax.get_legend_handles_labels()
    for ax in list(axes.flat)[len(data) :]:
        ax.set_visible(False)
    for i, ax in enumerate(list(axes.flat)[: len(data)]):
        if i + ncols >= len(data):  # lowest visible plot of its column
            ax.set_xlabel("t − t_contact (s)", fontsize=7)
            ax.xaxis.set_tick_params(labelbottom=True)
    if handles:
        fig.legend(*handles, loc="upper center", ncol=3, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.45 / fig.get_figheight()))
    return _png(fig)


def plot_features(features: list[dict]) -> tuple[str | None, list[str]]:
    """One scatter per feature: real (x) against simulated (y), nominal and after the fit, with
    y = x. Returns the base64 PNG (None if nothing to plot) and the features skipped for lack of
    finite values."""
    usable, skipped = [], []
    for ft in features:
        real = _arr(ft.get("real"))
        pairs = []
        for key in ("sim", "sim_after"):
            if ft.get(key) is None:
                continue
            sim = _arr(ft.get(key))
            n = min(real.size, sim.size)
            x, y = real[:n], sim[:n]
            m = np.isfinite(x) & np.isfinite(y)
            if m.any():
                pairs.append((key, x[m], y[m]))
        if pairs:
            usable.append((ft, pairs))
        else:
            skipped.append(str(ft.get("feature")))
    if not usable:
        return None, skipped
    plt = _plt()
    ncols = min(3, len(usable))
    nrows = math.ceil(len(usable) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.4 * ncols, 3.2 * nrows), squeeze=False)
    style = {"sim": ("o", "tab:red", "nominal sim"), "sim_after": ("^", "tab:blue", "after fit")}
    for ax, (ft, pairs) in zip(axes.flat, usable, strict=False):
        vals = np.concatenate([np.concatenate([x, y]) for _, x, y in pairs])
        lo, hi = float(vals.min()), float(vals.max())
        pad = 0.05 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.1
        lim = (lo - pad, hi + pad)
        ax.plot(lim, lim, color="k", lw=0.7, ls="--", label="y = x")
        for key, x, y in pairs:
            marker, colour, label = style[key]
            ax.scatter(
                x,
                y,
                marker=marker,
                s=22,
                color=colour,
                alpha=0.8,
                label=label,
                facecolors="none" if key == "sim" else colour,
            )
        ax.set_xlim(lim)
        ax.set_ylim(lim)
        unit = f" ({_mpl(ft['unit'])})" if ft.get("unit") else ""
        ax.set_xlabel(f"real{unit}", fontsize=8)
        ax.set_ylabel(f"simulated{unit}", fontsize=8)
        ax.set_title(_mpl(ft.get("feature", "")), fontsize=9)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(usable) :]:
        ax.set_visible(False)
    fig.tight_layout()
    return _png(fig), skipped


def plot_ranking(ranking: list[dict]) -> str | None:
    """Horizontal bars of the held-out gap's shrink (%) per effect, coloured by confidence, best
    (first) at the top, with a line at 50 %. Base64 PNG, or None for an empty ranking."""
    rows = [r for r in ranking if isinstance(r, dict)]
    if not rows:
        return None
    plt = _plt()
    from matplotlib.patches import Patch

    shrink = np.array([100.0 * _num(r.get("shrink")) for r in rows])
    width = np.where(np.isfinite(shrink), shrink, 0.0)
    colours = [CONFIDENCE_COLOURS.get(str(r.get("confidence")), "tab:gray") for r in rows]
    fig, ax = plt.subplots(figsize=(7.5, 1.3 + 0.38 * len(rows)))
    y = np.arange(len(rows))
    ax.barh(y, width, color=colours, height=0.6)
    ax.set_yticks(y, [_mpl(r.get("effect", "")) for r in rows], fontsize=8)
    ax.invert_yaxis()
    ax.axvline(50.0, color="k", lw=0.8, ls="--")
    lo = min(0.0, float(width.min())) - 5.0
    hi = max(100.0, float(width.max())) + 12.0
    ax.set_xlim(lo, hi)
    for yi, s, w in zip(y, shrink, width, strict=True):
        text = DASH if not math.isfinite(s) else f"{s:.0f} %"
        ax.text(max(w, 0.0) + 1.0, yi, text, va="center", fontsize=7)
    ax.set_xlabel("held-out gap shrink (%)")
    present = [c for c in CONFIDENCE_COLOURS if any(str(r.get("confidence")) == c for r in rows)]
    if present:
        ax.legend(
            [Patch(color=CONFIDENCE_COLOURS[c]) for c in present],
            [f"confidence {c}" for c in present],
            fontsize=7,
            loc="lower right",
        )
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    return _png(fig)


def _plot_safely(what: str, fn, *args):
    """Run a plot function; a failure becomes a warning and a note instead of losing the
    report. Returns (result or None, note HTML)."""
    try:
        return fn(*args), ""
    except Exception as exc:  # the tables are still worth writing
        warnings.warn(f"crp gap report: {what} plot failed: {exc!r}", RuntimeWarning, 2)
        return None, _note(f"The {what} plot failed: {exc!r}")


# ----- HTML ----------------------------------------------------------------------------------
CSS = """body{font-family:system-ui,sans-serif;max-width:1200px;margin:auto;padding:0 1em;
color:#222}h1{font-size:1.3em;color:#555;margin-bottom:0}h2{border-bottom:1px solid #ccc;
margin-top:1.8em}.verdict{font-size:2.2em;font-weight:bold;margin:.2em 0}
.status{display:inline-block;color:#fff;padding:.15em .6em;border-radius:.3em;font-size:1.2em}
.explanation{font-size:1.1em}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}td,th{border:1px solid #ccc;
padding:2px 8px;text-align:left;vertical-align:top}th{background:#f3f3f3}
tr.yes td{background:#eef7ee}
img{max-width:100%}figure{margin:.6em 0}.note{color:#666;font-style:italic}
.desc{color:#666;font-size:.85em}ul.meta{columns:2}"""


def _header(report: dict) -> str:
    verdict = report.get("verdict")
    status = report.get("status")
    colour = STATUS_COLOURS.get(str(status), "#57606a")
    where = report.get("where") or {}
    meta = [
        ("mode", report.get("mode")),
        ("vehicle", report.get("vehicle")),
        ("trials", report.get("n_trials")),
        ("folds", report.get("folds")),
        ("baseline systematic gap (noise units)", _f(where.get("gap"))),
        ("elapsed", _with_unit(_f(report.get("elapsed_s"), ".1f"), "s")),
    ]
    items = "".join(f"<li>{_e(k)}: {_e(DASH if v is None else v)}</li>" for k, v in meta)
    seeds = report.get("seeds")
    if isinstance(seeds, dict) and seeds:
        inner = "".join(
            f"<li>{_e(k)}: {_e(json.dumps(_jsonable(v), ensure_ascii=False))}</li>"
            for k, v in seeds.items()
        )
        items += f"<li>seeds:<ul>{inner}</ul></li>"
    elif seeds is not None:
        items += f"<li>seeds: {_e(json.dumps(_jsonable(seeds), ensure_ascii=False))}</li>"
    return (
        "<h1>crp gap: sim-to-real gap diagnosis</h1>"
        f'<p class="verdict">{_e(verdict) if verdict is not None else "no verdict"}</p>'
        f'<p><span class="status" style="background:{colour}">'
        f"{_e(status if status is not None else 'no status')}</span></p>"
        f'<p class="explanation">{_e(report.get("explanation") or "")}</p>'
        f'<ul class="meta">{items}</ul>'
    )


def _where_section(where: dict) -> str:
    out = ["<h2>Where the simulation disagrees</h2>"]
    sub = where.get("subsystem")
    out.append(
        f"<p>Subsystem: <strong>{_e(sub) if sub else 'none identified'}</strong>; "
        f"baseline systematic gap {_e(_f(where.get('gap')))} (noise units).</p>"
    )
    data, note = _plot_safely("heat map", plot_heatmap, where)
    out.append(_img(data, "z per signal and window") + note)
    if data is None and not note:
        out.append(_note("No signal × window cells to show."))
    cells = [c for c in (where.get("cells") or []) if isinstance(c, dict) and c.get("systematic")]
    cells.sort(key=lambda c: -abs(_num(c.get("z"))) if math.isfinite(_num(c.get("z"))) else 0.0)
    if cells:
        rows = [
            [
                _e(c.get("signal", "")),
                _e(c.get("window", "")),
                _mean_ci(c.get("mean"), c.get("ci95"), c.get("unit")),
                _e(_f(c.get("sign_p"), ".2g")),
                _e(f"{_f(c.get('positive'))}/{_f(c.get('n'))}"),
                _e(_f(c.get("z"), ".2f")),
            ]
            for c in cells
        ]
        out.append("<h3>Systematic cells</h3>")
        out.append(
            _table(
                ["signal", "window", "mean real − sim [95 % CI]", "sign-test p", "positive/n", "z"],
                rows,
            )
        )
    else:
        out.append(_note("No systematic cell."))
    return "".join(out)


def _residuals_section(report: dict, series: dict) -> str:
    out = [
        "<h2>Residuals against time</h2>",
        "<p>Median across trials of real − simulated, aligned at first contact; grey: ±1σ "
        "noise band; dotted: window edges at 0, 50, 150 and 500 ms.</p>",
    ]
    where = report.get("where") or {}
    names = []
    for tr in (series or {}).values():
        if isinstance(tr, dict):
            names += list((tr.get("signals") or {}).keys())
    signals = _ordered([s for s in where.get("signals") or [] if s in names], names)
    units = {}
    for c in where.get("cells") or []:
        if isinstance(c, dict) and c.get("unit") and c.get("signal") not in units:
            units[c.get("signal")] = c["unit"]
    ranking = report.get("ranking") or []
    label = report.get("verdict") or (ranking[0].get("effect") if ranking else None) or "fitted"
    data, note = _plot_safely("residual", plot_residuals, series or {}, signals, units, label)
    out.append(_img(data, "residuals against time") + note)
    if data is None and not note:
        out.append(_note("No time series to show."))
    return "".join(out)


def _features_section(where: dict) -> str:
    out = ["<h2>Event features</h2>"]
    features = [f for f in (where.get("features") or []) if isinstance(f, dict)]
    if not features:
        return out[0] + _note("No event features.")
    result, note = _plot_safely("feature", plot_features, features)
    data, skipped = result if result is not None else (None, [])
    out.append(_img(data, "real against simulated features") + note)
    if skipped:
        out.append(_note("Not plotted (no finite values): " + ", ".join(skipped)))
    rows = []
    for ft in features:
        dep = ft.get("dependence") or {}
        rows.append(
            [
                _e(ft.get("feature", "")),
                _e(ft.get("unit") or ""),
                _mean_ci(ft.get("residual_mean"), ft.get("ci95")),
                _e(_f(ft.get("sign_p"), ".2g")),
                _e(_yes(ft.get("systematic"))),
                *(_e(_r_p(dep.get(k))) for k in ("speed", "zeta", "psi")),
            ]
        )
    out.append(_table(FEATURE_COLUMNS, rows))
    return "".join(out)


FEATURE_COLUMNS = ["feature", "unit", "residual mean [95 % CI]", "sign-test p", "systematic",
                   "r (p) speed", "r (p) ζ", "r (p) ψ"]  # fmt: skip
RANKING_COLUMNS = ["#", "effect", "subsystem", "fitted parameters (value ± std)",
                   "held-out gap before → after", "shrink", "improved/n", "sign-test p",
                   "Wilcoxon p", "confidence"]  # fmt: skip


def _ranking_section(ranking: list[dict]) -> str:
    out = ["<h2>Candidate effects, ranked</h2>"]
    rows_in = [r for r in ranking if isinstance(r, dict)]
    if not rows_in:
        return out[0] + _note("No candidate effect was ranked.")
    data, note = _plot_safely("ranking", plot_ranking, rows_in)
    out.append(_img(data, "held-out gap shrink per effect") + note)
    rows = []
    for i, r in enumerate(rows_in, 1):
        desc = r.get("description")
        effect = _e(r.get("effect", "")) + (f'<div class="desc">{_e(desc)}</div>' if desc else "")
        rows.append(
            [
                str(i),
                effect,
                _e(r.get("subsystem") or DASH),
                _e(_params(r.get("params"))),
                _e(f"{_f(r.get('heldout_gap_before'))} → {_f(r.get('heldout_gap_after'))}"),
                _e(_pct(r.get("shrink"))),
                _e(f"{_f(r.get('improved_trials'))}/{_f(r.get('n'))}"),
                _e(_f(r.get("sign_p"), ".2g")),
                _e(_f(r.get("p"), ".2g")),
                _e(r.get("confidence") or DASH),
            ]
        )
    out.append(_table(RANKING_COLUMNS, rows))
    return "".join(out)


def _selection_section(selection: list[dict]) -> str:
    out = ["<h2>Forward selection</h2>"]
    steps = [s for s in selection if isinstance(s, dict)]
    if not steps:
        return out[0] + _note("No selection step.")
    rows, classes = [], []
    for i, s in enumerate(steps, 1):
        effects = s.get("effects") or []
        names = " + ".join(str(x) for x in effects) if isinstance(effects, list) else str(effects)
        rows.append(
            [
                str(i),
                _e(names or DASH),
                _e(_f(s.get("heldout_gap"))),
                _e(_pct(s.get("shrink"))),
                _e(_yes(s.get("accepted"))),
            ]
        )
        classes.append(bool(s.get("accepted")))
    header = ["step", "effects", "held-out gap", "shrink", "accepted"]
    return out[0] + _table(header, rows, ["yes" if ok else "" for ok in classes])


def _model_section(report: dict) -> str:
    """The calibrated model (OUT/model.toml) and its recovery campaign beside the nominal."""
    from sitl.gap.campaign import FIGURES

    out = ["<h2>Calibrated model</h2>"]
    effects = (report.get("model") or {}).get("effects") or []
    if not report.get("verdict"):
        effects = []
    path = (report.get("model") or {}).get("path")
    where = f" ({path}; load it with --model)" if path else ""
    if not effects:
        out.append(_note(f"No effect named: the calibrated model is the vehicle file{where}."))
    else:
        rows = [
            [_e(e["name"]), _e(k), _e(_f(p["value"])), _e(_f(p["std"])), _e(p["unit"] or DASH)]
            for e in effects
            for k, p in e["params"].items()
        ]
        out.append(_note(f"The vehicle file plus these effects, in order{where}."))
        out.append(_table(["effect", "parameter", "value", "± (jackknife)", "unit"], rows))
    c = report.get("campaign")
    if c:
        same = " (nothing named: the same model)" if c.get("same_model") else ""
        head = (
            f"Recovery campaign: {c['trials']} full-pipeline trials of Table 5–2 (seed "
            f"{c['seed']}, IMU noise on), the same draws on both models{same}."
        )
        rows = [
            [_e(label), _e(_f(c["nominal"].get(key))), _e(_f(c["calibrated"].get(key))),
             _e(unit or DASH)]
            for key, label, unit in FIGURES
            if key in c["nominal"] or key in c["calibrated"]
        ]  # fmt: skip
        out.append(_note(head))
        out.append(_table(["figure", "nominal", "calibrated", "unit"], rows))
    return "".join(out)


def _noise_section(report: dict) -> str:
    """The noise check: the logs' IMU noise against the vehicle file's."""
    n = report.get("noise")
    out = ["<h2>Sensor noise: the logs against the vehicle file</h2>"]
    if not n:
        return out[0] + _note("Not checked.")
    rows = [
        [_e(s), _e(_f(r.get("ratio"))), _e(f"{_f(r['ci95'][0])} – {_f(r['ci95'][1])}"),
         _e(_f(r.get("shape_z"))), _e(_f(n.get("used", {}).get(s)))]
        for s, r in n.get("sensors", {}).items()
    ]  # fmt: skip
    out.append(_note(n.get("explanation", "")))
    out.append(_table(["sensor", "σ ratio (logs / file)", "95 % interval", "shape z",
                       "used"], rows))  # fmt: skip
    return "".join(out)


def _trials_section(trials: list[dict]) -> str:
    out = ["<h2>Trials</h2>"]
    rows = [
        [
            _e(t.get("name", "")),
            _e(t.get("log") or DASH),
            _e(_f(t.get("speed"))),
            _e(_f(t.get("zeta_deg"))),
            _e(_f(t.get("psi_deg"))),
            _e(_f(t.get("t_contact"))),
        ]
        for t in trials
        if isinstance(t, dict)
    ]
    if not rows:
        return out[0] + _note("No trials listed.")
    return out[0] + _table(
        ["trial", "log", "speed (m/s)", "ζ (deg)", "ψ (deg)", "t_contact (s)"], rows
    )


def write_html(report: dict, series: dict, out_dir: Path) -> Path:
    """Write the self-contained ``out_dir/report.html`` and return its path.

    ``report`` is the diagnosis dict (see the module docstring for units); ``series`` maps a
    trial name to ``{"t": s since first contact, "signals": {name: {"real", "before", "after"
    (or None), "band" (1-σ half-width, unit of the signal)}}}``. Missing keys, None and NaN are
    shown as "–"; plots without finite data are left out with a note. A plot that raises is
    reported as a ``RuntimeWarning`` and a note, and the rest of the page is still written.
    """
    where = report.get("where") or {}
    body = "".join(
        [
            _header(report),
            _where_section(where),
            _residuals_section(report, series or {}),
            _features_section(where),
            _ranking_section(report.get("ranking") or []),
            _selection_section(report.get("selection") or []),
            _model_section(report),
            _noise_section(report),
            _trials_section(report.get("trials") or []),
        ]
    )
    title = f"crp gap: {report.get('verdict') or report.get('status') or 'report'}"
    page = (
        f'<!doctype html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{_e(title)}</title><style>{CSS}</style></head>\n<body>{body}</body></html>\n"
    )
    path = Path(out_dir) / "report.html"
    path.write_text(page, encoding="utf-8")
    return path


def write_all(report: dict, series: dict, out_dir: Path) -> dict[str, Path]:
    """Create ``out_dir`` if needed, write ``report.json`` then ``report.html`` into it and
    return ``{"json": path, "html": path}``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return {"json": write_json(report, out_dir), "html": write_html(report, series, out_dir)}
