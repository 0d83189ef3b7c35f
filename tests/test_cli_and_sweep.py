"""The crp command line, the sweep runner and the response classification."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from bridge.cli import main
from sitl.classify import classify, first_peak
from sitl.studies.sweep import SweepSpec, run_sweep


def test_simulate_prints_summary_and_writes_plot(tmp_path, capsys):
    assert (
        main(["simulate", "--preset", "fig3-6", "--duration", "0.4", "--out", str(tmp_path)]) == 0
    )
    out = capsys.readouterr().out
    assert "category" in out and "AB" in out
    png = tmp_path / "fig3-6.png"
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulate_json_and_animation(tmp_path, capsys):
    args = ["simulate", "--zeta", "20", "--speed", "1.5", "--psi", "0", "--duration", "0.2"]
    assert main([*args, "--json", "--animate", "--no-plot", "--out", str(tmp_path)]) == 0
    doc = json.loads(capsys.readouterr().out.split("wrote")[0])
    assert doc["collided"] is True and doc["speed"] == 1.5
    gif = next(tmp_path.glob("*.gif"))
    assert gif.read_bytes()[:6] == b"GIF89a"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["simulate", "--speed", "1"], "give --preset, or at least --zeta and --speed"),
        (["simulate", "--zeta", "95", "--speed", "1"], "zeta 95.0° must be within"),
        (["simulate", "--preset", "nope"], "unknown scenario 'nope'"),
        (["simulate", "--preset", "fig3-4", "--vehicle", "navy"], "unknown vehicle 'navy'"),
        (["sweep", "--zeta-min", "10", "--zeta-max", "0"], "--zeta-min <= --zeta-max"),
        (["sweep", "--zeta-step", "0"], "--zeta-step: must be a number in [0.01, 180] deg"),
    ],
)
def test_bad_input_is_a_clear_error(argv, message, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:  # refused as the arguments are parsed
        code = exc.code
    assert code == 2
    assert message in capsys.readouterr().err


def test_console_script_is_installed():
    out = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "--help"], capture_output=True, text=True, check=True
    ).stdout
    assert "simulate" in out and "sweep" in out


def test_parallel_sweep_equals_serial_sweep():
    spec = SweepSpec(
        psis=(0.0, 45.0),
        speeds=(1.0, 2.0),
        zetas=(-20.0, 10.0),
        frictions=(None, 0.0),
        duration=0.4,
    )
    serial = run_sweep(spec, jobs=1, progress=False)
    parallel = run_sweep(spec, jobs=2, progress=False)
    assert len(serial) == 16
    for a, b in zip(serial, parallel, strict=True):
        assert a.keys() == b.keys()
        for k in a:
            if isinstance(a[k], float) and math.isnan(a[k]):
                assert math.isnan(b[k])
            else:
                assert a[k] == b[k], k


def test_sweep_command_writes_table_and_plots(tmp_path):
    argv = [
        "sweep",
        "--psi",
        "0",
        "--speeds",
        "1.5",
        "--zeta-min",
        "-10",
        "--zeta-max",
        "10",
        "--zeta-step",
        "10",
        "--friction",
        "on",
        "--duration",
        "0.3",
        "--out",
        str(tmp_path),
        "--json",
        "--quiet",
        "--jobs",
        "1",
    ]
    assert main(argv) == 0
    rows = list(csv.DictReader((tmp_path / "sweep.csv").open()))
    assert [float(r["zeta_deg"]) for r in rows] == [-10.0, 0.0, 10.0]
    assert all(r["category"] in {"AB", "AS", "L", "TS", "TB"} for r in rows)
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert len(doc["trials"]) == 3 and doc["spec"]["psis"] == [0.0]
    for name in ("fig3-1_deflection", "fig3-2_omega_peak", "fig3-3_categories"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    ("series_deg", "category"),
    [
        ([0, 10, 25, 10], "L"),
        ([0, 20, 45, 55, 20], "TS"),
        ([0, 40, 90, 120], "TB"),
        ([0, -20, -45, -35], "AS"),
        ([0, -35, -80, -20], "AB"),
        ([0, 35, -70], "TS"),  # the first excursion decides the direction
    ],
)
def test_classification_thresholds(series_deg, category):
    assert classify(np.radians(series_deg)) == category


def test_first_peak_is_the_first_held_maximum():
    t = np.arange(0, 0.3, 0.005)
    x = np.exp(-(((t - 0.05) / 0.01) ** 2)) + 2.0 * np.exp(-(((t - 0.2) / 0.01) ** 2))
    i, v = first_peak(t, x, hold=0.05)
    assert t[i] == pytest.approx(0.05) and v == pytest.approx(1.0)


def test_demo_plot_names_phases_modes_and_parts_contact_from_detection(tmp_path):
    """The demo's figure as a flight engineer reads it: phases by name, the autopilot's modes
    as named bands, the wall distance, and the contact (shaded) apart from the detection."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    from sitl.studies import demo
    from sitl.studies.flight import fly

    flight = fly("fig3-5", 0.6, companion="inprocess", seed=0, warmup=1.0)
    plain = fly("fig3-5", 0.6, companion=None, seed=0)
    captured = {}
    original = plt.close
    plt.close = lambda fig: captured.setdefault("fig", fig)
    try:
        demo.plot(flight, plain, tmp_path / "demo.png")
    finally:
        plt.close = original
    fig = captured["fig"]
    axes = fig.axes
    labels = [a.get_ylabel() for a in axes]
    assert "CM to wall (m)" in labels and "horizontal accel. (g)" in labels
    phase_ax = next(a for a in axes if a.get_ylabel() == "CRP phase")
    assert {t.get_text() for t in phase_ax.get_yticklabels()} >= {"idle", "stage 2", "recovered"}
    names = {t.get_text() for t in axes[0].texts}
    assert "OFFBOARD" in names  # the take-over is a named band
    detection = [t.get_text() for a in axes for t in a.texts if t.get_text().startswith("t_D")]
    assert detection and "ms" in detection[0]
    assert (tmp_path / "demo.png").stat().st_size > 10_000
