"""Collision detection (§5.2): the robust detector against vibration and real logs, the thesis
setting as printed, and the vibration model's spectrum (docs/detection.md)."""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest

from crp_onboard import topics
from crp_onboard.bus import Bus
from crp_onboard.frames import G, rotate_inv
from crp_onboard.identification import CollisionIdentification, inertial_acceleration
from crp_onboard.messages import Sample
from crp_onboard.params import PipelineParamError, load_params, params_from_dict
from crp_onboard.pipeline import Pipeline
from sitl.paramfile import ParamError
from sitl.sensors.vibration import Vibration, VibrationParams, alias_frequency, load_vibration

RATE = 200.0
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def ident(detector: str):
    return replace(load_params().identification, detector=detector)


class Counter:
    """A CollisionIdentification node that counts every rising flag (cleared after each).
    Samples before ``observe_before`` (µs) are only observed, as while detection is gated off."""

    def __init__(self, detector: str, observe_before: int = -(2**62)):
        self.bus = Bus()
        self.node = CollisionIdentification(self.bus, ident(detector))
        self.hits: list = []
        self.bus.subscribe(topics.COLLISION_DETECTED, self.hits.append)
        self.observe_before = observe_before
        self.times: list[int] = []

    def feed(self, s: Sample) -> None:
        if s.time_usec < self.observe_before:
            self.node.observe(s)
            return
        self.bus.publish(topics.SAMPLE, s)
        self.bus.spin()
        if self.hits:  # t_D (the robust detector hands ê_N over one sample later)
            self.times.append(self.hits[0].time_usec)
            self.hits.clear()
            self.node.clear()


def hover_samples(seconds: float, seed: int, vibration_scale: float, q=LEVEL):
    """Q_acc noise (+ motor vibration) on a vehicle standing level: specific force −g."""
    from sitl.vehicle import load_vehicle

    v = load_vehicle("navi")
    rng = np.random.default_rng(seed)
    n = round(seconds * RATE)
    t = np.arange(n) / RATE
    accel = rng.standard_normal((n, 3)) @ np.linalg.cholesky(v.imu.accel_covariance).T
    accel[:, 2] -= G
    if vibration_scale:
        vib = Vibration(replace(load_vibration("navi"), scale=vibration_scale), v.rotor_spin,
                        v.hover_speed, seed=seed)  # fmt: skip
        accel += vib.sample_steady(t, [v.hover_speed] * 4)
    return [Sample(round(t[k] * 1e6), accel[k], np.zeros(3), q) for k in range(n)]


# ----- the robust detector ---------------------------------------------------------------------
def test_robust_ignores_a_standing_vehicle_with_heavy_motor_vibration_the_thesis_does_not():
    # Motors at hover speed on the ground at 4x our vibration model: horizontal body-frame
    # spikes up to ~20 m/s² with the attitude level, as the real PX4 hop log's 16.8 m/s².
    samples = hover_samples(60.0, seed=11, vibration_scale=4.0)
    peak = max(math.hypot(s.accel[0], s.accel[1]) for s in samples)
    assert peak > 1.5 * G
    # the first second only observed (the landed gate holds detection off at power-on)
    robust, thesis = Counter("robust", round(1e6)), Counter("thesis", round(1e6))
    for s in samples:
        robust.feed(s)
        thesis.feed(s)
    assert robust.times == []
    assert len(thesis.times) > 100  # (5.2) as printed fires on this over and over


def test_robust_ignores_a_tilted_approach_and_fires_on_the_first_sample_of_a_1g_change():
    # A steady 40° tilt toward +X: g tan ζ = 0.84 g of horizontal acceleration, then a contact
    # adding 1.2 g along −X. The thesis test looks at â itself; the robust one at its change.
    zeta = math.radians(40.0)
    q = np.array([math.cos(zeta / 2), 0.0, -math.sin(zeta / 2), 0.0])  # pitch −ζ: thrust to +X
    f_body = np.array([0.0, 0.0, -G / math.cos(zeta)])  # thrust per mass, holding altitude
    n, k_contact = 400, 300
    robust = Counter("robust")
    for k in range(n):
        a = f_body.copy()
        if k >= k_contact:  # 1.2 g along NED −X, in body axes
            a = a + rotate_inv(q, [-1.2 * G, 0.0, 0.0])
        s = Sample(round(k / RATE * 1e6), a, np.zeros(3), q)
        if k == 0:
            horizontal = np.hypot(*inertial_acceleration(s)[:2])
            assert horizontal == pytest.approx(G * math.tan(zeta), rel=1e-9)
        robust.feed(s)
    assert robust.times == [round(k_contact / RATE * 1e6)]


