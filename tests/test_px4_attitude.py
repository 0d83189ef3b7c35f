"""The offboard attitude controller and allocation of sitl/control (PX4's form)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.control.allocation import SequentialDesaturation
from sitl.control.gains import load_controllers
from sitl.control.px4_attitude import Px4AttitudeControl, attitude_rate_setpoint
from sitl.rotations import quat_from_euler, quat_rotate
from sitl.simulator import Simulator
from sitl.vehicle import load_vehicle


@pytest.fixture(scope="module")
def navi():
    return load_vehicle("navi")


def _tilt(q) -> float:
    return math.acos(max(-1.0, min(1.0, quat_rotate(q, (0.0, 0.0, 1.0))[2])))


def test_error_keeps_its_size_near_upside_down():
    """At 170° from the setpoint the rate setpoint still points the short way at full size
    (the ½ vee(R_dᵀR − RᵀR_d) error would be sin 170° = 0.17 of its 90° size)."""
    gains = load_controllers().px4_attitude
    q = quat_from_euler(math.radians(170.0), 0.0, 0.0)
    sp = attitude_rate_setpoint(q, np.array([1.0, 0.0, 0.0, 0.0]), gains)
    assert sp[0] < 0.0  # back toward upright, through the nearer 170°, not 190°
    assert abs(sp[0]) == pytest.approx(gains.max_rate[0])  # saturated: the error is large
    assert abs(sp[1]) < 1e-9 and abs(sp[2]) < 1e-9


def test_roll_pitch_before_yaw():
    """A tilt and a yaw error together: the rate setpoint's roll share exceeds its yaw share by
    more than the gains' ratio (the yaw angle is weighted down, as PX4's reduced attitude)."""
    gains = load_controllers().px4_attitude
    q = quat_from_euler(math.radians(20.0), 0.0, math.radians(20.0))
    sp = attitude_rate_setpoint(q, np.array([1.0, 0.0, 0.0, 0.0]), gains)
    assert abs(sp[0]) > 2.0 * abs(sp[2]) > 0.0


@pytest.mark.parametrize("roll_deg, pitch_deg", [(170.0, 0.0), (0.0, -170.0), (165.0, 20.0)])
def test_recovers_from_170_degrees_of_tilt(navi, roll_deg, pitch_deg):
    """Free flight, no walls: from 170° (and a compound 155°) of tilt to upright within 1.5 s
    at hover thrust, through the PX4-form attitude and rate loops and the allocation."""
    ctl = load_controllers()
    sim = Simulator(navi, walls=[])
    q0 = quat_from_euler(math.radians(roll_deg), math.radians(pitch_deg), 0.3)
    sim.reset(position=(0.0, 0.0, -10.0), quaternion=q0)
    att = Px4AttitudeControl(ctl.px4_attitude, navi.inertia)
    alloc = SequentialDesaturation(navi, airmode=ctl.airmode)
    q_d = quat_from_euler(0.0, 0.0, 0.3)
    dt = 1.0 / ctl.rate
    weight = navi.mass * sim.model.gravity
    tilts = []
    for _ in range(int(1.5 / dt)):
        moment = att.update(sim.y[6:10], sim.y[10:13], dt, q_d=q_d)
        sim.step(dt, alloc.rotor_speeds(weight, moment))
        tilts.append(_tilt(sim.y[6:10]))
    assert _tilt(q0) > math.radians(150.0)
    assert tilts[-1] < math.radians(2.0)
    assert np.linalg.norm(sim.y[10:13]) < 0.1
    assert min(tilts) == pytest.approx(tilts[-1], abs=math.radians(2.0))  # no overshoot past


def test_allocation_keeps_roll_pitch_when_the_collective_saturates(navi):
    """Collective near the rotors' maximum with a large pitch and roll demand: the moments come
    out as commanded, the collective is lowered to make room, and yaw is what is given up."""
    for airmode in (False, True):
        alloc = SequentialDesaturation(navi, airmode=airmode)
        t_max = 4.0 * alloc.f_max
        demand = np.array([0.95 * t_max, 0.4, -0.5, 0.05])
        f = alloc.forces(demand[0], demand[1:])
        got = alloc.achieved(f)
        assert np.all(f <= alloc.f_max + 1e-9) and np.all(f >= alloc.f_min - 1e-9)
        assert got[1:3] == pytest.approx(demand[1:3], rel=1e-6)
        assert got[0] < demand[0] - 0.05 * t_max
        assert abs(got[3]) <= abs(demand[3]) + 1e-9
    # within the limits nothing is given up
    f = alloc.forces(0.5 * t_max, [0.1, -0.1, 0.01])
    assert alloc.achieved(f) == pytest.approx([0.5 * t_max, 0.1, -0.1, 0.01])


def test_allocation_without_airmode_never_raises_the_collective(navi):
    """MC_AIRMODE 0: at a low collective a large moment demand is scaled down, not met by more
    thrust; with airmode the collective rises to keep it."""
    low = 0.1 * 4.0 * SequentialDesaturation(navi).f_max
    off = SequentialDesaturation(navi, airmode=False)
    on = SequentialDesaturation(navi, airmode=True)
    got_off = off.achieved(off.forces(low, [0.0, 1.0, 0.0]))
    got_on = on.achieved(on.forces(low, [0.0, 1.0, 0.0]))
    assert got_off[0] == pytest.approx(low, rel=1e-6) and 0.0 < got_off[2] < 1.0
    assert got_on[0] > low and got_on[2] > got_off[2]


def _forces_numpy(a: SequentialDesaturation, thrust: float, moment) -> np.ndarray:
    """The desaturation as numpy array expressions (the steps of sitl.control.allocation's
    docstring), the reference its plain-float version must match bit for bit."""
    from sitl.control.allocation import _fit_gain

    lo, hi, inv = a.f_min, a.f_max, a.inverse
    col = inv[:, 0]
    f_rp = inv[:, 1] * moment[0] + inv[:, 2] * moment[1]
    f = col * thrust + f_rp
    k = _fit_gain(f, col, lo, hi)
    if a.airmode:
        f = f + k * col
        spread = f_rp.max() - f_rp.min()
        if spread > hi - lo:
            f_rp = f_rp * (hi - lo) / spread
            f = col * (0.5 * (hi + lo) / col.mean()) + f_rp - f_rp.mean()
    else:
        base = col * thrust + min(k, 0.0) * col
        share = 1.0
        for b, r in zip(base, f_rp, strict=True):
            if b + r > hi and r > 0.0:
                share = min(share, max(0.0, (hi - b) / r))
            elif b + r < lo and r < 0.0:
                share = min(share, max(0.0, (lo - b) / r))
        f = base + share * f_rp
    f_yaw = inv[:, 3] * moment[2]
    trial = f + f_yaw
    if trial.min() < lo or trial.max() > hi:
        k = _fit_gain(trial, col, lo, hi)
        margin = a.yaw_thrust_margin * (hi - lo) / max(col.mean(), 1e-12)
        k = min(max(k, -margin), margin if a.airmode else 0.0)
        f = f + k * col
        share = 1.0
        for fb, fy in zip(f, f_yaw, strict=True):
            if fy > 0.0 and fb + fy > hi:
                share = min(share, max(0.0, (hi - fb) / fy))
            elif fy < 0.0 and fb + fy < lo:
                share = min(share, max(0.0, (lo - fb) / fy))
        trial = f + share * f_yaw
    return np.clip(trial, lo, hi)


@pytest.mark.parametrize("airmode", [True, False])
def test_allocation_in_floats_is_the_array_expressions_bit_for_bit(navi, airmode):
    """Demands from hover to far beyond the rotors' range, either way, with zero moments:
    every rotor thrust and speed is the same double as the array expressions give."""
    a = SequentialDesaturation(navi, airmode=airmode)
    rng = np.random.default_rng(5)
    for i in range(4000):
        thrust = float(rng.uniform(-0.5, 4.5) * a.f_max) if i % 7 else [0.0, 4 * a.f_max][i % 2]
        moment = rng.normal(0.0, [0.01, 0.1, 1.0, 3.0, 10.0][i % 5], 3)
        if i % 11 == 0:
            moment[i % 3] = 0.0
        want = _forces_numpy(a, thrust, moment)
        assert a.forces(thrust, moment).tobytes() == want.tobytes()
        assert a.rotor_speeds(thrust, moment).tobytes() == np.sqrt(want / a.k_t).tobytes()


def test_mixer_inverts_the_allocation_and_gives_up_yaw_first(navi):
    """sitl.control.mixer in plain floats: inside the rotor range the speeds produce the
    demanded thrust and moments (P A = I); beyond it, roll and pitch are kept and yaw shrinks."""
    from sitl.control.mixer import Mixer, allocation_matrix

    mixer, alloc = Mixer(navi), allocation_matrix(navi)
    rng = np.random.default_rng(3)
    hover = 4.0 * navi.k_t * navi.hover_speed**2
    for _ in range(500):
        demand = np.array([hover * rng.uniform(0.8, 1.2), *rng.normal(0.0, 0.01, 3)])
        omega = mixer.rotor_speeds(demand[0], demand[1:])
        if np.all((omega > navi.omega_min) & (omega < navi.omega_max)):
            assert np.allclose(alloc @ (navi.k_t * omega**2), demand, rtol=0, atol=1e-9)
    big_yaw = np.array([0.0, 0.0, 50.0])
    got = alloc @ (navi.k_t * mixer.rotor_speeds(hover, big_yaw) ** 2)
    assert got[0] == pytest.approx(hover, rel=1e-9) and abs(got[1]) < 1e-9 and abs(got[2]) < 1e-9
    assert 0.0 < got[3] < 50.0
