"""GIF animation of one trial: side and top views of the vehicle, its bumpers and the wall.

The side view is seen from the +Y side: X (NED, towards the wall) to the right, height −Z up.
The top view is seen from above: X to the right, so NED Y points down the page. Each bumper is
drawn as its circle (centre r_B, radius R_b, plane spanned by û, ŵ of
:meth:`Vehicle.bumper_frames`) rotated from FRD to NED by the recorded attitude; it turns red
while its normal force is positive. Like :mod:`sitl.studies.plots`, this draws on a bare
:class:`~matplotlib.figure.Figure`, without pyplot or a GUI backend."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrowPatch

from sitl.rotations import rotation_matrix
from sitl.studies.plots import trial_title
from sitl.trial import TrialResult
from sitl.vehicle import Vehicle

CIRCLE_POINTS = 48
UP_ARROW_LENGTH = 0.15  # m, body −z (thrust) axis
MARGIN = 0.1  # m around everything drawn
FREE_COLOUR = "tab:blue"
CONTACT_COLOUR = "red"


def frame_indices(t: np.ndarray, fps: int, slowdown: float, max_frames: int) -> np.ndarray:
    """Indices of the recorded samples shown as frames.

    One frame every ``1 / (fps · slowdown)`` s of simulated time, so that at ``fps`` frames per
    second the GIF plays ``slowdown`` times slower than real time; if that needs more than
    ``max_frames`` frames, ``max_frames`` evenly spaced ones are taken instead (faster play).
    The last sample (for a crash, the crash) is always a frame.
    """
    if fps <= 0 or not slowdown > 0.0 or max_frames < 2:
        raise ValueError(
            f"need fps > 0, slowdown > 0 and max_frames >= 2, got {fps}, {slowdown}, {max_frames}"
        )
    times = np.arange(t[0], t[-1], 1.0 / (fps * slowdown))
    times = np.append(times, t[-1])
    if len(times) > max_frames:
        times = np.linspace(t[0], t[-1], max_frames)
    return np.rint(np.interp(times, t, np.arange(len(t)))).astype(int)


def _body_geometry(vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """Bumper circle points (4, CIRCLE_POINTS, 3) and rotor positions (4, 3), FRD, m."""
    _, u, w = vehicle.bumper_frames()
    beta = np.linspace(0.0, 2.0 * math.pi, CIRCLE_POINTS)[None, :, None]
    circles = vehicle.bumper_centre[:, None, :] + vehicle.bumper_radius * (
        np.cos(beta) * u[:, None, :] + np.sin(beta) * w[:, None, :]
    )
    return circles, np.asarray(vehicle.rotor_pos)


def animate(
    result: TrialResult,
    vehicle: Vehicle,
    path: str | Path,
    fps: int = 25,
    slowdown: float = 4.0,
    wall_distance: float | None = None,
    max_frames: int = 150,
) -> Path:
    """Write a GIF of the trial (side view and top view, NED, m) and return its path.

    ``slowdown``: the animation plays that many times slower than real time, at ``fps``
    frames per second, with at most ``max_frames`` frames (see :func:`frame_indices`).
    ``wall_distance`` (m) draws the wall X = d elsewhere than ``result.scenario.wall_distance``.
    Axis limits are fixed over the whole animation, centred on what is drawn, equal aspect.
    """
    d = result.scenario.wall_distance if wall_distance is None else float(wall_distance)
    # The model has no ground: stop where the CM reaches Z = 0 rather than show it sink.
    below = np.flatnonzero(result.position[:, 2] >= 0.0)
    n_end = int(below[0]) + 1 if below.size else len(result.t)
    idx = frame_indices(result.t[:n_end], fps, slowdown, max_frames)
    circles, rotors = _body_geometry(vehicle)
    t0 = result.summary.get("first_contact_time", math.nan)
    collided = math.isfinite(t0)

    # Everything in NED for every frame: bumper points (F, 4, M, 3), rotors (F, 4, 3), up axis.
    rot = np.array([rotation_matrix(result.quaternion[i]) for i in idx])
    cm = result.position[idx]
    bumpers = np.einsum("fij,bmj->fbmi", rot, circles) + cm[:, None, None, :]
    arms = np.einsum("fij,rj->fri", rot, rotors) + cm[:, None, :]
    up = cm - UP_ARROW_LENGTH * rot[:, :, 2]  # rot[:, :, 2] is the body z axis in NED
    touching = result.normal_force[idx] > 0.0

    pts = bumpers.reshape(-1, 3)
    lo = np.minimum(pts.min(axis=0), [d, np.inf, np.inf]) - MARGIN
    hi = np.maximum(pts.max(axis=0), [d, -np.inf, -np.inf]) + MARGIN
    half = 0.5 * float(np.max(hi - lo))
    mid = 0.5 * (lo + hi)

    fig = Figure(figsize=(9, 4.5), layout="constrained")
    fig.suptitle(trial_title(result), fontsize=10)
    ax_side, ax_top = fig.subplots(1, 2)
    # view → (horizontal, vertical) coordinates of NED points
    views = (
        (ax_side, lambda p: (p[..., 0], -p[..., 2]), (-mid[2] - half, -mid[2] + half)),
        (ax_top, lambda p: (p[..., 0], p[..., 1]), (mid[1] + half, mid[1] - half)),
    )
    ax_side.set_title("side view", fontsize=9)
    ax_side.set_ylabel("height −Z (m)")
    ax_top.set_title("top view, from above", fontsize=9)
    ax_top.set_ylabel("Y (m, NED)")
    artists = []
    for ax, project, ylim in views:
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(*ylim)  # the top view's is reversed: Y grows down the page
        ax.set_aspect("equal")
        ax.set_xlabel("X (m, NED)")
        ax.grid(alpha=0.3)
        ax.axvspan(d, mid[0] + half, color="0.85", zorder=0)
        ax.axvline(d, color="0.3", lw=4, zorder=1)
        ax.plot(*project(result.position[:n_end]), color="0.6", lw=0.8, ls=":")  # CM path
        lines = [ax.plot([], [], color=FREE_COLOUR, lw=1.6)[0] for _ in range(4)]
        arm = ax.plot([], [], color="k", lw=2.0, solid_capstyle="round")[0]
        arrow = FancyArrowPatch((0, 0), (0, 0), arrowstyle="-|>", mutation_scale=10, color="g")
        ax.add_patch(arrow)
        artists.append((project, lines, arm, arrow))
    ax_side.axhline(0.0, color="saddlebrown", lw=1.5)  # the ground, Z = 0
    labels = [
        ax_top.text(0, 0, str(j + 1), fontsize=8, weight="bold", ha="center", va="center")
        for j in range(4)
    ]
    ax_top.text(
        0.02,
        0.02,
        "red: bumper in contact\ngreen: thrust axis (body −z)",
        transform=ax_top.transAxes,
        fontsize=7,
    )
    clock = ax_side.text(0.02, 0.97, "", transform=ax_side.transAxes, va="top", fontsize=9)
    span = float(result.t[n_end - 1] - result.t[0])
    pace = f"{(len(idx) - 1) / (fps * span) if span > 0.0 else slowdown:.2g}× slower"
    fig.draw_without_rendering()
    fig.set_layout_engine("none")  # freeze the layout computed for the first frame

    def draw(k: int) -> None:
        for project, lines, arm, arrow in artists:
            for j, line in enumerate(lines):
                line.set_data(*project(bumpers[k, j]))
                line.set_color(CONTACT_COLOUR if touching[k, j] else FREE_COLOUR)
            segments = np.full((4, 3, 3), np.nan)
            segments[:, 0], segments[:, 1] = cm[k], arms[k]
            arm.set_data(*project(segments.reshape(-1, 3)))
            arrow.set_positions(project(cm[k]), project(up[k]))
        for j, label in enumerate(labels):
            label.set_position((arms[k, j, 0], arms[k, j, 1]))
        t = result.t[idx[k]]
        now = f"t − t_contact = {t - t0:6.3f} s" if collided else f"t = {t:.3f} s, no contact"
        clock.set_text(f"{now}\n(playing {pace})")

    anim = FuncAnimation(fig, draw, frames=len(idx), repeat=False)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(path, writer=PillowWriter(fps=fps), dpi=80)
    return path
