"""A recorded run as a moving picture of the manipulator (GIF, or MP4 where ffmpeg exists).

`animate_bag` rebuilds the joint angles of every recorded step from a bag (`load_bag`: the
positions and references the limb error topics carry), places the rig's joints with
`kinematics.rig_points` (platform centre by forward kinematics) and draws, frame by frame, the
base, the three limbs, the platform and the path of its centre against the reference path, beside
the platform coordinates over time. Geometry comes from the rig configuration (the bag holds
angles, not lengths); where the bag holds the simulator's /platform/position, the rig file's
forward kinematics must give it back (`check_rig`), or the picture would be of another rig.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from maryland_sim.bags.analysis import AnalysisError, load_bag
from maryland_sim.base.config import Rig
from maryland_sim.loop.runner import platform_positions
from maryland_sim.model.kinematics import rig_points

#: Defaults: the paper's 30 s run as a 15 s animation of 150 frames.
DEFAULT_FPS = 10.0
DEFAULT_SPEED = 2.0
MAX_FRAMES = 2000
FORMATS = ("gif", "mp4")
#: How far [m] the rig file's platform may be from the recorded one: round-off only.
RIG_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Motion:
    """The recorded motion at the frames to draw: times [s], angles and platform positions."""

    t: np.ndarray               # (f,) s
    theta: np.ndarray           # (f, 3) rad
    M: np.ndarray               # (f, 3) m, FK of theta
    M_ref: np.ndarray           # (f, 3) m, FK of the reference angles
    path: np.ndarray            # (n, 3) m, the platform centre at every recorded step
    path_ref: np.ndarray        # (n, 3) m
    t_all: np.ndarray           # (n,) s
    controllers: tuple          # the controllers each limb ran, in order
    rig_checked: bool = False   # the rig's platform matched the bag's /platform/position


def frame_steps(n: int, period: float, fps: float, speed: float,
                max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Indices of the recorded steps to draw: one frame every speed / fps seconds of sim time."""
    if not (math.isfinite(fps) and fps > 0):
        raise AnalysisError(f"--fps: expected a positive number of frames per second, got {fps}")
    if not (math.isfinite(speed) and speed > 0):
        raise AnalysisError(f"--speed: expected a positive factor of real time, got {speed}")
    every = speed / (fps * period)               # recorded steps per frame
    count = int(math.floor((n - 1) / every)) + 1 if n else 0
    if count > max_frames:
        raise AnalysisError(f"{count} frames at {fps:g} fps and speed {speed:g}: more than "
                            f"{max_frames}; lower --fps or raise --speed")
    return np.minimum(np.round(np.arange(count) * every).astype(np.int64), n - 1)


def recorded_motion(bag: str | Path, rig: Rig, fps: float = DEFAULT_FPS,
                    speed: float = DEFAULT_SPEED, rig_file: str | Path = "the rig") -> Motion:
    """The motion of a bag at the frames an animation at `fps` and `speed` x real time draws,
    with `rig` (read from `rig_file`) checked against the recording (`check_rig`)."""
    series, info = load_bag(bag, platform=True)
    missing = [i for i in (1, 2, 3) if i not in series or len(series[i]) == 0]
    if missing:
        raise AnalysisError(f"{bag}: no recorded steps of limb {', '.join(map(str, missing))}: "
                            "an animation needs the error topics of all three limbs")
    n = min(len(series[i]) for i in (1, 2, 3))
    theta = np.stack([series[i].position[:n] for i in (1, 2, 3)], axis=1)
    theta_ref = np.stack([series[i].reference[:n] for i in (1, 2, 3)], axis=1)
    p = rig.vector()
    path, path_ref = platform_positions(p, theta), platform_positions(p, theta_ref)
    checked = check_rig(series[1].step[:n], path, info, rig_file)
    k = frame_steps(n, info.period, fps, speed)
    controllers = tuple("/".join(dict.fromkeys(str(c) for c in series[i].controller[:n]))
                        for i in (1, 2, 3))
    return Motion(series[1].t[k], theta[k], path[k], path_ref[k], path, path_ref,
                  series[1].t[:n], controllers, checked)


def check_rig(steps: np.ndarray, path: np.ndarray, info, rig_file: str | Path) -> bool:
    """Whether the bag's /platform/position could be checked against `path`, the platform the
    rig (read from `rig_file`) puts at the recorded angles of `steps`; AnalysisError if they
    differ beyond round-off: the rig file is not the one the run was recorded with."""
    if "position" not in info.platform:
        return False
    t, xyz = info.platform["position"]
    recorded_steps = np.round(np.asarray(t) / info.period).astype(np.int64)
    _, mine, theirs = np.intersect1d(steps, recorded_steps, return_indices=True)
    if mine.size == 0:
        return False
    gap = np.linalg.norm(path[mine] - xyz[theirs], axis=1)
    off = ~(gap <= RIG_TOLERANCE)                 # NaN (cannot assemble) counts as off
    if np.any(off):
        worst = np.nanmax(gap) if np.any(np.isfinite(gap)) else float("nan")
        raise AnalysisError(
            f"--rig {rig_file}: not the rig this bag was recorded with: at {np.count_nonzero(off)}"
            f" of {mine.size} steps its platform is off the recorded platform/position (up to "
            f"{worst * 1e3:.3g} mm); give the rig file of the run")
    return True


