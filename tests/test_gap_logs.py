"""crp gap from flight logs: the effects, the log reading, the re-simulation, and the issue's
withheld-effect tests (every library effect named from logs alone; no effect; an effect outside
the library), the CLI and a user's candidate from a module.

The withheld-effect data sets are the same 8 trials (seed 1: speeds 1.2–2.6 m/s, ζ −6…18°,
ψ ±30°, Navi's sensor noise) with one effect switched on each; they share one re-simulation
cache, so each candidate grid point is simulated once for all of them.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from sitl.effects import Effect, Snapshot
from sitl.gap import candidates as cand_mod
from sitl.gap.candidates import LIBRARY, load_plugins
from sitl.gap.diagnose import diagnose
from sitl.gap.events import first_contact
from sitl.gap.fit import leave_one_out, wilcoxon_greater
from sitl.gap.flightlog import read_log
from sitl.gap.manifest import load_manifest
from sitl.gap.resim import Cache, resimulate, setup_for
from sitl.gap.synthetic import WITHHELD, generate
from sitl.paramfile import ParamError
from sitl.rotations import quat_from_euler
from sitl.sensors.imu import ImuSample
from sitl.simulator import Wall
from sitl.unmodelled.aerodynamics import AIR_DENSITY, AirframeDrag, RotorDrag
from sitl.unmodelled.propulsion import ActuatorLatency, ContactThrustLoss, WallEffect
from sitl.unmodelled.sensing import AttitudeEstimateError, ImuLatency, ImuMisalignment
from sitl.vehicle import load_vehicle

ROOT = Path(__file__).resolve().parent.parent


def snap(**kw) -> Snapshot:
    base = dict(
        t=0.0,
        position=np.zeros(3),
        velocity=np.zeros(3),
        quaternion=np.array([1.0, 0.0, 0.0, 0.0]),
        body_rates=np.zeros(3),
        rotor_speeds=np.full(4, 500.0),
        in_contact=np.zeros((4, 1), bool),
        first_contact_time=math.nan,
    )
    return Snapshot(**{**base, **kw})


# ----- the effects' physics ------------------------------------------------------------------
def test_drag_effects_oppose_the_airspeed_with_their_laws():
    navi = load_vehicle("navi")
    v = np.array([2.0, 0.0, 0.0])
    f, _ = AirframeDrag(0.1).wrench(snap(velocity=v))
    assert f == pytest.approx([-0.5 * AIR_DENSITY * 0.1 * 4.0, 0.0, 0.0])  # −½ρC_DA|v|v
    f, m = RotorDrag(0.05, navi.rotor_pos, navi.k_t).wrench(snap(velocity=v))
    thrust = 4 * navi.k_t * 500.0**2
    assert f == pytest.approx([-0.05 * thrust * 2.0, 0.0, 0.0])  # −c·T·v⊥
    assert abs(m[1]) > 0  # the hubs sit above the CM: the drag pitches the vehicle
    f_up, _ = RotorDrag(0.05, navi.rotor_pos, navi.k_t).wrench(snap(velocity=[0.0, 0.0, -1.0]))
    assert f_up == pytest.approx(np.zeros(3))  # no in-plane airspeed, no rotor drag


def test_thrust_effects_near_and_on_the_wall():
    navi = load_vehicle("navi")
    wall = Wall.thesis(1.5)
    eff = WallEffect(0.2, navi.rotor_pos, navi.bumper_radius, [wall])
    far = eff.thrust_gain(snap(position=np.array([-5.0, 0.0, -2.0])))
    assert far == pytest.approx(np.ones(4), abs=2e-3)  # fades as 1/d²
    near = eff.thrust_gain(snap(position=np.array([1.5 - 0.13, 0.0, -2.0])))
    assert near[[0, 3]] == pytest.approx([1.2, 1.2])  # front rotors at ≤ R: 1 + c
    assert np.all(near[[1, 2]] < near[[0, 3]])
    touching = np.zeros((4, 1), bool)
    touching[0, 0] = True
    gain = ContactThrustLoss(0.4).thrust_gain(snap(in_contact=touching))
    assert gain == pytest.approx([0.6, 1.0, 1.0, 1.0])
    assert ContactThrustLoss(0.4).thrust_gain(snap()) is None


def test_latencies_delay_by_whole_samples():
    eff = ActuatorLatency(0.010)  # 2 samples at 200 Hz
    s = snap(rotor_speeds=np.full(4, 400.0))
    out = [eff.motor_command(s, np.full(4, float(k))) for k in range(5)]
    assert [o[0] for o in out] == [400.0, 400.0, 0.0, 1.0, 2.0]
    imu = ImuLatency(0.015)
    reads = [imu.imu(s, ImuSample(k * 0.005, np.full(3, k), np.zeros(3)), None) for k in range(6)]
    assert [r.accel[0] for r in reads] == [0, 0, 0, 0, 1, 2]
    assert [r.t for r in reads] == pytest.approx([k * 0.005 for k in range(6)])  # stamped now


def test_sensing_effects_rotate_and_offset():
    sample = ImuSample(0.0, np.array([0.0, 0.0, -9.81]), np.array([0.1, 0.2, 0.3]))
    out = ImuMisalignment(math.radians(3.0), 0.0).imu(snap(), sample, None)
    assert np.linalg.norm(out.accel) == pytest.approx(9.81)  # a rotation keeps the norm
    assert math.degrees(math.atan2(out.accel[1], -out.accel[2])) == pytest.approx(-3.0)
    est = AttitudeEstimateError(0.0, math.radians(4.0))
    q = quat_from_euler(0.1, -0.2, 0.5)
    q_est, _ = est.estimate(snap(), q, np.zeros(3))
    from sitl.rotations import euler_from_quat

    r, p, y = euler_from_quat(q_est)
    assert (r, p) == pytest.approx((0.1, -0.2), abs=1e-9)
    assert y == pytest.approx(0.5 + math.radians(4.0), abs=1e-9)


# ----- logs, events, re-simulation ------------------------------------------------------------
@pytest.fixture(scope="module")
def clean_logs(tmp_path_factory) -> Path:
    """Three noise-free trials, no effect."""
    return generate(tmp_path_factory.mktemp("clean"), None, n=3, seed=5, noise=False)


def test_resimulation_reproduces_a_noise_free_flight(clean_logs):
    m = load_manifest(clean_logs)
    for entry in m.trials:
        log = read_log(entry.log)
        t_c, dur = first_contact(log, after=0.02)
        assert 0.1 < t_c < 0.6 and 0.02 < dur < 0.2
        sim = resimulate(setup_for(entry.name, log, t_c, m, entry))
        t = log.imu_t[log.imu_t < t_c + 0.7]
        diff = np.abs(log.signals(t) - sim.signals(t))
        # the same model, set-up and onboard code from the logged state: float32 round-off only
        assert np.nanmax(diff[:, 0:6]) < 1e-2 and np.nanmax(diff[:, 6:]) < 1e-4
        assert first_contact(sim, after=0.02)[0] == pytest.approx(t_c, abs=1e-6)


def test_a_one_sample_noise_spike_is_not_a_contact(clean_logs):
    m = load_manifest(clean_logs)
    log = read_log(m.trials[0].log)
    t_c, _ = first_contact(log, after=0.02)
    k = int(np.searchsorted(log.imu_t, 0.05))
    log.accel[k] += [30.0, 0.0, 0.0]  # 3 g for one sample, long before the wall
    assert first_contact(log, after=0.02)[0] == pytest.approx(t_c)


def test_manifest_problems_are_all_reported(tmp_path):
    (tmp_path / "manifest.toml").write_text(
        'vehicle = "navi"\n[wall]\nnormal = [-1.0, 0.0, 0.5]\npoint = [1.5, 0, 0]\n'
        '[setup]\nmode = "sideways"\n[[trial]]\nlog = "missing.tlog"\nspeed = 3\n'
    )
    with pytest.raises(ParamError) as exc:
        load_manifest(tmp_path)
    text = str(exc.value)
    assert "setup.mode" in text and "'attitude', 'position'" in text
    assert "trial[0].speed" in text  # unknown key, named with where it is
    with pytest.raises(ParamError, match="no manifest"):
        load_manifest(tmp_path / "elsewhere")


def test_leave_one_out_never_fits_on_the_held_out_trial():
    # trial 3 alone prefers grid point 2; the others prefer 1
    gaps = np.array([[5.0, 5.0, 5.0, 5.0], [0.0, 0.0, 0.0, 4.0], [3.0, 3.0, 3.0, 0.0]])
    f = leave_one_out("x", [{"a": 0.0}, {"a": 1.0}, {"a": 2.0}], gaps, nominal=0)
    assert list(f.fold_choice) == [1, 1, 1, 1]
    assert list(f.after) == [0.0, 0.0, 0.0, 4.0]
    assert wilcoxon_greater([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]) < 0.05
    assert wilcoxon_greater([1.0, -2.0, 3.0, -4.0, 5.0, -6.0]) > 0.3


# ----- the withheld-effect tests ------------------------------------------------------
@pytest.fixture(scope="module")
def shared_cache() -> Cache:
    return Cache()


@pytest.fixture(scope="module")
def logs_root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("withheld")


@pytest.mark.slow
@pytest.mark.parametrize("effect", list(WITHHELD))
def test_withheld_effect_is_named(effect, shared_cache, logs_root):
    """Full size: every family withheld at its first strength, the whole library tried."""
    values = WITHHELD[effect][0]
    folder = generate(logs_root / effect, (effect, values), n=8, seed=1)
    # forward selection (tried by the CLI test) adds nothing to what is asserted here
    rep, _ = diagnose(folder, cache=shared_cache, progress=False, forward=False)
    top = rep["ranking"][0]
    assert top["effect"] == effect, [(r["effect"], round(r["shrink"], 2)) for r in rep["ranking"]]
    assert top["shrink"] >= 0.5
    assert rep["verdict"] in (effect, None)  # never a confident wrong name
    assert rep["where"]["subsystem"] == LIBRARY[effect].subsystem or rep["verdict"] is None


def test_thrust_loss_family_finds_depth_and_recovery(logs_root):
    """The smaller faithful version: the issue's first miss, a thrust loss with its own
    recovery (off every grid point), found with its time constant by the continuous fit (the
    whole library's ranking is the slow test's)."""
    values = {"fraction": 0.6, "recovery": 120.0}
    folder = generate(logs_root / "thrust-loss-small", ("contact-thrust-loss", values), n=5, seed=1)
    rep, _ = diagnose(
        folder,
        effects=["contact-thrust-loss"],
        replicas=4,
        progress=False,
        forward=False,
    )
    top = rep["ranking"][0]
    assert top["effect"] == "contact-thrust-loss" and top["shrink"] >= 0.5
    assert rep["verdict"] == "contact-thrust-loss"
    p = top["params"]
    assert p["fraction"]["value"] == pytest.approx(0.6, abs=0.1)
    assert p["recovery"]["value"] == pytest.approx(120.0, abs=60.0)
    assert p["recovery"]["value"] not in LIBRARY["contact-thrust-loss"].parameters[2].grid
    assert top["refined"] and top["fit"]["evaluations"] > 0
    assert all(v["at_bound"] is None for v in p.values()) and rep["warnings"] == []


@pytest.mark.slow
def test_no_effect_needs_no_effect_whole_library(shared_cache, logs_root):
    folder = generate(logs_root / "none", None, n=8, seed=1)
    rep, _ = diagnose(folder, cache=shared_cache, progress=False, forward=False)
    assert rep["status"] == "no effect needed" and rep["verdict"] is None


def test_no_effect_needs_no_effect(logs_root):
    # the status is decided on the nominal gap, before any candidate: one candidate suffices
    folder = generate(logs_root / "none-small", None, n=5, seed=1)
    rep, _ = diagnose(folder, effects=["airframe-drag"], replicas=4, progress=False)
    assert rep["status"] == "no effect needed" and rep["verdict"] is None
    from sitl.gap.fit import within_noise

    ev = rep["evidence"]
    assert within_noise(rep["where"]["gap"], ev["combined_z"]) and not ev["subset"]
    # the logs and the noise replicas fly on the autopilot's noisy estimate: noise changes the
    # trajectories, so the null case is a measurement (it could fail), not 0.00 σ by construction
    # (the set's gap is the median trial's above E₀, clipped at 0: noise alone puts about half
    # the trials below E₀, each trial's own gap is what shows the measurement)
    gaps = [t["heldout_gap_nominal"] for t in rep["trials"]]
    assert np.ptp(gaps) > 0.0 and np.ptp(ev["trial_z"]) > 0.0


class FrameRinging(Effect):
    """Not in the library: the frame rings after the impact, a 40 Hz damped oscillation of
    the accelerometer's x axis (structural, not rigid-body motion)."""

    def imu(self, snap, sample, rng):
        if math.isnan(snap.first_contact_time):
            return sample
        age = snap.t - snap.first_contact_time
        ring = 6.0 * math.exp(-age / 0.08) * math.sin(2 * math.pi * 40.0 * age)
        return ImuSample(sample.t, sample.accel + np.array([ring, 0.0, 0.0]), sample.gyro)


