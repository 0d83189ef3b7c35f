"""Motor vibration on the accelerometer, sampled at the IMU rate as a real IMU sees it.

A real multirotor's accelerometer carries the rotors' vibration: for each rotor j turning at
Ω_j (rad/s), a once-per-revolution unbalance force rotating in the rotor plane at
f_j = Ω_j / 2π and a thrust ripple at the blade-pass frequency N_b f_j, both with amplitudes
growing as Ω_j² (m e Ω² for an unbalance). In FRD body axes, with s_j the spin sign of (2.8):

    a_vib(t) = k Σ_j (Ω_j/Ω_ref)² [ A_u (cos φ_j, s_j sin φ_j, 0) + A_uz e_z sin(φ_j + β_j)
               + A_bp (h cos γ_j, h sin γ_j, 1)/|.| sin(N_b φ_j + α_j) ] + n_b,     φ̇_j = Ω_j

with k the overall ``scale``, random phases α, β, γ and a per-rotor speed spread drawn once
from the seed, and n_b white broadband noise. Sampling at 200 Hz folds every frequency above
the 100 Hz Nyquist limit: a tone at f appears at |f − 200 round(f / 200)| (Navi hovers at
5,570 RPM: f = 92.8 Hz stays, its blade pass at 185.7 Hz folds to 14.3 Hz). An optional
second-order low-pass (the autopilot's accelerometer filter, ``filter_cutoff``) scales each
tone by |H(f)| before the sampling; 0 leaves them raw, the worst case.

Parameters (params/vibration/*.toml, validated): see :data:`VIBRATION_SCHEMA`. Every draw comes
from the seed, so a run is repeatable. :class:`Vibration` is also a simulator effect (its
``imu`` hook adds the vibration to each IMU sample using the rotors' current speeds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.effects import Effect, Snapshot
from sitl.paramfile import Field, load_toml, resolve

VIBRATION_SCHEMA = {
    "description": Field("str", optional=True, default=""),
    "scale": Field("float", low=0.0, high=100.0),
    "blades": Field("int", low=1, high=8),
    "unbalance_amplitude": Field("float", low=0.0, high=100.0, unit="m/s²"),
    "unbalance_vertical": Field("float", low=0.0, high=100.0, unit="m/s²"),
    "blade_pass_amplitude": Field("float", low=0.0, high=100.0, unit="m/s²"),
    "blade_pass_horizontal": Field("float", low=0.0, high=10.0),
    "broadband_std": Field("float", low=0.0, high=100.0, unit="m/s²"),
    "speed_spread": Field("float", low=0.0, high=0.5),
    "filter_cutoff": Field("float", low=0.0, high=2000.0, unit="Hz"),
}


@dataclass(frozen=True)
class VibrationParams:
    """One vibration model's parameters (units as in :data:`VIBRATION_SCHEMA`)."""

    scale: float = 1.0
    blades: int = 2
    unbalance_amplitude: float = 0.8
    unbalance_vertical: float = 0.3
    blade_pass_amplitude: float = 1.2
    blade_pass_horizontal: float = 0.5
    broadband_std: float = 0.3
    speed_spread: float = 0.02
    filter_cutoff: float = 0.0
    description: str = ""


def load_vibration(name_or_path: str = "navi") -> VibrationParams:
    """A preset in params/vibration/ (``navi``) or a TOML file of the same keys, validated."""
    return VibrationParams(**load_toml(resolve(name_or_path, "vibration"), VIBRATION_SCHEMA))


def alias_frequency(f: float, sample_rate: float) -> float:
    """Where a tone at ``f`` Hz appears after sampling at ``sample_rate`` Hz (0 … rate/2)."""
    return abs(f - sample_rate * round(f / sample_rate))


def lowpass_gain(f: float, cutoff: float) -> float:
    """|H(f)| of a second-order Butterworth low-pass at ``cutoff`` Hz (1 when cutoff is 0)."""
    if cutoff <= 0.0:
        return 1.0
    return 1.0 / math.sqrt(1.0 + (f / cutoff) ** 4)


