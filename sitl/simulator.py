"""The simulated vehicle: state, walls, contact bookkeeping and plug-in effects.

``Simulator.step(dt, rotor_cmd)`` advances the Chapter 2 model by ``dt`` seconds with the rotor
speed commands held (a zero-order hold, as an ESC does between PWM updates). The physics runs
in the compiled kernel of ``sitl.physics``; this module is the Python side that users extend.

Effects (``sitl.effects``) add what the thesis model leaves out. They are sampled at the start
of each step (or more often, at their own ``rate``) and held until the next sample, so they
never slow the compiled kernel down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sitl import kernel as kernels
from sitl.effects import EffectHooks, Snapshot, check_effects
from sitl.physics import model as layout
from sitl.physics.contact import WALL_COLUMNS
from sitl.physics.integrator import STAT_REJECTED, STAT_RHS, STAT_STEPS, work_size
from sitl.physics.model import N_STATE, ROTOR, ModelArrays, P, Q, V, W, flatten
from sitl.rotations import cross3, quat_rotate, quat_rotate_inv
from sitl.vehicle import Vehicle

_IO_T0, _IO_T1, _IO_TOUCHED = layout.IO_T0, layout.IO_T1, layout.IO_TOUCHED


@dataclass(frozen=True)
class Wall:
    """A plane wall: unit normal ``normal`` (NED) pointing into free space, surface ``n·x = c``."""

    normal: tuple[float, float, float]
    offset: float

    @staticmethod
    def through(point, normal) -> Wall:
        """The wall through ``point`` (NED, m) with outward ``normal`` (NED, any length)."""
        n = np.asarray(normal, dtype=float)
        size = float(np.linalg.norm(n))
        if not size > 0.0 or not math.isfinite(size):
            raise ValueError(f"wall normal must be a non-zero finite vector, got {normal!r}")
        n = n / size
        return Wall(tuple(float(x) for x in n), float(n @ np.asarray(point, dtype=float)))

    @staticmethod
    def thesis(distance: float = 1.5) -> Wall:
        """The wall of §3.1: the YZ plane at X = d, the vehicle on the X < d side."""
        return Wall((-1.0, 0.0, 0.0), -float(distance))

    def clearance(self, point) -> float:
        """Signed distance of a point (NED, m) from the wall, positive in free space."""
        return float(np.dot(self.normal, point) - self.offset)


@dataclass
class IntegratorSettings:
    """Error control of the ode23s integrator (sitl.physics.integrator)."""

    rtol: float = 1e-5
    atol_position: float = 1e-7  # m
    atol_velocity: float = 1e-6  # m/s
    atol_attitude: float = 1e-7  # quaternion components
    atol_rate: float = 1e-5  # rad/s
    atol_rotor: float = 1e-3  # rad/s
    h_max: float = 5e-3  # s
    onset_tol: float = 5e-6  # m, depth within which each contact must begin

    def atol(self) -> np.ndarray:
        a = np.empty(N_STATE)
        a[P] = self.atol_position
        a[V] = self.atol_velocity
        a[Q] = self.atol_attitude
        a[W] = self.atol_rate
        a[ROTOR] = self.atol_rotor
        return a

    def tightened(self, factor: float) -> IntegratorSettings:
        """All tolerances divided by ``factor`` (for convergence checks)."""
        return IntegratorSettings(
            rtol=self.rtol / factor,
            atol_position=self.atol_position / factor,
            atol_velocity=self.atol_velocity / factor,
            atol_attitude=self.atol_attitude / factor,
            atol_rate=self.atol_rate / factor,
            atol_rotor=self.atol_rotor / factor,
            h_max=self.h_max,
            onset_tol=self.onset_tol / factor,
        )


@dataclass
class Contact:
    """One contact of one bumper with one wall (times in s, δ in m, forces in N)."""

    bumper: int  # 0..3
    wall: int
    t_start: float
    v_i: float  # latched impact speed, m/s
    t_end: float = math.nan
    peak_deflection: float = 0.0
    peak_normal_force: float = 0.0

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


@dataclass
class Simulator:
    """One vehicle among walls. Frames NED/FRD, SI units."""

    vehicle: Vehicle
    walls: list[Wall] = field(default_factory=lambda: [Wall.thesis()])
    effects: list[EffectHooks] = field(default_factory=list)
    settings: IntegratorSettings = field(default_factory=IntegratorSettings)

    def __post_init__(self) -> None:
        self.effects = check_effects(self.effects)
        model = self.vehicle.model_arrays()
        for eff in self.effects:  # the plant the physics flies (the autopilot keeps vehicle)
            model = eff.plant(model)
        self.model = model  # settable: packed anew on assignment
        # rows (e_N, c) and each bumper's contact-law factors (k, n, μ_C), sitl.physics.contact
        nw0 = len(self.walls)
        self._walls = np.ones((nw0, WALL_COLUMNS))
        for k, w in enumerate(self.walls):
            self._walls[k, :4] = (*w.normal, w.offset)
        self._law = np.ones((4, nw0, 3))
        nw = self._walls.shape[0]
        # The kernel's in/out array (sitl.physics.model IO_*): the state, inputs, latches and
        # the step's outputs live in it, and the attributes below are views of it, so that a
        # step is one call with six arguments and no copies.
        io = self._io = np.zeros(layout.io_size(nw))
        self.y = io[layout.IO_Y : layout.IO_Y + N_STATE]
        self.y[6] = 1.0
        self._rotors = self.y[ROTOR]
        self.t = 0.0
        self._cmd = io[layout.IO_CMD : layout.IO_CMD + 4]
        self._gain = io[layout.IO_GAIN : layout.IO_GAIN + 4]
        self._gain[:] = 1.0
        self._wrench = io[layout.IO_WRENCH : layout.IO_WRENCH + 6]
        self._atol = io[layout.IO_ATOL : layout.IO_ATOL + N_STATE]
        self._atol[:] = self.settings.atol()
        o = layout.IO_LATCH
        self.latch = io[o : o + 4 * nw].reshape(4, nw)
        o += 4 * nw
        self._peaks = io[o : o + 8 * nw].reshape(4, nw, 2)
        o += 8 * nw
        self._peak_total = io[o : o + 1]
        o += 1
        self._events = io[o : o + 8 * nw].reshape(4, nw, 2)
        self._events[:] = np.nan
        io[layout.IO_H] = 1e-4
        io[layout.IO_RTOL] = self.settings.rtol
        io[layout.IO_H_MAX] = self.settings.h_max
        io[layout.IO_ONSET_TOL] = self.settings.onset_tol
        self._work = np.zeros(work_size(nw))
        self._piv = np.zeros(N_STATE, dtype=np.int64)
        self.stats = np.zeros(3, dtype=np.int64)
        # the kernel this simulator calls; None: sitl.kernel's active one (compiled, or
        # interpreted while a real-time SITL's kernel compiles)
        self.kernel: kernels.Kernel | None = None
        self.contacts: list[Contact] = []
        self._open: dict[tuple[int, int], Contact] = {}
        self.force_peaks: list[tuple[float, float, float]] = []

    @property
    def model(self) -> ModelArrays:
        """The kernel's constants; assign a modified copy (``_replace``) to change them."""
        return self._model

    @model.setter
    def model(self, m: ModelArrays) -> None:
        self._model = m
        self._flat = flatten(m)
        self._ideal_motors = m.motor_tau <= 0.0
        self._omega_lo, self._omega_hi = m.omega_min, m.omega_max

    # ----- state -------------------------------------------------------------------------
    def reset(
        self,
        position=(0.0, 0.0, 0.0),
        velocity_ned=(0.0, 0.0, 0.0),
        quaternion=(1.0, 0.0, 0.0, 0.0),
        body_rates=(0.0, 0.0, 0.0),
        rotor_speeds=None,
        t: float = 0.0,
    ) -> None:
        """Set the state: position (m, NED), velocity (m/s, NED), q (body→NED), ω (rad/s, FRD)."""
        q = np.asarray(quaternion, dtype=float)
        q = q / np.linalg.norm(q)
        self.y[P] = position
        self.y[Q] = q
        self.y[V] = quat_rotate_inv(q, np.asarray(velocity_ned, dtype=float))
        self.y[W] = body_rates
        omega = self.vehicle.hover_speed if rotor_speeds is None else rotor_speeds
        self.y[ROTOR] = np.clip(omega, self.model.omega_min, self.model.omega_max)
        self._cmd[:] = self.y[ROTOR]
        self.t = float(t)
        self.latch[:] = 0.0
        self.contacts.clear()
        self._open.clear()
        self.force_peaks.clear()
        self._io[layout.IO_H] = 1e-4

    @property
    def position(self) -> np.ndarray:
        """CM position, NED (m)."""
        return self.y[P].copy()

    @property
    def quaternion(self) -> np.ndarray:
        """Attitude, body FRD → NED (w, x, y, z)."""
        return self.y[Q].copy()

    @property
    def body_velocity(self) -> np.ndarray:
        """CM velocity, FRD body components (m/s)."""
        return self.y[V].copy()

    @property
    def velocity(self) -> np.ndarray:
        """CM velocity, NED (m/s)."""
        return quat_rotate(self.y[Q], self.y[V])

    @property
    def body_rates(self) -> np.ndarray:
        """Angular velocity, FRD (rad/s)."""
        return self.y[W].copy()

    @property
    def rotor_speeds(self) -> np.ndarray:
        """Actual rotor speeds (rad/s)."""
        return self.y[ROTOR].copy()

    def in_contact(self) -> np.ndarray:
        """(4, n_walls) bool: bumper j touches wall k now."""
        return self.latch > 0.0

    def snapshot(self) -> Snapshot:
        first = self.contacts[0].t_start if self.contacts else math.nan
        touching = self.latch > 0.0
        accel, w_dot = self.acceleration()
        return Snapshot(
            t=self.t,
            position=self.position,
            velocity=self.velocity,
            quaternion=self.quaternion,
            body_rates=self.body_rates,
            rotor_speeds=self.rotor_speeds,
            in_contact=touching,
            first_contact_time=first,
            contact=self.contact_state() if touching.any() else None,
            acceleration=accel,
            angular_acceleration=w_dot,
        )

    # ----- derived quantities ------------------------------------------------------------
    def state_derivative(self) -> np.ndarray:
        """dy/dt at the current state with the inputs now held (layout: sitl.physics.model)."""
        dy = np.empty(N_STATE)
        (self.kernel or kernels.current()).derivatives_io(self._io, self._flat, self._walls, dy)
        return dy

    def acceleration(self) -> tuple[np.ndarray, np.ndarray]:
        """(a, ω̇): CM acceleration in NED (m/s²) and angular acceleration in FRD (rad/s²)."""
        dy = self.state_derivative()
        v_dot_body = dy[V] + cross3(self.y[W], self.y[V])  # inertial acceleration, body axes
        return quat_rotate(self.y[Q], v_dot_body), dy[W].copy()

    def contact_state(self, out: np.ndarray | None = None) -> np.ndarray:
        """(4, n_walls, 6): δ (m), δ̇ (m/s), F_n (N), friction force NED (N) per bumper/wall.

        Written into ``out`` (a C-contiguous float64 array of that shape) when given.
        """
        if out is None:
            out = np.empty((4, self._walls.shape[0], 6))
        kern = self.kernel or kernels.current()
        kern.contact_outputs_io(self._io, self._flat, self._walls, out)
        return out

    # ----- time stepping -----------------------------------------------------------------
    def _sample_effects(self, rotor_cmd: np.ndarray) -> None:
        if not self.effects:
            self._cmd[:] = rotor_cmd
            return
        cmd = np.array(rotor_cmd, dtype=float)
        gain = np.ones(4)
        wrench = np.zeros(6)
        law = np.ones_like(self._law)
        snap = self.snapshot()
        for eff in self.effects:
            cmd = np.asarray(eff.motor_command(snap, cmd), dtype=float)
            g = eff.thrust_gain(snap)
            if g is not None:
                gain = gain * np.asarray(g, dtype=float)
            wr = eff.wrench(snap)
            if wr is not None:
                wrench[:3] += wr[0]
                wrench[3:] += wr[1]
            c = eff.contact_law(snap)
            if c is not None:
                law = law * np.broadcast_to(np.asarray(c, dtype=float), law.shape)
        self._cmd[:] = cmd
        self._gain[:] = gain
        self._wrench[:] = wrench
        if not np.array_equal(law, self._law):
            self._law = law
            # walls[k, 4 + 3j + c] = law[j, k, c]
            self._walls[:, 4:] = law.transpose(1, 0, 2).reshape(law.shape[1], 12)

    def step(self, dt: float, rotor_cmd) -> None:
        """Advance by ``dt`` (s) with commanded rotor speeds ``rotor_cmd`` (4, rad/s)."""
        if not self.effects:  # one interval, nothing to sample: the loop below without its cost
            self._cmd[:] = rotor_cmd
            if self._ideal_motors:
                rotors = self._rotors
                np.maximum(self._cmd, self._omega_lo, out=rotors)
                np.minimum(rotors, self._omega_hi, out=rotors)
            self._advance(self.t, self.t + dt)
            return
        rates = [e.rate for e in self.effects if e.rate]
        n_sub = max(1, math.ceil(dt * max(rates) - 1e-9)) if rates else 1
        t_start = self.t
        for i in range(n_sub):
            t0 = self.t
            t1 = t_start + dt * (i + 1) / n_sub
            self._sample_effects(rotor_cmd)
            if self._ideal_motors:  # np.clip(cmd, lo, hi) without its wrapper's cost
                rotors = self._rotors
                np.maximum(self._cmd, self._omega_lo, out=rotors)
                np.minimum(rotors, self._omega_hi, out=rotors)
            self._advance(t0, t1)

    def _advance(self, t0: float, t1: float) -> None:
        io = self._io
        io[_IO_T0] = t0
        io[_IO_T1] = t1
        kern = self.kernel or kernels.active or kernels.current()
        kern.advance_io(io, self._flat, self._walls, self.stats, self._work, self._piv)
        self.t = t1
        if self._peak_total[0] > 0.0:
            self.force_peaks.append((t0, t1, float(self._peak_total[0])))
        if self._open or io[_IO_TOUCHED]:
            self._book_contacts()

    def _book_contacts(self) -> None:
        """Turn the kernel's onset/release times and peaks into Contact records."""
        # as Python floats: the same values, read at a fraction of numpy's per-element cost
        ev, peaks, latch = self._events.tolist(), self._peaks.tolist(), self.latch.tolist()
        for j in range(4):
            for k in range(self._walls.shape[0]):
                key = (j, k)
                onset, release = ev[j][k]
                if not math.isnan(onset) and key not in self._open:
                    c = Contact(bumper=j, wall=k, t_start=onset, v_i=latch[j][k])
                    self.contacts.append(c)
                    self._open[key] = c
                c = self._open.get(key)
                if c is None:
                    continue
                c.peak_deflection = max(c.peak_deflection, peaks[j][k][0])
                c.peak_normal_force = max(c.peak_normal_force, peaks[j][k][1])
                if not math.isnan(release) and latch[j][k] <= 0.0:
                    c.t_end = release
                    del self._open[key]
                elif not math.isnan(release):
                    # Released and touched again within one step: close the first, open anew.
                    c.t_end = release
                    c2 = Contact(j, k, t_start=release, v_i=latch[j][k])
                    self.contacts.append(c2)
                    self._open[key] = c2

    def peak_total_normal_force(self, t_start: float = -math.inf, t_end: float = math.inf) -> float:
        """Largest sum of all bumpers' normal forces (N) between two times (s), at step level."""
        peaks = [f for a, b, f in self.force_peaks if b >= t_start and a <= t_end]
        return max(peaks, default=0.0)

    @property
    def integrator_stats(self) -> dict[str, int]:
        return {
            "steps": int(self.stats[STAT_STEPS]),
            "rejected": int(self.stats[STAT_REJECTED]),
            "rhs_evaluations": int(self.stats[STAT_RHS]),
        }