def animate_bag(bag: str | Path, out: str | Path, rig: Rig, fps: float = DEFAULT_FPS,
                speed: float = DEFAULT_SPEED, rig_file: str | Path = "the rig",
                warn: Callable[[str], None] | None = None) -> Path:
    """Write the animation of a recorded run to `out` (.gif, or .mp4 where ffmpeg exists).
    A rig other than the recorded one is an AnalysisError; a bag that cannot tell is said to
    `warn` (one line)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import animation

    out = Path(out)
    fmt = out.suffix.lower().lstrip(".")
    if fmt not in FORMATS:
        raise AnalysisError(f"{out}: expected a .gif or .mp4 file name")
    if fmt == "mp4" and not animation.FFMpegWriter.isAvailable():
        raise AnalysisError(f"{out}: writing MP4 needs ffmpeg on PATH (apt-get install ffmpeg); "
                            "a .gif needs nothing more")
    motion = recorded_motion(bag, rig, fps, speed, rig_file)
    if not motion.rig_checked and warn is not None:
        warn(f"{bag} holds no platform/position to check {rig_file} against; drawn with that "
             "rig's geometry as given")
    if len(motion.t) == 0:
        raise AnalysisError(f"{bag}: the bag holds no complete step to draw")
    p = rig.vector()

    fig = plt.figure(figsize=(9.6, 4.8), dpi=80)
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    axc = fig.add_subplot(1, 2, 2)
    _frame_rig(ax, rig)
    ax.plot(*motion.path_ref.T, color="0.6", lw=1.0, ls="--", label="reference path")
    trace, = ax.plot([], [], [], color="tab:purple", lw=1.5, label="platform centre")
    base = rig_points(p, motion.M[0], motion.theta[0])["U"]
    ax.plot(*np.vstack([base, base[:1]]).T, color="k", lw=2.0)
    links = [ax.plot([], [], [], color="tab:blue", lw=3.0)[0] for _ in range(3)]
    rods = [ax.plot([], [], [], color="tab:olive", lw=1.5)[0] for _ in range(3)]
    platform, = ax.plot([], [], [], color="tab:green", lw=2.5)
    ax.legend(loc="upper left", fontsize=7)
    title = ax.set_title("")
    cursor = _plot_offsets(axc, motion, rig)
    fig.suptitle("controllers per limb: " + ", ".join(motion.controllers), fontsize=9)
    fig.tight_layout()
    start = int(np.searchsorted(motion.t_all, motion.t[0]))

    def draw(f: int) -> None:
        """Set the artists to frame `f`."""
        pts = rig_points(p, motion.M[f], motion.theta[f])
        for i in range(3):
            links[i].set_data_3d(*np.vstack([pts["U"][i], pts["V"][i]]).T)
            rods[i].set_data_3d(*np.vstack([pts["V"][i], pts["W"][i]]).T)
        platform.set_data_3d(*np.vstack([pts["W"], pts["W"][:1]]).T)
        upto = int(np.searchsorted(motion.t_all, motion.t[f], side="right"))
        trace.set_data_3d(*motion.path[start:upto].T)
        cursor.set_xdata([motion.t[f], motion.t[f]])
        title.set_text(f"t = {motion.t[f]:6.2f} s")

    rate = max(1, round(fps))           # the writers take whole frames per second
    writer = (animation.PillowWriter(fps=rate) if fmt == "gif"
              else animation.FFMpegWriter(fps=rate))
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        # each frame drawn once, by the writer's grab (FuncAnimation.save draws each one more
        # time on the way)
        with writer.saving(fig, str(out), fig.dpi):
            for f in range(len(motion.t)):
                draw(f)
                writer.grab_frame()
    except OSError as exc:
        raise AnalysisError(f"{out}: cannot write: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
    return out


def _frame_rig(ax, rig: Rig) -> None:
    """Limits, view and axis labels of the 3D axes the rig is drawn in (m)."""
    reach = rig.geometry.a + rig.geometry.l1
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_zlim(0.0, rig.home[2] + 0.1)
    ax.view_init(elev=18.0, azim=-20.0)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")


def _plot_offsets(axc, motion, rig: Rig):
    """The platform's x, y, z offsets from home over the run [m], the reference dashed; returns
    the time cursor the frames move."""
    for j, name in enumerate("xyz"):
        axc.plot(motion.t_all, motion.path_ref[:, j] - rig.home[j], color=f"C{j}", ls="--",
                 lw=0.8)
        axc.plot(motion.t_all, motion.path[:, j] - rig.home[j], color=f"C{j}", lw=1.2,
                 label=f"M{name} - M0{name}")
    cursor = axc.axvline(motion.t[0], color="k", lw=0.8)
    axc.set_xlabel("t [s]")
    axc.set_ylabel("platform offset from home [m] (dashed: reference)")
    axc.legend(loc="upper right", fontsize=7)
    return cursor
