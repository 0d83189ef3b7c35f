"""What the SITL starts as: on the ground, hovering (with a scheduled target), or a collision.

Presets live in ``params/sitl/`` (``ground``, ``experiment``); a Chapter 3 collision preset from
``params/scenarios/`` (``fig3-4`` …) starts the vehicle at the wall in altitude mode, holding the
scenario's attitude, as §3.1.2 flies it.

``experiment`` is the Navi set-up of §4.2.2: hover at a start point, then (after ``target_time``)
a position target inside the wall, flown by the position controller that is unaware of the wall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.paramfile import PARAMS_DIR, Field, ParamError, load_toml
from sitl.rotations import quat_from_euler
from sitl.scenario import CollisionScenario, load_scenario, start_state
from sitl.server.px4 import Mode
from sitl.simulator import Wall

SCHEMA = {
    "description": Field("str", optional=True, default=""),
    "kind": Field("str", choices=("ground", "hover")),
    "vehicle": Field("str", optional=True, default="navi"),
    "start": Field("array", shape=(3,), low=-1000.0, high=1000.0, unit="m NED"),
    "yaw": Field("float", low=-180.0, high=180.0, unit="deg", optional=True, default=0.0),
    "wall_distance": Field("float", low=0.1, high=1000.0, unit="m", optional=True, default=1.5),
    "target": Field("array", shape=(3,), low=-1000.0, high=1000.0, unit="m NED", optional=True),
    "target_time": Field("float", low=0.0, high=3600.0, unit="s", optional=True, default=0.0),
}


@dataclass
class SitlScenario:
    kind: str  # "ground", "hover" or "collision"
    vehicle: str = "navi"
    description: str = ""
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m NED
    yaw: float = 0.0  # rad
    wall_distance: float = 1.5  # m
    target: np.ndarray | None = None  # m NED
    target_time: float = 0.0  # s
    collision: CollisionScenario | None = None
    wall: Wall | None = None  # None: the thesis wall at wall_distance (normal −X)
    # kind "state": start from this state (crp gap's re-simulation of a logged trial), then
    # hold ``hold_attitude`` in altitude mode (§3.1.2), or fly to ``target`` in position mode
    state: dict | None = None
    hold_attitude: tuple[float, float, float] | None = None  # roll, pitch (rad), yaw rate (rad/s)
    _target_sent: bool = False

    def apply(self, server) -> None:
        """Put the server's vehicle and commander into the starting state."""
        sim, cmd = server.sim, server.cmd
        if self.kind == "collision":
            height = cmd.ctl.altitude_setpoint
            pos, vel, q = start_state(sim, self.collision, height)
            sim.reset(position=pos, velocity_ned=vel, quaternion=q)
            roll, pitch, _ = self.collision.attitude()
            cmd.armed, cmd.landed, server.on_ground = True, False, False
            cmd.set_mode(Mode.ALTCTL)
            cmd.altctl_setpoint = (roll, pitch, 0.0)
            cmd.altitude.height_sp = height
            sim.reset(position=pos, velocity_ned=vel, quaternion=q, rotor_speeds=cmd.update(0.0))
            return
        if self.kind == "state":
            st = self.state
            sim.reset(position=st["position"], velocity_ned=st["velocity"],
                      quaternion=st["quaternion"], body_rates=st["rates"])  # fmt: skip
            cmd.armed, cmd.landed, server.on_ground = True, False, False
            if self.hold_attitude is not None:
                cmd.set_mode(Mode.ALTCTL)
                cmd.altctl_setpoint = tuple(self.hold_attitude)
                cmd.altitude.height_sp = st.get("altitude", -float(st["position"][2]))
            else:
                cmd.set_mode(Mode.POSCTL)
                cmd._capture_hold()
                cmd.position_target = np.asarray(self.target, dtype=float)
                self._target_sent = True
            sim.reset(position=st["position"], velocity_ned=st["velocity"],
                      quaternion=st["quaternion"], body_rates=st["rates"],
                      rotor_speeds=cmd.update(0.0))  # fmt: skip
            return
        q = quat_from_euler(0.0, 0.0, self.yaw)
        if self.kind == "ground":
            sim.reset(position=self.start, quaternion=q, rotor_speeds=np.zeros(4))
            cmd.armed, cmd.landed, server.on_ground = False, True, True
            cmd.set_mode(Mode.POSCTL)
            return
        sim.reset(position=self.start, quaternion=q)
        cmd.armed, cmd.landed, server.on_ground = True, False, False
        cmd.set_mode(Mode.POSCTL)
        cmd._capture_hold()

    def tick(self, server) -> None:
        """Scenario events on the simulated clock (the scheduled position target)."""
        if (
            self.target is not None
            and not self._target_sent
            and server.sim.t >= self.target_time - 1e-9
        ):
            self._target_sent = True
            server.cmd.position_target = np.asarray(self.target, dtype=float)
            server.statustext(6, f"scenario: position target {np.round(self.target, 2).tolist()}")


def load_sitl_scenario(name_or_path: str) -> SitlScenario:
    """A preset of params/sitl/, a Chapter 3 preset of params/scenarios/, or a TOML file."""
    for folder in ("sitl", "scenarios"):
        candidate = PARAMS_DIR / folder / f"{name_or_path}.toml"
        if candidate.exists():
            path = candidate
            break
    else:
        path = name_or_path
    try:
        d = load_toml(path, SCHEMA)
    except ParamError as first:
        try:  # a collision scenario file (params/scenarios schema)
            vehicle, sc, description = load_scenario(str(path))
        except ParamError:
            known = sorted(
                p.stem for f in ("sitl", "scenarios") for p in (PARAMS_DIR / f).glob("*.toml")
            )
            raise ParamError(f"{first}\n(known presets: {', '.join(known)})") from None
        return SitlScenario(
            kind="collision",
            vehicle=vehicle,
            description=description,
            wall_distance=sc.wall_distance,
            collision=sc,
        )
    return SitlScenario(
        kind=d["kind"],
        vehicle=d["vehicle"],
        description=d["description"],
        start=tuple(d["start"]),
        yaw=math.radians(d["yaw"]),
        wall_distance=d["wall_distance"],
        target=d["target"],
        target_time=d["target_time"],
    )