class Vibration(Effect):
    """Rotor vibration added to the accelerometer; seeded.

    Args:
        params: the model's parameters.
        spin: each rotor's spin sign about body +z (the vehicle's ``spin``), (4,).
        reference_speed: Ω_ref, rad/s, at which the amplitudes hold (the vehicle's hover speed).
        seed: every random draw (phases, speed spread, broadband noise) comes from it.
    """

    def __init__(self, params: VibrationParams, spin, reference_speed: float, seed: int = 0):
        self.p = params
        self.seed = seed
        self.spin = np.asarray(spin, dtype=float)
        self.reference_speed = float(reference_speed)
        rng = np.random.default_rng(seed)
        n = len(self.spin)
        self.spread = 1.0 + rng.uniform(-params.speed_spread, params.speed_spread, n)
        self.phase0 = rng.uniform(0.0, 2 * math.pi, n)  # φ_j at t = 0
        self.alpha = rng.uniform(0.0, 2 * math.pi, n)  # blade-pass phase
        self.beta = rng.uniform(0.0, 2 * math.pi, n)  # vertical unbalance phase
        gamma = rng.uniform(0.0, 2 * math.pi, n)  # blade-pass in-plane direction
        h = params.blade_pass_horizontal
        d = np.column_stack([h * np.cos(gamma), h * np.sin(gamma), np.ones(n)])
        self.bp_direction = d / np.linalg.norm(d, axis=1, keepdims=True)
        self.noise_rng = np.random.default_rng([seed, 1])
        self._phase = self.phase0.copy()  # running φ_j for the closed-loop hook
        self._t: float | None = None

    def tones(self, rotor_speeds) -> list[tuple[float, float]]:
        """(frequency Hz, amplitude m/s² after the filter) of each rotor's two tones."""
        out = []
        p = self.p
        for w in np.asarray(rotor_speeds, dtype=float) * self.spread:
            f = w / (2 * math.pi)
            k = p.scale * (w / self.reference_speed) ** 2
            a_u = k * math.hypot(p.unbalance_amplitude, p.unbalance_vertical)
            out.append((f, a_u * lowpass_gain(f, p.filter_cutoff)))
            fb = p.blades * f
            out.append((fb, k * p.blade_pass_amplitude * lowpass_gain(fb, p.filter_cutoff)))
        return out

    def accel(self, phase: np.ndarray, rotor_speeds, n_broadband: int | None = None) -> np.ndarray:
        """Vibration (m/s², FRD) for rotor phases φ_j (rad), shape (..., 4) → (..., 3)."""
        p = self.p
        w = np.asarray(rotor_speeds, dtype=float) * self.spread
        k = p.scale * (w / self.reference_speed) ** 2  # (4,)
        f = w / (2 * math.pi)
        g_u = k * np.array([lowpass_gain(x, p.filter_cutoff) for x in f])
        g_b = k * np.array([lowpass_gain(p.blades * x, p.filter_cutoff) for x in f])
        phase = np.asarray(phase, dtype=float)
        out = np.zeros((*phase.shape[:-1], 3))
        out[..., 0] = np.sum(g_u * p.unbalance_amplitude * np.cos(phase), axis=-1)
        out[..., 1] = np.sum(g_u * p.unbalance_amplitude * self.spin * np.sin(phase), axis=-1)
        out[..., 2] = np.sum(g_u * p.unbalance_vertical * np.sin(phase + self.beta), axis=-1)
        ripple = g_b * p.blade_pass_amplitude * np.sin(p.blades * phase + self.alpha)  # (..., 4)
        out += ripple @ self.bp_direction
        if p.broadband_std > 0.0 and p.scale > 0.0:
            out += p.scale * p.broadband_std * self.noise_rng.standard_normal(out.shape)
        return out

    def sample_steady(self, times, rotor_speeds) -> np.ndarray:
        """Vibration at ``times`` (s) with constant rotor speeds (rad/s): (n, 3) m/s², FRD.
        Fast open-loop sampling of a steady hover (φ_j = φ_j0 + Ω_j t)."""
        w = np.asarray(rotor_speeds, dtype=float) * self.spread
        phase = self.phase0 + np.outer(np.asarray(times, dtype=float), w)
        return self.accel(phase, rotor_speeds)

    def imu(self, snap: Snapshot, sample, rng: np.random.Generator):
        """Effect hook: add the vibration at the rotors' current speeds (phases integrated)."""
        from sitl.sensors.imu import ImuSample

        w = np.asarray(snap.rotor_speeds, dtype=float) * self.spread
        if self._t is not None and snap.t > self._t:
            self._phase = (self._phase + w * (snap.t - self._t)) % (2 * math.pi)
        self._t = snap.t
        a = self.accel(self._phase, snap.rotor_speeds)
        return ImuSample(t=sample.t, accel=sample.accel + a, gyro=sample.gyro)
