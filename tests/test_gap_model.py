"""The calibrated model (issue 27): ``crp gap``'s OUT/model.toml written from a diagnosis,
read back through the one validator, refused in one line when it is not a model, and flown by
``crp simulate`` and ``crp montecarlo`` (``--model``) as the vehicle the logs showed."""

from __future__ import annotations

import json
import math

import pytest

from bridge.cli import main
from sitl.gap.model import load_model, vehicle_changes, write_model
from sitl.paramfile import ParamError
from sitl.simulator import Wall
from sitl.vehicle import load_vehicle


def report(effects: list[dict], used=(1.0, 1.0)) -> dict:
    """The parts of a ``diagnose`` report that the model is written from."""
    return {
        "manifest": "/flights/manifest.toml",
        "verdict": effects[0]["name"] if effects else None,
        "status": "named" if effects else "no effect needed",
        "seed": 3,
        "replicas": 6,
        "where": {"gap": 1.7},
        "noise": {"used": {"accel": used[0], "gyro": used[1]}},
        "model": {"effects": effects},
    }


STIFF = {"name": "contact-stiffness", "shrink": 0.9, "p": 0.004,
         "params": {"k_scale": {"value": 2.0, "std": 0.06, "unit": "×"},
                    "n_scale": {"value": 1.0, "std": 0.01, "unit": "×"}}}  # fmt: skip
DRAG = {"name": "rotor-drag", "shrink": 0.6, "p": 0.01,
        "params": {"coefficient": {"value": 0.05, "std": 0.002, "unit": "s/m"}}}  # fmt: skip


def test_a_model_round_trips_with_its_values_uncertainties_and_noise(tmp_path):
    path = write_model(report([STIFF, DRAG], used=(1.4, 0.8)), tmp_path / "model.toml", "navi")
    m = load_model(path)
    assert m.vehicle == "navi" and m.diagnosis["seed"] == 3
    assert m.effects == (("contact-stiffness", {"k_scale": 2.0, "n_scale": 1.0}),
                         ("rotor-drag", {"coefficient": 0.05}))  # fmt: skip
    assert m.uncertainty["contact-stiffness"]["k_scale"] == pytest.approx(0.06)
    navi = load_vehicle("navi")
    change = m.change([Wall.thesis(1.5)])
    assert change.vehicle.k_contact == pytest.approx(2.0 * navi.k_contact)
    assert change.vehicle.imu.gyro_noise_std == pytest.approx(0.8 * navi.imu.gyro_noise_std)
    assert change.vehicle.imu.accel_covariance == pytest.approx(1.96 * navi.imu.accel_covariance)
    assert [type(e).__name__ for e in change.effects] == ["RotorDrag"]
    changed = vehicle_changes(navi, change.vehicle)
    assert set(changed) == {"k_contact", "imu.accel_covariance", "imu.gyro_noise_std"}
    text = path.read_text()
    assert "[vehicle_changes]" in text and "k_contact = { nominal = " in text
    assert '"imu.gyro_noise_std" = { nominal = ' in text


def test_a_diagnosis_that_names_nothing_writes_the_vehicle_file(tmp_path):
    m = load_model(write_model(report([]), tmp_path / "model.toml", "navi"))
    assert m.effects == () and m.noise == (1.0, 1.0)
    assert m.diagnosis["status"] == "no effect needed"
    navi = load_vehicle("navi")
    assert vehicle_changes(navi, m.change([Wall.thesis()]).vehicle) == {}


@pytest.mark.parametrize(
    "edit, message",
    [
        (("rotor-drag", "rotor-dragg"), "'rotor-dragg' is not a library family"),
        (("value = 0.05\n", "value = 0.9\n"), "'effect[1].params.coefficient.value' got 0.9"),
        (('status = "named"', 'status = "sure"'), "'diagnosis.status' got 'sure'"),
        (("format = 1", "format = 2"), "'format' got 2"),
        (("k_contact = { nominal = ", "n_contact = { nominal = "), "vehicle_changes.n_contact"),
        (('vehicle = "navi"', 'vehicle = "navvi"'), "unknown vehicle 'navvi'"),
    ],
)
def test_a_bad_model_is_refused_in_one_line(tmp_path, edit, message):
    path = write_model(report([STIFF, DRAG]), tmp_path / "model.toml", "navi")
    path.write_text(path.read_text().replace(*edit, 1))
    with pytest.raises(ParamError, match="^" + str(path)) as exc:
        load_model(path)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_the_commands_refuse_a_bad_model_before_any_work(tmp_path, capsys):
    bad = tmp_path / "model.toml"
    bad.write_text('format = 1\nvehicle = "navi"\n[diagnosis]\nstatus = "named"\n'
                   '[[effect]]\nname = "rotor-drag"\n')  # fmt: skip
    for argv in (["simulate", "--preset", "fig3-4", "--no-plot", "--out", str(tmp_path)],
                 ["montecarlo", "--campaign", "phase", "--trials", "2", "--out",
                  str(tmp_path / "mc"), "--no-plots", "--quiet"],
                 ["sitl", "--duration", "0.1", "--quiet"],
                 ["demo", "--out", str(tmp_path / "demo")]):  # fmt: skip
        assert main([*argv, "--model", str(bad)]) == 2
        err = capsys.readouterr().err.strip()
        assert "effect[0].params" in err and "\n" not in err, err
    assert not (tmp_path / "mc").exists() and not (tmp_path / "demo").exists()
    good = write_model(report([STIFF]), tmp_path / "stiff.toml", "navi")
    assert main(["simulate", "--preset", "fig3-4", "--model", str(good), "--vehicle", "spiri",
                 "--no-plot"]) == 2  # fmt: skip
    assert "not the model's vehicle" in capsys.readouterr().err


def test_simulate_and_montecarlo_fly_the_calibrated_vehicle(tmp_path, capsys):
    stiff = write_model(report([STIFF]), tmp_path / "stiff.toml", "navi")
    peak = {}
    for name, extra in (("nominal", []), ("stiff", ["--model", str(stiff)])):
        argv = ["simulate", "--preset", "fig3-4", "--no-plot", "--json", "--out", str(tmp_path)]
        assert main([*argv, *extra]) == 0
        out = capsys.readouterr().out
        peak[name] = json.loads(out[out.index("{") :])["first_contact_duration"]
    # a bumper twice as stiff (k of (2.10) × 2) ends its first contact sooner
    assert peak["stiff"] < 0.95 * peak["nominal"]

    from sitl.studies.montecarlo import draw_trials, run_phase_trial

    base = draw_trials(1, 4, "phase")[0]
    rows = [run_phase_trial(t) for t in (base, draw_trials(1, 4, "phase", model=str(stiff))[0])]
    assert all(r["collided"] for r in rows)
    assert rows[1]["omega_xy_peak"] != pytest.approx(rows[0]["omega_xy_peak"], rel=1e-6)
    assert math.isfinite(rows[1]["omega_xy_peak"])