def test_robust_wall_normal_is_the_contacts_not_the_tilts():
    """A steep approach (0.84 g toward the wall +X, 0.3 g sideways from a roll), then a contact
    of 1.3 g along −X. At detection â is −0.46 g, +0.30 g: (5.3) of it would be 33° off the
    wall; the robust detector's ê_N is (5.3) of the change and points out of the wall (−X)."""
    zeta = math.radians(40.0)
    q = np.array([math.cos(zeta / 2), 0.0, -math.sin(zeta / 2), 0.0])  # pitch −ζ: thrust to +X
    a_before = np.array([G * math.tan(zeta), 0.3 * G, 0.0])  # NED, the approach's acceleration
    contact = np.array([-1.3 * G, 0.0, 0.0])
    bus = Bus()
    CollisionIdentification(bus, ident("robust"))
    hits: list = []
    bus.subscribe(topics.COLLISION_DETECTED, hits.append)
    gravity = np.array([0.0, 0.0, G])
    for k in range(100):
        a = a_before + (contact if k >= 80 else 0.0)
        bus.publish(topics.SAMPLE, Sample(k * 5000, rotate_inv(q, a - gravity), np.zeros(3), q))
        bus.spin()
    assert len(hits) == 1 and hits[0].time_usec == 80 * 5000
    a_hat = hits[0].accel
    assert math.degrees(math.atan2(a_hat[1], -a_hat[0])) == pytest.approx(33.1, abs=0.5)
    assert hits[0].wall_normal == pytest.approx([-1.0, 0.0, 0.0], abs=1e-6)


@pytest.mark.parametrize(
    ("change", "tilt_deg", "fires"),
    [
        ((-1.2 * G, 0.0, 0.0), 0.0, True),  # horizontal: a wall
        ((-1.2 * G, 0.0, -1.0 * G), 0.0, False),  # as vertical as horizontal: the ground
        ((-1.2 * G, 0.0, 0.0), 70.0, False),  # tilted past 60°: a flip under way
        ((-0.8 * G, 0.0, 0.0), 0.0, False),  # under the 0.9 g floor
    ],
)
def test_robust_rules(change, tilt_deg, fires):
    th = math.radians(tilt_deg)
    q = np.array([math.cos(th / 2), math.sin(th / 2), 0.0, 0.0])  # roll by the tilt
    r = np.array([[1, 0, 0], [0, math.cos(th), -math.sin(th)], [0, math.sin(th), math.cos(th)]])
    f_level = r.T @ np.array([0.0, 0.0, -G])  # at rest: specific force −g (NED) in body axes
    c = Counter("robust")
    for k in range(300):
        a = f_level + (r.T @ np.array(change) if k == 250 else 0.0)
        c.feed(Sample(round(k / RATE * 1e6), a, np.zeros(3), q))
    assert bool(c.times) is fires


def test_robust_learns_a_noise_level_above_its_prior():
    # Vibration 4x on top of Q_acc: its running σ grows from the prior to what it measures.
    from crp_onboard.identification import RobustDetector

    samples = hover_samples(10.0, seed=3, vibration_scale=4.0)
    det = RobustDetector(ident("robust"))
    for s in samples:
        det.spike(s.time_usec, inertial_acceleration(s), s.q)
    measured = np.std(np.array([s.accel for s in samples[-400:]]), axis=0)
    assert det.noise_std() == pytest.approx(measured, rel=0.2)
    assert np.all(det.noise_std() > 1.5 * np.sqrt(np.diag(ident("robust").noise_prior)))


