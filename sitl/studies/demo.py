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
          4: "stage 2: upright", 5: "recovered", 6: "aborted",
          7: "hand-back: to the hold point off the wall", 8: "held: handed back"}  # fmt: skip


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


# CRP_STATUS phases as the plot names them (0: idle, before any collision)
PHASE_NAMES = {0: "idle", 1: "identified", 2: "characterized", 3: "stage 1", 4: "stage 2",
               5: "recovered", 6: "aborted", 7: "hand-back", 8: "held"}  # fmt: skip
_MODE_COLOURS = ("#dbe9f6", "#fde2c8", "#d9f0d3", "#f3d9ec", "#fff3bf", "#e0e0e0")


def _spans(t: np.ndarray, labels: list) -> list[tuple[float, float, object]]:
    """Runs of equal labels as (start, end, label)."""
    out, k0 = [], 0
    for k in range(1, len(labels) + 1):
        if k == len(labels) or labels[k] != labels[k0]:
            out.append((float(t[k0]), float(t[min(k, len(t) - 1)]), labels[k0]))
            k0 = k
    return out


def _horizontal_accel_g(f: Flight) -> np.ndarray:
    """The CM's horizontal acceleration (NED, from the recorded velocity), in g."""
    v = np.array(f.state)[:, 3:5]
    t = np.asarray(f.t)
    return np.linalg.norm(np.gradient(v, t, axis=0), axis=1) / 9.80665


def plot(flight: Flight, plain: Flight, path: Path) -> Path:
    """The flight at a glance: distance to the wall, horizontal position and height, tilt,
    horizontal acceleration and the pipeline's phase and CRI, with the autopilot's modes as
    bands and the contact (shaded) told apart from the detection (marked with its delay)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = flight.first_contact
    wall = flight.server.sim.walls[0] if flight.server is not None else None
    fig, ax = plt.subplots(5, 1, figsize=(9, 11), sharex=True,
                           gridspec_kw={"height_ratios": [1.2, 1.2, 1, 1, 1]})  # fmt: skip
    runs = ((plain, "--", "tab:gray", "no companion"), (flight, "-", "tab:blue", "crp onboard"))
    for f, style, colour, label in runs:
        t = np.array(f.t) - t0
        pos = f.positions
        if wall is not None:
            ax[0].plot(t, [wall.clearance(p) for p in pos], style, color=colour, label=label)
        ax[1].plot(t, pos[:, 0], style, color=colour, label=f"N, {label}")
        ax[1].plot(t, pos[:, 1], style, color=colour, alpha=0.5, label=f"E, {label}")
        ax[1].plot(t, -pos[:, 2], style, color="tab:olive" if f is flight else "tab:gray",
                   lw=1.0, label=f"height, {label}")  # fmt: skip
        ax[2].plot(t, np.degrees(f.tilt()), style, color=colour, label=label)
        ax[3].plot(t, _horizontal_accel_g(f), style, color=colour, label=label)
    st = flight.status
    ts = np.array([m.time_usec * 1e-6 for m in st]) - t0
    phases = [int(m.phase) for m in st]
    ax[4].step(ts, phases, where="post", color="tab:purple", label="CRP phase")
    ax[4].set_yticks(sorted(PHASE_NAMES), [PHASE_NAMES[k] for k in sorted(PHASE_NAMES)])
    cri = ax[4].twinx()
    cri.plot(ts, [m.cri if not math.isnan(m.cri) else np.nan for m in st], color="tab:red",
             label="CRI")  # fmt: skip
    cri.set_ylim(-1.05, 1.05)
    cri.set_ylabel("CRI", color="tab:red")
    t = np.array(flight.t) - t0
    t_d = flight.detection_time() - t0
    t_r = next((m.time_usec * 1e-6 - t0 for m in st if m.phase in FINISHED), math.nan)
    lo = max(float(t[0]), -1.0)
    hi = float(t[-1])  # to the end: the hand-back and the autopilot's hold after it
    # the autopilot's modes as bands on every panel, named on the top one
    colours: dict[str, str] = {}
    for a, b, mode in _spans(t, list(flight.mode)):
        colour = colours.setdefault(mode, _MODE_COLOURS[len(colours) % len(_MODE_COLOURS)])
        for a_ in ax:
            a_.axvspan(a, b, color=colour, alpha=0.5, lw=0, zorder=0)
        if min(b, hi) > max(a, lo):
            ax[0].text((max(a, lo) + min(b, hi)) / 2, 1.02, mode, ha="center", va="bottom",
                       transform=ax[0].get_xaxis_transform(), fontsize=8)  # fmt: skip
    # contact: shaded for as long as a bumper touches; detection: a marker with its delay
    for c in flight.server.sim.contacts if flight.server is not None else ():
        end = c.t_end if math.isfinite(c.t_end) else flight.t[-1]
        for a_ in ax:
            a_.axvspan(c.t_start - t0, end - t0, color="k", alpha=0.12, lw=0, zorder=1)
    for a_ in ax:
        a_.axvline(0.0, color="k", lw=0.8)
        a_.axvline(t_d, color="tab:red", lw=0.8, ls="--")
        if not math.isnan(t_r):
            a_.axvline(t_r, color="tab:green", lw=0.8, ls="--")
        a_.grid(alpha=0.3)
    if not math.isnan(t_d):
        ax[3].annotate(f"t_D = t_C + {t_d * 1e3:.1f} ms", xy=(t_d, 0.9),
                       xycoords=("data", "axes fraction"), xytext=(25, -12),
                       textcoords="offset points", color="tab:red", fontsize=8,
                       arrowprops={"arrowstyle": "->", "color": "tab:red"})  # fmt: skip
    if not math.isnan(t_r):
        ax[4].annotate(f"recovered, t_C + {t_r:.3f} s", xy=(t_r, 0.85),
                       xycoords=("data", "axes fraction"), xytext=(8, 0),
                       textcoords="offset points", color="tab:green", fontsize=8)  # fmt: skip
    ax[0].set_ylabel("CM to wall (m)")
    ax[1].set_ylabel("position (m)")
    ax[2].set_ylabel("tilt (deg)")
    ax[3].set_ylabel("horizontal accel. (g)")
    ax[4].set_ylabel("CRP phase")
    ax[4].set_xlabel("time after first contact t_C (s)")
    for a_ in ax[:4]:
        a_.legend(loc="upper right", fontsize=7, ncol=2)
    ax[4].set_xlim(lo, hi)
    fig.text(0.01, 0.005, "grey: a bumper on the wall; black: first contact t_C; dashed: "
             "detection t_D (red) and recovered (green); bands: the autopilot's mode",
             fontsize=7, va="bottom")  # fmt: skip
    fig.suptitle(f"crp demo: {flight.scenario}, SITL + crp onboard over UDP (lockstep)")
    fig.tight_layout(rect=(0, 0.015, 1, 1))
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
