"""``sitl.gap.report``: strict JSON and a self-contained HTML page from a diagnosis dict."""

from __future__ import annotations

import json
import math
import re
import warnings

import numpy as np
import pytest

from sitl.gap.report import write_all

EVIL = "evil<b>effect"
SIGNALS = ["accel x", "accel z", "velocity x"]
UNITS = {"accel x": "m/s²", "accel z": "m/s²", "velocity x": "m/s"}
WINDOWS = ["approach", "first contact", "0-50 ms", "50-150 ms", "150-500 ms", "recovery"]


def _strict(text: str):
    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def _report(verdict="rotor-shutoff", ranked=True) -> dict:
    trials = [
        {
            "name": f"t0{i}",
            "log": f"t0{i}.tlog",
            "speed": 1.5 + 0.4 * i,
            "zeta_deg": 10.0 + i,
            "psi_deg": 5.0 * i,
            "t_contact": 0.3,
        }
        for i in range(1, 4)
    ]
    trials[2]["psi_deg"] = math.nan
    cells = []
    for si, s in enumerate(SIGNALS):
        for wi, w in enumerate(WINDOWS):
            z = np.float64(0.5 * (si - wi))
            cells.append(
                {
                    "signal": s,
                    "window": w,
                    "unit": UNITS[s],
                    "mean": 0.1 * float(z),
                    "ci95": [0.1 * float(z) - 0.05, 0.1 * float(z) + 0.05],
                    "sign_p": 0.25,
                    "positive": 2,
                    "n": 3,
                    "z": z,
                    "systematic": abs(z) > 2,
                }
            )
    cells[0]["z"] = math.nan
    cells[-1]["mean"] = math.inf
    features = [
        {
            "feature": "first-contact duration",
            "unit": "ms",
            "real": [10.0, 12.0, 11.0],
            "sim": [6.0, 7.0, math.nan],
            "sim_after": np.array([9.5, 12.2, 11.1]),
            "residual_mean": 5.0,
            "ci95": [2.0, 8.0],
            "sign_p": 0.01,
            "systematic": True,
            "dependence": {
                "speed": {"r": 0.8, "p": 0.02},
                "zeta": {"r": math.nan, "p": math.nan},
                "psi": {"r": -0.1, "p": 0.9},
            },
        },
        {
            "feature": "rebound speed",
            "unit": "m/s",
            "real": [math.nan] * 3,
            "sim": [math.nan] * 3,
            "sim_after": None,
            "residual_mean": math.nan,
            "ci95": [math.nan, math.nan],
            "sign_p": math.nan,
            "systematic": False,
            "dependence": {},
        },
    ]
    ranking = [
        {
            "effect": "rotor-shutoff",
            "subsystem": "propulsion",
            "description": "motors cut",
            "params": {"tau": {"value": 0.1, "std": 0.02, "unit": "s"}},
            "heldout_gap_before": 3.2,
            "heldout_gap_after": 0.4,
            "shrink": 0.875,
            "improved_trials": 3,
            "n": 3,
            "sign_p": 0.125,
            "confidence": "high",
        },
        {
            "effect": EVIL,
            "subsystem": "contact mechanics",
            "description": "<i>desc</i>",
            "params": {"k": {"value": np.float32(2.0), "std": math.nan, "unit": "×"}},
            "heldout_gap_before": 3.2,
            "heldout_gap_after": 2.9,
            "shrink": 0.09375,
            "improved_trials": np.int64(2),
            "n": 3,
            "sign_p": 0.5,
            "confidence": "none",
        },
    ]
    return {
        "mode": "logs",
        "vehicle": "navi",
        "n_trials": 3,
        "folds": "leave-one-out",
        "seeds": {"resim": 7, "noise": [1, 2]},
        "elapsed_s": 42.0,
        "trials": trials,
        "where": {
            "gap": 3.2,
            "subsystem": "propulsion" if verdict else None,
            "windows": WINDOWS,
            "signals": SIGNALS,
            "cells": cells,
            "features": features,
        },
        "ranking": ranking if ranked else [],
        "selection": [
            {"effects": ["rotor-shutoff"], "heldout_gap": 0.4, "shrink": 0.875, "accepted": True},
            {
                "effects": ["rotor-shutoff", EVIL],
                "heldout_gap": 0.41,
                "shrink": 0.872,
                "accepted": False,
            },
        ]
        if ranked
        else [],
        "verdict": verdict,
        "status": "named" if verdict else "unexplained",
        "explanation": "Cutting the rotors at contact halves the held-out gap.",
    }