@pytest.mark.parametrize(
    ("gap_ms", "vertical_g", "fires"),
    [
        (40, -3.0, False),  # 40 ms after a 3 g upward push (a touchdown): its bounce, no wall
        (40, +3.0, True),  # a downward change is no ground reaction: no hold
        (40, -0.5, True),  # under the floor: no ground impact
        (600, -3.0, True),  # after the 0.5 s hold: a wall again
        (None, 0.0, True),  # no impact before it
    ],
)
def test_robust_ground_impact_holds_detection_off(gap_ms, vertical_g, fires):
    """A change pushed up beyond the floor and more vertical than the ratio (a touchdown, a drop)
    holds detection off for impact_hold (0.5 s): real ArduCopter crashes and hard landings show
    their horizontal spikes 20-80 ms after such a sample (docs/detection.md)."""
    f_level = np.array([0.0, 0.0, -G])
    c = Counter("robust")
    k_impact = 300
    k_hit = None if gap_ms is None else k_impact + round(gap_ms / 5)
    for k in range(500):
        a = f_level.copy()
        if k == k_impact and gap_ms is not None:
            a[2] += vertical_g * G
        if (k_hit is None and k == 450) or k == k_hit:
            a[0] -= 2.0 * G  # a 2 g horizontal push
        c.feed(Sample(round(k / RATE * 1e6), a, np.zeros(3), LEVEL))
    assert bool(c.times) is fires


PX4_FAST = [
    "px4_fmuv6c_quadx_stabilized_lowhover_takeoff_land.ulg",
    "px4_fmuv6xrt_x500v2_mission_manual_blindland_hard_touchdown_highvibe.ulg",
    "px4_cubeorange_quadx_auto_takeoff_hold_land_highvibe.ulg",
]


@pytest.mark.parametrize("name", PX4_FAST)
def test_robust_is_silent_in_the_air_and_at_touchdowns_of_the_real_200hz_logs(name, reallogs):
    """The real ≥ 188 Hz PX4 flights (no wall in any), their attitude carried with the gyro to
    each IMU stamp, gated only as the log says (armed, in the air), and each touchdown evaluated
    whatever the landed state says (the fmuv6xrt log's 7.5 g touchdown comes while PX4 still
    says LANDING): not one detection. The thesis's (5.2) fires 32 times on the fmuv6xrt log."""
    pytest.importorskip("pyulog", reason="PX4 ULog needs pyulog (pip install 'crp[logs]')")
    from bridge.log_detection import judge_log

    j = judge_log(reallogs / name)
    assert j.design_rate and j.imu_hz > 180
    assert j.air_samples > 800 and j.touchdown_samples > 1000 and len(j.touchdowns) == 1
    assert j.air_detections == [] and j.touchdown_detections == []
    if "fmuv6xrt" in name:  # the hard touchdown is inside the window judged
        assert j.touchdowns[0] - 6.0 < 90.97 < j.touchdowns[0]
        assert len(judge_log(reallogs / name, detector="thesis").air_detections) > 10


# ----- Table 5-2 -------------------------------------------------------------------------------
def test_robust_detects_a_table_5_2_sample_within_the_delay():
    """16 of the campaign's draws (seed 1), contact at a random instant of a sample (5 cm +
    U(0, Ẋ_C × 5 ms) out), perfect sensing and Q_acc noise, 3 s of the steady approach first."""
    from sitl.scenario import CollisionScenario
    from sitl.sensors.imu import Imu
    from sitl.studies.montecarlo import draw_trials
    from sitl.trial import run_trial
    from sitl.vehicle import load_vehicle

    v = load_vehicle("navi")
    rng = np.random.default_rng([1, 52])
    chol = np.linalg.cholesky(v.imu.accel_covariance)
    delays = {"perfect": [], "noise": []}
    for t in draw_trials(16, 1, "phase"):
        gap = 0.05 + t.speed / RATE * rng.uniform()
        sc = CollisionScenario.from_euler(t.roll_deg, t.pitch_deg, t.yaw_deg, t.speed,
                                          duration=0.25, gap=gap)  # fmt: skip
        r = run_trial(v, sc, record_dt=1 / RATE, imu=Imu(v.imu, seed=None, noise=False))
        t_c = r.summary["first_contact_time"]
        n = len(r.imu["t"])
        pre = 600
        times = np.concatenate([(np.arange(-pre, 0)) / RATE, r.imu["t"]])
        accel = np.vstack([np.repeat(r.imu["accel"][:1], pre, 0), r.imu["accel"]])
        q = np.vstack([np.repeat(r.quaternion[:1], pre, 0), r.quaternion[:n]])
        for sensing in delays:
            a = accel
            if sensing == "noise":
                a = (
                    accel
                    + np.random.default_rng(t.noise_seed).standard_normal(accel.shape) @ chol.T
                )
            c = Counter("robust", round(-1e6))  # the first 2 s observed, as while gated
            for k in range(len(times)):
                c.feed(Sample(round(times[k] * 1e6), a[k], np.zeros(3), q[k]))
                if c.times:
                    break
            assert c.times, f"trial {t.index} ({sensing}) not detected"
            delays[sensing].append(c.times[0] * 1e-6 - t_c)
    for sensing, d in delays.items():
        d = np.array(d)
        assert np.all(d >= 0.0), f"{sensing}: a detection before contact"
        assert np.median(d) <= 5e-3, f"{sensing}: median {np.median(d) * 1e3:.2f} ms"
        assert np.max(d) <= 15e-3


