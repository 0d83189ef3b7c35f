"""The pipeline nodes on their own: Identification (§5.2), Characterization (§5.3.1),
Re-orientation (§5.4), pairing, the bus and the parameters."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from crp_onboard import topics
from crp_onboard.bus import Bus
from crp_onboard.characterization import flip_angle_deg, inclination_deg
from crp_onboard.frames import G, from_euler, rotate, rotate_inv
from crp_onboard.identification import CollisionIdentification
from crp_onboard.messages import Phase, Sample
from crp_onboard.pairing import Pairer
from crp_onboard.params import (
    DEFAULT_FILE,
    IdentificationParams,
    PipelineParamError,
    load_params,
)
from crp_onboard.paramspec import ParamError
from crp_onboard.pipeline import Pipeline
from crp_onboard.reorientation import reference_acceleration

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
AT_REST = np.array([0.0, 0.0, -G])  # the accelerometer of a vehicle at rest, FRD


def _sample(k: int, accel=AT_REST, gyro=(0.0, 0.0, 0.0), q=LEVEL) -> Sample:
    return Sample(k * 5000, np.asarray(accel, float), np.asarray(gyro, float), np.asarray(q))


def _accel_for(a_ned, q=LEVEL) -> np.ndarray:
    """The accelerometer reading of a CM acceleration a (NED) at attitude q: q⁻¹ ⊙ (a − g)."""
    return rotate_inv(q, np.asarray(a_ned) - np.array([0.0, 0.0, G]))


def test_what_a_sample_derives_from_its_attitude_matches_scipys_rotation():
    """Sample.rotation, accel_ned (5.1) and thrust_axis, and (5.4)'s lever-arm correction, in the
    plain floats the nodes use, against scipy's rotations and numpy's cross products."""
    from scipy.spatial.transform import Rotation

    from crp_onboard.identification import cm_acceleration

    rng = np.random.default_rng(7)
    r_s = np.array([0.03, -0.02, 0.05])
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        accel, gyro, gyro_before = rng.normal(0.0, 5.0, size=(3, 3))
        s = Sample(5000, accel, gyro, q)
        rot = Rotation.from_quat([q[1], q[2], q[3], q[0]])  # scipy: scalar last
        np.testing.assert_allclose(np.array(s.rotation), rot.as_matrix(), atol=1e-12)
        gravity = np.array([0.0, 0.0, G])
        np.testing.assert_allclose(s.accel_ned, rot.apply(accel) + gravity, atol=1e-12)
        np.testing.assert_allclose(s.thrust_axis, rot.apply([0.0, 0.0, -1.0]), atol=1e-12)
        w, w_dot, r = rot.apply(gyro), rot.apply((gyro - gyro_before) / 0.005), rot.apply(-r_s)
        expected = s.accel_ned + np.cross(w_dot, r) + np.cross(w, np.cross(w, r))
        got = cm_acceleration(s, s.accel_ned, gyro_before, 0.005, r_s)
        np.testing.assert_allclose(got, expected, atol=1e-9)


def test_detection_latches_once_per_spike_and_clears_on_recovery():
    bus = Bus()
    node = CollisionIdentification(bus, IdentificationParams(detector="thesis"))
    flags, detections = [], []
    bus.subscribe(topics.DETECTION_FLAG, lambda m: flags.append(m.collision))
    bus.subscribe(topics.COLLISION_DETECTED, detections.append)
    spike = _accel_for((1.2 * G, 0.5 * G, 0.0))  # 1.3 g horizontal
    below = _accel_for((0.9 * G, 0.0, 0.0))  # 0.9 g: under the threshold (5.2)
    readings = [AT_REST, below, spike, spike, below, AT_REST]
    for k, a in enumerate(readings):
        bus.publish(topics.SAMPLE, _sample(k, a))
        bus.spin()
    assert flags == [False, False, True, True, True, True]  # latched until recovery
    assert len(detections) == 1 and detections[0].time_usec == 2 * 5000
    e_n = detections[0].wall_normal  # (5.3): along the horizontal acceleration
    assert e_n == pytest.approx(np.array([1.2, 0.5, 0.0]) / math.hypot(1.2, 0.5))
    node.clear()
    bus.publish(topics.SAMPLE, _sample(6, spike))  # a new spike after recovery: detected again
    bus.spin()
    assert len(detections) == 2
    node.clear()  # recovery while still in that spike: no new detection until it ends
    bus.publish(topics.SAMPLE, _sample(7, spike))
    bus.spin()
    assert len(detections) == 2


def test_lever_arm_correction_recovers_the_cm_acceleration():
    """An IMU at r_S on a body spinning up about its CM (CM at rest): (5.1) sees the lever-arm
    acceleration, (5.4) cancels it exactly (ω̇ constant, so differencing the gyro is exact)."""
    r_s = np.array([0.019, 0.0081, -0.048])
    q = from_euler(0.2, -0.3, 0.4)
    w0, w_dot = np.array([1.0, -2.0, 0.5]), np.array([30.0, 10.0, -5.0])
    bus = Bus()
    node = CollisionIdentification(bus, IdentificationParams(lever_arm=True, imu_position=r_s))
    for k in range(2):
        w = w0 + w_dot * k * 0.005
        # specific force at r_S, body axes: ω̇ × r + ω × (ω × r) − q⁻¹ ⊙ g
        f = np.cross(w_dot, r_s) + np.cross(w, np.cross(w, r_s)) + _accel_for((0, 0, 0), q)
        s = _sample(k, f, w, q)
        a_hat = node.inertial_acceleration(s)
        corrected = node.lever_arm_corrected(s, a_hat)
        node.on_sample(s)
    assert np.linalg.norm(a_hat) > 0.5  # (5.1) alone reads the lever arm as acceleration
    assert corrected == pytest.approx(np.zeros(3), abs=1e-9)


def test_inclination_and_flip_angle_follow_the_thesis_definitions():
    e_n = np.array([-1.0, 0.0, 0.0])  # the thesis wall: plane X = 1.5 m, normal −X
    # ψ = 0: ζ = −θ (§3.1.3); pitching nose-down (θ < 0) tilts the thrust toward +X, the wall
    assert inclination_deg(from_euler(0.0, math.radians(-12.0), 0.0), e_n) == pytest.approx(12.0)
    assert inclination_deg(from_euler(0.0, math.radians(20.0), 0.0), e_n) == pytest.approx(-20.0)
    # rolling does not tilt toward the wall at ψ = 0
    assert inclination_deg(from_euler(math.radians(15.0), 0.0, 0.0), e_n) == pytest.approx(0.0)
    # flipping: pitch rate q > 0 (nose up) moves the top backward (−X), away from the wall
    assert flip_angle_deg(LEVEL, (0.0, 2.0, 0.0), e_n) == pytest.approx(0.0, abs=1e-9)
    assert flip_angle_deg(LEVEL, (0.0, -2.0, 0.0), e_n) == pytest.approx(180.0)  # toward (5.6)
    assert flip_angle_deg(LEVEL, (2.0, 0.0, 0.0), e_n) == pytest.approx(90.0)  # sideways
    assert flip_angle_deg(LEVEL, (0.0, 0.0, 0.0), e_n) == 90.0  # no flip: undefined → 90°


def test_reference_acceleration_is_5_9():
    e_n = np.array([-1.0, 0.0, 0.0])
    assert reference_acceleration(0.4, e_n) == pytest.approx(0.75 * G * 0.4 * e_n)
    assert np.all(reference_acceleration(-0.6, e_n) == 0.0)


def _collision_stream(pipeline, direction: float):
    """Hover, then a wall hit on −X: a 6 g spike with a flip toward (+1) or away (−1)."""
    outs = []
    for k in range(40):
        accel, gyro = AT_REST, (0.0, 0.0, 0.0)
        if 20 <= k < 24:
            accel = _accel_for((-6.0 * G, 0.0, 0.0))  # the wall (at +X) pushes back along −X
        if k >= 20:
            gyro = (0.0, -3.0 * direction, 0.0)
        pitch = math.radians(-10.0 * direction)  # leaning into (toward) or away from the wall
        outs.append(pipeline.step(_sample(k, accel, gyro, from_euler(0.0, pitch, 0.0))))
    return outs


def test_pipeline_detects_characterizes_and_engages_in_order():
    params = load_params()
    outs = _collision_stream(Pipeline(params), direction=+1.0)
    detected = [o for o in outs if o.detected is not None]
    # t_D is the spike's first sample; the robust detector hands ê_N over with the next one
    assert len(detected) == 1 and detected[0].detected.time_usec == 20 * 5000
    assert detected[0].status.time_usec == 21 * 5000 and outs[20].status.collision
    # the estimate points away from the wall: e_N = −X
    assert detected[0].detected.wall_normal == pytest.approx([-1.0, 0.0, 0.0])
    char = [o for o in outs if o.characterized is not None]
    assert len(char) == 1
    ind = char[0].characterized.indicators
    t_d = 20 * 5000
    # at 200 Hz the 8 ms and 12 ms indicators fall on the 10 ms and 15 ms samples
    assert ind.times_usec == (t_d, t_d + 10_000, t_d + 10_000, t_d + 15_000)
    assert ind.inclination_deg == pytest.approx(10.0, abs=1e-6)
    assert ind.flip_angle_deg > 90.0  # toward the wall
    assert char[0].characterized.cri > 0.0
    phases = [p.phase for o in outs for p in o.phases]
    assert phases[:3] == [Phase.IDENTIFIED, Phase.CHARACTERIZED, Phase.REORIENT_THRUST]
    # offboard is requested at detection, and the first recovery setpoint comes with the CRI
    assert [m.mode for m in detected[0].modes] == ["offboard"]
    assert char[0].setpoint is not None and char[0].setpoint.recovery
    away = _collision_stream(Pipeline(params), direction=-1.0)
    assert next(o.characterized.cri for o in away if o.characterized) < 0.0


def test_pipeline_is_deterministic():
    a = _collision_stream(Pipeline(load_params()), +1.0)
    b = _collision_stream(Pipeline(load_params()), +1.0)
    for x, y in zip(a, b, strict=True):
        assert x.status.phase == y.status.phase and (
            (x.setpoint is None and y.setpoint is None) or np.all(x.setpoint.q == y.setpoint.q)
        )


def test_benign_setpoints_stream_before_any_collision():
    pipeline = Pipeline(load_params())
    sps = [pipeline.step(_sample(k)).setpoint for k in range(12)]
    sent = [k for k, s in enumerate(sps) if s is not None]
    assert sent == [0, 4, 8]  # from the first sample on, every 4th (50 Hz)
    assert all(not sps[k].recovery for k in sent)


def test_pairer_pairs_by_time_and_prefers_quaternions():
    p = Pairer()
    assert p.imu(5000, AT_REST, (0, 0, 0)) == []  # no attitude yet
    assert p.attitude_euler(5, 0.0, 0.0, 0.5) and not p.quaternion_seen  # pairs the pending one
    assert p.imu(10_000, AT_REST, (0, 0, 0)) == []  # waits for the 10 ms attitude
    q = from_euler(0.0, 0.0, 1.0)
    out = p.attitude_quaternion(10, q)
    assert len(out) == 1 and out[0].time_usec == 10_000 and np.allclose(out[0].q, q)
    assert p.attitude_euler(15, 0.0, 0.0, 0.0) == []  # ATTITUDE ignored once quaternions flow
    # an attitude stream that lags: the older IMU sample goes when the next arrives
    p.imu(15_000, AT_REST, (0, 0, 0))
    out = p.imu(20_000, AT_REST, (0, 0, 0))
    assert [s.time_usec for s in out] == [15_000]
    assert p.attitude_quaternion(20, (float("nan"), 0, 0, 0)) == []  # never a NaN attitude


def test_pipeline_parameters_are_validated(tmp_path):
    bad = tmp_path / "bad.toml"
    text = DEFAULT_FILE.read_text().replace("threshold_g = 1.0", "threshold_g = -2.0")
    bad.write_text(text)
    expected = "'identification.threshold_g' got -2.0, expected a number in [0.1, 20] g"
    with pytest.raises(PipelineParamError, match=re.escape(expected)):
        load_params(bad)
    bad.write_text(text.replace("threshold_g = -2.0", "treshold_g = 1.0"))
    with pytest.raises(
        PipelineParamError, match=re.escape("unknown key 'identification.treshold_g'")
    ):
        load_params(bad)
    with pytest.raises(PipelineParamError, match="no such pipeline parameter file"):
        load_params(tmp_path / "missing.toml")
    # one validator for every TOML file of crp: all problems at once, as the simulator's files
    bad.write_text(text.replace("threshold_g = -2.0", "threshold_g = -2.0\nbogus = 1")
                   .replace("law = \"release\"", "law = \"fancy\""))  # fmt: skip
    with pytest.raises(ParamError) as err:
        load_params(bad)
    lines = str(err.value).splitlines()
    assert len(lines) == 3 and isinstance(err.value, PipelineParamError)
    assert any("'reorientation.law' got 'fancy'" in line for line in lines)
    assert any("unknown key 'identification.bogus'" in line for line in lines)


def test_rotate_round_trip():
    q = from_euler(0.3, -0.2, 1.1)
    v = np.array([1.0, -2.0, 3.0])
    assert rotate_inv(q, rotate(q, v)) == pytest.approx(v)