def _series(with_after=True) -> dict:
    t = np.arange(-0.3, 0.8, 0.005)
    out = {}
    for i in range(1, 4):
        sigs = {}
        for k, s in enumerate(SIGNALS):
            real = np.sin(5 * t + k) + 0.05 * i
            before = real - 0.5 * (t > 0)
            after = real - 0.05 * (t > 0) if with_after else None
            band = np.full_like(t, 0.1)
            real[10] = np.nan
            sigs[s] = {"real": real.tolist(), "before": before, "after": after, "band": band}
        out[f"t0{i}"] = {"t": t.tolist(), "signals": sigs}
    return out


def _images(page: str) -> int:
    return len(re.findall(r'src="data:image/png;base64,[A-Za-z0-9+/=]+"', page))


def _self_contained(page: str) -> None:
    low = page.lower()
    assert 'src="http' not in low
    assert "<script" not in low
    assert "<link" not in low
    assert "url(" not in low


def test_full_report(tmp_path):
    report = _report()
    out = tmp_path / "out" / "gap"  # created by write_all
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no plot may fail silently, no all-NaN warning leaks
        paths = write_all(report, _series(), out)
    assert set(paths) == {"json", "html"}
    assert paths["json"] == out / "report.json" and paths["html"] == out / "report.html"

    data = _strict(paths["json"].read_text(encoding="utf-8"))
    assert data["verdict"] == "rotor-shutoff"
    assert [r["effect"] for r in data["ranking"]] == ["rotor-shutoff", EVIL]
    assert [r["shrink"] for r in data["ranking"]] == [0.875, 0.09375]
    assert data["ranking"][1]["improved_trials"] == 2
    assert data["ranking"][1]["params"]["k"] == {"value": 2.0, "std": None, "unit": "×"}
    assert data["trials"][2]["psi_deg"] is None
    cells = data["where"]["cells"]
    assert cells[0]["z"] is None and cells[-1]["mean"] is None
    assert isinstance(cells[1]["z"], float)
    assert data["where"]["features"][0]["sim"][2] is None
    assert data["where"]["features"][0]["sim_after"] == [9.5, 12.2, 11.1]
    assert data["where"]["features"][1]["real"] == [None, None, None]

    page = paths["html"].read_text(encoding="utf-8")
    _self_contained(page)
    assert _images(page) >= 4  # heat map, residuals, features, ranking
    assert "plot failed" not in page
    assert "rotor-shutoff" in page and "propulsion" in page
    assert EVIL not in page and "evil&lt;b&gt;effect" in page
    assert "<i>desc</i>" not in page and "&lt;i&gt;desc&lt;/i&gt;" in page
    assert "87.5 %" in page and "9.4 %" in page  # shrink shown in percent
    assert "nan" not in re.sub(r"base64,[^\"]+", "", page).lower()  # NaN shown as "–"
    assert "t03.tlog" in page and "leave-one-out" in page
    assert "0.1 ± 0.02 s" in page
    assert "Not plotted (no finite values): rebound speed" in page
    assert len(page) < 3_000_000


def test_no_verdict_no_ranking_no_after(tmp_path):
    report = _report(verdict=None, ranked=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        paths = write_all(report, _series(with_after=False), tmp_path)
    data = _strict(paths["json"].read_text(encoding="utf-8"))
    assert data["verdict"] is None and data["ranking"] == []
    page = paths["html"].read_text(encoding="utf-8")
    _self_contained(page)
    assert "no verdict" in page and "unexplained" in page
    assert "No candidate effect was ranked." in page
    assert _images(page) == 3  # heat map, residuals, features; no ranking chart


def test_minimal_report(tmp_path):
    """Nothing but a status: both files are still written."""
    paths = write_all({"status": "no effect needed", "where": None}, {}, tmp_path)
    assert _strict(paths["json"].read_text()) == {"status": "no effect needed", "where": None}
    page = paths["html"].read_text(encoding="utf-8")
    _self_contained(page)
    assert "no effect needed" in page and _images(page) == 0


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, np.float32("nan")])
def test_non_finite_become_null(tmp_path, value):
    paths = write_all({"x": [1.0, value], "y": {"z": np.array([value, 2.0])}}, {}, tmp_path)
    assert _strict(paths["json"].read_text()) == {"x": [1.0, None], "y": {"z": [None, 2.0]}}