# ----- the thesis setting ----------------------------------------------------------------------
def test_thesis_setting_is_5_2_as_printed_on_noise():
    """The node's flag rises exactly at the rising edges of ‖[â_X, â_Y]‖ > 1 g, computed here
    independently in numpy; with Q_acc white noise that is ~1.5e-4 per sample (one per 33 s)."""
    samples = hover_samples(300.0, seed=5, vibration_scale=0.0,
                            q=np.array([math.cos(0.3), 0.0, 0.0, math.sin(0.3)]))  # fmt: skip
    c = Counter("thesis")
    for s in samples:
        c.feed(s)
    yaw = 0.6
    rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    h = np.hypot(*(np.array([s.accel[:2] for s in samples]) @ rot.T).T)
    above = h > G
    edges = np.flatnonzero(above & ~np.concatenate([[False], above[:-1]]))
    assert c.times == [samples[k].time_usec for k in edges]
    # the rate: P(‖[a_X, a_Y]‖ > g) for Q_acc's horizontal block, from 4 million draws
    rng = np.random.default_rng(0)
    chol = np.linalg.cholesky(load_params().identification.noise_prior[:2, :2])
    p = np.mean(np.hypot(*(rng.standard_normal((4_000_000, 2)) @ chol.T).T) > G)
    assert p == pytest.approx(1.5e-4, rel=0.1)  # the README's one per 33 s at 200 Hz
    expected = p * len(samples)
    assert abs(len(edges) - expected) < 3 * math.sqrt(expected) + 1


def test_thesis_setting_fires_on_a_steady_tilt_the_robust_one_does_not():
    zeta = math.radians(46.0)  # g tan ζ = 1.04 g: above (5.2)'s threshold without any contact
    q = np.array([math.cos(zeta / 2), 0.0, -math.sin(zeta / 2), 0.0])
    a = np.array([0.0, 0.0, -G / math.cos(zeta)])
    counters = {d: Counter(d) for d in ("thesis", "robust")}
    for k in range(100):
        for c in counters.values():
            c.feed(Sample(round(k / RATE * 1e6), a, np.zeros(3), q))
    assert counters["thesis"].times == [0]  # the first sample, and once: latched per spike
    assert counters["robust"].times == []