@pytest.mark.slow
def test_an_effect_outside_the_library_is_not_named(shared_cache, logs_root):
    folder = generate(logs_root / "ringing", None, n=8, seed=1, effects=[FrameRinging])
    rep, _ = diagnose(folder, cache=shared_cache, progress=False, forward=False)
    assert rep["verdict"] is None
    assert rep["status"] in ("unexplained", "low confidence", "no effect needed")


# ----- the command line and a user's candidate ------------------------------------------------
def test_crp_gap_writes_the_report(logs_root, tmp_path, capsys):
    from bridge.cli import main

    folder = logs_root / "rotor-drag-small"
    generate(folder, ("rotor-drag", WITHHELD["rotor-drag"][0]), n=6, seed=1)
    assert main(["gap", "effects"]) == 0
    listing = capsys.readouterr().out
    assert all(name in listing for name in LIBRARY)
    assert "coefficient (s/m) in [0, 0.2]" in listing  # rotor drag: unit and physical bounds
    assert "cm_z (mm) in [-80, 80]" in listing  # the mass-properties family
    out = tmp_path / "out"
    assert (
        main(
            [
                "gap",
                str(folder),
                "--out",
                str(out),
                "--effects",
                "rotor-drag",
                "--quiet",
                "--replicas",
                "4",
                "--campaign",
                "2",
            ]
        )
        == 0
    )
    rep = json.loads((out / "report.json").read_text())
    from sitl.gap.model import load_model

    model = load_model(out / "model.toml")  # the calibrated model, as --model reads it
    assert [n for n, _ in model.effects] == ["rotor-drag"]
    fitted = rep["ranking"][0]["params"]["coefficient"]["value"]
    assert model.effects[0][1]["coefficient"] == pytest.approx(fitted) and fitted > 0.0
    campaign = rep["campaign"]  # both models flown on the same two draws
    assert campaign["trials"] == 2 and not campaign["same_model"]
    assert {"success_rate", "median_recovery_time_s"} <= set(campaign["calibrated"])
    assert {"where", "ranking", "verdict", "status", "selection"} <= set(rep)
    first = rep["ranking"][0]
    assert {"effect", "params", "heldout_gap_before", "heldout_gap_after", "shrink"} <= set(first)
    assert rep["verdict"] == "rotor-drag"
    assert first["params"]["coefficient"]["value"] == pytest.approx(0.05, abs=0.015)
    sims = sorted(p.name for p in (out / "sim").iterdir())
    assert "t01-nominal.tlog" in sims and "t01-rotor-drag.tlog" in sims
    assert read_log(out / "sim" / "t01-rotor-drag.tlog").imu_t.size > 100
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "rotor-drag" in html
    assert main(["gap", str(tmp_path / "nothing-here")]) == 2
    assert "no manifest" in capsys.readouterr().err


@pytest.fixture
def library_snapshot():
    saved = dict(cand_mod.LIBRARY)
    yield
    cand_mod.LIBRARY.clear()
    cand_mod.LIBRARY.update(saved)


def test_user_candidate_from_a_module(library_snapshot, tmp_path):
    """docs/gap-effects.md's worked example, as written there."""
    added = load_plugins([str(ROOT / "examples" / "gap_wind.py")])
    assert added == ["steady-wind"]
    from gap_wind import SteadyWind  # the module load_plugins imported

    folder = generate(
        tmp_path / "wind", None, n=8, seed=1, effects=[lambda: SteadyWind((-3.0, 0.0, 0.0))]
    )
    rep, _ = diagnose(folder, effects=["steady-wind"], replicas=4, progress=False, forward=False)
    top = rep["ranking"][0]
    assert top["effect"] == "steady-wind" and top["shrink"] >= 0.5
    assert top["params"]["speed"]["value"] == pytest.approx(3.0, abs=1.0)
    with pytest.raises(ValueError, match="registered no candidate"):
        load_plugins([str(ROOT / "sitl" / "gap" / "__init__.py")])
