"""``crp sitl``: build the server from the command line and serve until interrupted."""

from __future__ import annotations

import contextlib
import sys

import numpy as np

from bridge.links import COMPANION_PORT, GCS_PORT, MAVSDK_PORT
from bridge.signing import signing_from_args
from sitl.control.gains import load_controllers
from sitl.server.server import ServerOptions, SitlServer, personality
from sitl.server.sitl_scenario import load_sitl_scenario
from sitl.vehicle import load_vehicle

# as PX4 SITL: the offboard API (MAVSDK), the ground station, the onboard companion
DEFAULT_ENDPOINTS = tuple(f"udpout:127.0.0.1:{p}" for p in (MAVSDK_PORT, GCS_PORT, COMPANION_PORT))


def run(args, model=None) -> int:
    """``crp sitl``. ``model``: a calibrated model (``sitl.gap.model.CalibratedModel``, loaded
    by the command above this layer, ``sitl.studies.commands.sitl``): its vehicle and effects
    are flown."""
    scenario = load_sitl_scenario(args.scenario)
    vehicle = load_vehicle(model.vehicle if model is not None else args.vehicle or scenario.vehicle)
    if args.wall_distance is not None:
        scenario.wall_distance = args.wall_distance
    reach = float(np.max(np.linalg.norm(vehicle.bumper_centre, axis=1))) + vehicle.bumper_radius
    if scenario.kind != "collision" and scenario.wall_distance - scenario.start[0] <= reach:
        raise ValueError(
            f"the wall at X = {scenario.wall_distance:g} m is within the vehicle's bumper reach "
            f"({reach:.2f} m) of the start X = {scenario.start[0]:g} m; move it further north"
        )
    options = ServerOptions(
        endpoints=tuple(args.endpoints or DEFAULT_ENDPOINTS),
        clock=args.clock or "realtime",
        lockstep_timeout=args.lockstep_timeout,
        seed=args.seed,
        noise=not args.no_noise,
        # as PX4 flies on EKF2's output; perfect sensing has nothing to estimate
        estimate=not (args.no_noise or getattr(args, "true_state", False)),
        tlog=args.tlog,
        quiet=args.quiet,
        signing=signing_from_args(args.signing_key, args.signing_link_id),
        personality=personality(args.autopilot),
    )
    effects = []
    if model is not None:
        # the calibrated vehicle and its effects against the scenario's wall
        from sitl.simulator import Wall

        wall = scenario.wall if scenario.wall is not None else Wall.thesis(scenario.wall_distance)
        change = model.change([wall], vehicle)
        vehicle, effects = change.vehicle, change.effects
    server = SitlServer(vehicle, load_controllers(), scenario, options, effects=effects)
    if not args.quiet and server.compile is not None:
        print("crp sitl: serving on the interpreted physics kernel while it compiles in the "
              "background (then loaded from the numba cache)", file=sys.stderr)  # fmt: skip
    if not args.quiet and server.warm_up_seconds > 1.0:
        print(f"crp sitl: physics kernel ready in {server.warm_up_seconds:.1f} s (compiled on "
              "a first run, then loaded from the numba cache)", file=sys.stderr)  # fmt: skip
    if not args.quiet:
        print(
            f"crp sitl: {vehicle.name}, scenario {args.scenario} ({scenario.description}), "
            f"{options.clock}, seed {options.seed}, autopilot {args.autopilot}, "
            f"{'flying on the estimate' if options.estimate else 'flying on the true state'}; "
            f"MAVLink on {', '.join(options.endpoints)}"
            + ("; MAVLink 2 signing on" if options.signing is not None else "")
            + (f"; model {model.describe()}" if model is not None else ""),
            file=sys.stderr,
        )
    with contextlib.suppress(KeyboardInterrupt):  # Ctrl-C is the normal way to stop
        server.run(args.duration)
    if not args.quiet:
        lockstep = (
            f"; lockstep time-outs {server.lockstep_timeouts}, re-sends {server.lockstep_resends}"
            if options.clock == "lockstep"
            else ""
        )
        late = (
            f"; fell behind real time {server.late_resyncs}× (largest lag "
            f"{server.largest_lag * 1e3:.0f} ms)"
            if server.late_resyncs
            else ""
        )
        print(f"crp sitl: stopped at t = {server.sim.t:.2f} s; dropped {dict(server.dropped)}"
              f"{lockstep}{late}", file=sys.stderr)  # fmt: skip
    return 0