def test_pipeline_default_is_robust_and_the_setting_is_validated():
    assert load_params().identification.detector == "robust"
    assert Pipeline().identification.detector.__class__.__name__ == "RobustDetector"
    from crp_onboard.params import DEFAULT_FILE

    data = __import__("tomllib").loads(DEFAULT_FILE.read_text())
    data["identification"]["detector"] = "thesis"
    p = params_from_dict(data)
    assert Pipeline(p).identification.detector.__class__.__name__ == "ThesisDetector"
    data["identification"]["detector"] = "fancy"
    with pytest.raises(
        PipelineParamError,
        match=re.escape(
            "'identification.detector' got 'fancy', expected one of 'thesis', 'robust'"
        ),
    ):
        params_from_dict(data)
    data["identification"]["detector"] = "robust"
    data["identification"]["noise_prior"] = [[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    with pytest.raises(PipelineParamError, match=r"noise_prior .* must be a covariance"):
        params_from_dict(data)


# ----- the vibration model ---------------------------------------------------------------------
def test_vibration_spectrum_sits_at_the_aliased_rotor_frequencies(navi):
    # By hand: Navi hovers at Ω = sqrt(m g / (4 k_t)) = sqrt(1.10 × 9.80665 / (4 × 7.93345e-6))
    # = 583.0 rad/s, f = Ω / 2π = 92.79 Hz (below the 100 Hz Nyquist limit: it stays), and
    # its two-blade pass 185.58 Hz folds to 200 − 185.58 = 14.42 Hz.
    omega = math.sqrt(1.10 * 9.80665 / (4 * 7.93345e-6))
    assert navi.hover_speed == pytest.approx(omega, rel=1e-6)
    f_rotor, f_alias = omega / (2 * math.pi), 200.0 - 2 * omega / (2 * math.pi)
    assert alias_frequency(2 * f_rotor, RATE) == pytest.approx(f_alias)
    assert f_rotor == pytest.approx(92.79, abs=0.01) and f_alias == pytest.approx(14.42, abs=0.01)
    n = 200 * 50
    t = np.arange(n) / RATE
    freqs = np.fft.rfftfreq(n, 1 / RATE)

    def peak(params: VibrationParams, axis: int) -> float:
        vib = Vibration(params, navi.rotor_spin, navi.hover_speed, seed=4)
        a = vib.sample_steady(t, [navi.hover_speed] * 4)[:, axis]
        return float(freqs[np.argmax(np.abs(np.fft.rfft(a * np.hanning(n))))])

    clean = VibrationParams(speed_spread=0.0, broadband_std=0.0)
    unbalance = replace(clean, blade_pass_amplitude=0.0, unbalance_vertical=0.0)
    blade_pass = replace(clean, unbalance_amplitude=0.0, unbalance_vertical=0.0)
    assert peak(unbalance, 0) == pytest.approx(f_rotor, abs=0.05)
    assert peak(unbalance, 1) == pytest.approx(f_rotor, abs=0.05)
    assert peak(blade_pass, 2) == pytest.approx(f_alias, abs=0.05)
    # one rotor's unbalance is a force of constant size turning in the rotor plane (the other
    # three stopped): |a_xy| = A_u at every instant, a_z = 0
    vib = Vibration(unbalance, navi.rotor_spin, navi.hover_speed, seed=4)
    phases = np.column_stack([t * omega, np.zeros((n, 3))])
    one = vib.accel(phases, [navi.hover_speed, 0.0, 0.0, 0.0])
    assert np.allclose(np.hypot(one[:, 0], one[:, 1]), unbalance.unbalance_amplitude)
    assert np.allclose(one[:, 2], 0.0)


def test_vibration_amplitudes_scale_with_rotor_speed_squared_and_are_seeded(navi):
    p = replace(load_vibration("navi"), broadband_std=0.0)
    vib = Vibration(p, navi.rotor_spin, navi.hover_speed, seed=9)
    t = np.arange(2000) / RATE
    a1 = vib.sample_steady(t, [navi.hover_speed] * 4)
    rms1 = np.sqrt(np.mean(a1**2))
    tones = vib.tones([0.5 * navi.hover_speed] * 4)
    ref = vib.tones([navi.hover_speed] * 4)
    assert [a for _, a in tones] == pytest.approx([0.25 * a for _, a in ref])
    again = Vibration(p, navi.rotor_spin, navi.hover_speed, seed=9).sample_steady(
        t, [navi.hover_speed] * 4
    )
    assert np.array_equal(a1, again) and rms1 > 0.5


def test_vibration_file_is_validated(tmp_path):
    bad = tmp_path / "v.toml"
    text = (load_vibration.__globals__["resolve"]("navi", "vibration")).read_text()
    bad.write_text(text.replace("scale = 1.0", "scale = -1.0"))
    with pytest.raises(ParamError, match=r"'scale' got -1\.0"):
        load_vibration(str(bad))
