"""``crp demo``: the whole stack as a user first meets it.

Two processes over UDP on loopback: this one serves the SITL in lockstep, and ``crp onboard`` (a
child process, the same command a companion computer runs) flies the Collision Recovery
Pipeline against it. The vehicle hits the wall; the demo prints the timeline (first contact,
detection, CRI, offboard take-over, stages, recovery), flies the same collision once more without
a companion for comparison, and leaves a plot and both processes' tlogs in ``--out``.
"""

from __future__ import annotations

import math
import signal
from pathlib import Path

import numpy as np

from crp_onboard.messages import FINISHED
from sitl.studies.flight import Flight, fly

PHASES = {1: "identified", 2: "characterized", 3: "stage 1: thrust along a_ref - g",
          4: "stage 2: upright", 5: "recovered", 6: "aborted"}  # fmt: skip


def timeline(flight: Flight, plain: Flight) -> str:
    """The console timeline of a recovered flight beside the same flight without recovery."""
    t_c = flight.first_contact
    if math.isnan(t_c):
        return "no collision: the vehicle never touched the wall"
    k = int(np.searchsorted(flight.t, t_c)) - 1
    speed = float(np.linalg.norm(np.array(flight.state)[k, 3:6]))
    lines = [f"  t = {t_c:6.3f} s   first contact at {speed:.2f} m/s   (t_C)"]
    last_phase = 0
    flagged = False
    for m in flight.status:
        if m.collision and not flagged:  # t_D: the flag rises (the robust detector gives ê_N
            flagged = True  # a sample later, with the phase "identified")
            dt = (m.time_usec * 1e-6 - t_c) * 1e3
            lines.append(f"  t_C {dt:+7.1f} ms   detected (collision flag, t_D)")
        if m.phase != last_phase and m.phase in PHASES:
            dt = (m.time_usec * 1e-6 - t_c) * 1e3
            extra = f"   CRI {m.cri:+.2f}" if m.phase in (2, 3, 4) and last_phase < 2 else ""
            if m.phase == 1:
                e = m.wall_normal
                extra = f"   wall normal ({e[0]:+.2f}, {e[1]:+.2f}, {e[2]:+.2f}) NED"
            lines.append(f"  t_C {dt:+7.1f} ms   {PHASES[m.phase]}{extra}")
            last_phase = m.phase
    modes = [(t, m) for i, (t, m) in enumerate(zip(flight.t, flight.mode, strict=True))
             if i == 0 or m != flight.mode[i - 1]]  # fmt: skip
    lines.append("  autopilot modes: " + " -> ".join(f"{m} ({t:.2f} s)" for t, m in modes))
    pos = flight.positions
    i_c = int(np.searchsorted(flight.t, t_c))
    t_end = next((m.time_usec * 1e-6 for m in flight.status if m.phase in FINISHED), flight.t[-1])
    i_e = min(int(np.searchsorted(flight.t, t_end)), len(flight.t) - 1)
    # as §5.6.6 measures them: from first contact to the end of recovery
    loss = pos[i_e, 2] - pos[i_c, 2]
    drift = float(np.hypot(*(pos[i_e, :2] - pos[i_c, :2])))
    tilt_end = math.degrees(flight.tilt()[-1])
    lines.append(
        f"  recovery time {t_end - t_c:.3f} s, height loss {loss:+.2f} m, horizontal drift "
        f"{drift:.2f} m; tilt {tilt_end:.1f} deg at the end"
    )
    hit = np.flatnonzero(pos[i_c:, 2] >= -1e-3)
    if hit.size:
        lines.append(f"  with the companion the vehicle reaches the ground "
                     f"{flight.t[i_c + hit[0]] - t_c:.2f} s after contact: a crash, whatever the "
                     "pipeline reports")  # fmt: skip
    ground = np.flatnonzero(plain.positions[:, 2] >= -1e-3)
    fate = (f"reaches the ground {plain.t[ground[0]] - t_c:.2f} s after contact"
            if ground.size else "stays in the air")  # fmt: skip
    lines.append(f"  without the companion: response {plain.category()}, {fate}")
    return "\n".join(lines)


def plot(flight: Flight, plain: Flight, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = flight.first_contact
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for f, style, label in ((plain, "--", "no companion"), (flight, "-", "with crp onboard")):
        t = np.array(f.t) - t0
        ax[0].plot(t, -f.positions[:, 2], style, label=label)
        ax[1].plot(t, np.degrees(f.tilt()), style, label=label)
    st = flight.status
    ts = np.array([m.time_usec * 1e-6 for m in st]) - t0
    ax[2].step(ts, [m.phase for m in st], where="post", label="CRP phase")
    ax[2].plot(ts, [m.cri if not math.isnan(m.cri) else np.nan for m in st], label="CRI")
    ax[0].set_ylabel("height (m)")
    ax[1].set_ylabel("tilt (deg)")
    ax[2].set_ylabel("phase / CRI")
    ax[2].set_xlabel("time after first contact (s); dotted: detection (red), recovered (green)")
    t_d = flight.detection_time() - t0
    t_r = next((m.time_usec * 1e-6 - t0 for m in st if m.phase in FINISHED), math.nan)
    for a in ax:
        a.axvline(0.0, color="k", lw=0.5)
        a.axvline(t_d, color="tab:red", lw=0.5, ls=":")
        if not math.isnan(t_r):
            a.axvline(t_r, color="tab:green", lw=0.5, ls=":")
        a.grid(alpha=0.3)
        a.legend(loc="best", fontsize=8)
    ax[0].set_title(f"crp demo: {flight.scenario}, SITL + crp onboard over UDP (lockstep)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _model(args):
    """(vehicle, effects factory) of ``--model`` against the scenario's wall, or (None, None):
    each flight gets fresh effects (they keep state, e.g. a decay started at first contact)."""
    from sitl.gap.model import load_for_command
    from sitl.server.sitl_scenario import load_sitl_scenario
    from sitl.simulator import Wall

    model, _ = load_for_command(getattr(args, "model", None), None)
    if model is None:
        return None, lambda: None
    sc = load_sitl_scenario(args.scenario)
    wall = sc.wall if sc.wall is not None else Wall.thesis(sc.wall_distance)
    print(f"crp demo: model {model.describe()}")
    return model.change([wall]).vehicle, lambda: model.change([wall]).effects


def run(args) -> int:
    vehicle, effects = _model(args)  # a bad model file is refused before anything starts
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from bridge.links import free_udp_port
    from bridge.onboard import spawn

    port = free_udp_port()
    onboard = spawn(f"udpin:127.0.0.1:{port}", "--tlog", str(out / "onboard.tlog"))
    try:
        print(f"crp demo: SITL ({args.scenario}, lockstep) and crp onboard (pid {onboard.pid}) "
              f"over UDP 127.0.0.1:{port}")  # fmt: skip
        flight = fly(args.scenario, args.duration, companion=str(port), seed=args.seed,
                     tlog=str(out / "sitl.tlog"), vehicle=vehicle, effects=effects())  # fmt: skip
    finally:
        onboard.send_signal(signal.SIGINT)  # its normal stop: the tlog is closed cleanly
        onboard.wait(timeout=10)
    plain = fly(args.scenario, args.duration, companion=None, seed=args.seed, vehicle=vehicle,
                effects=effects())  # fmt: skip
    print(timeline(flight, plain))
    png = plot(flight, plain, out / "demo.png")
    print(f"wrote {png}, {out / 'sitl.tlog'} (SITL) and {out / 'onboard.tlog'} (companion); "
          f"replay the flight with: crp replay {out / 'sitl.tlog'}")  # fmt: skip
    return 0
