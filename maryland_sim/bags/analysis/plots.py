"""PNGs of one analysed bag: tracking (theta vs theta_ref per limb, the platform's x/y/z vs its
reference if recorded), errors, voltages (the steps reported saturated marked) and the
controller in use over time, each with the limb's controller segments shaded."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from maryland_sim.bags.analysis.report import BagAnalysis, SegmentReport
from maryland_sim.bags.plot_style import colour
from maryland_sim.loop.metrics import RAD2DEG

#: Lines longer than this are drawn as their min/max envelope over as many bins (a figure is
#: ~1000 px wide): the picture is the same, spikes included, and plotting stays fast.
PLOT_BINS = 1000


def _envelope(t: np.ndarray, y: np.ndarray, bins: int = PLOT_BINS):
    """(t, y) decimated to the min and max of each of `bins` bins, in time order."""
    n = y.size
    if n <= 2 * bins:
        return t, y
    edges = np.linspace(0, n, bins + 1).astype(np.int64)
    lo = np.minimum.reduceat(y, edges[:-1])
    hi = np.maximum.reduceat(y, edges[:-1])
    idx_lo = edges[:-1] + np.array([np.argmin(y[a:b]) for a, b in zip(edges[:-1], edges[1:])])
    idx_hi = edges[:-1] + np.array([np.argmax(y[a:b]) for a, b in zip(edges[:-1], edges[1:])])
    first = idx_lo <= idx_hi
    ti = np.where(first, idx_lo, idx_hi), np.where(first, idx_hi, idx_lo)
    yi = np.where(first, lo, hi), np.where(first, hi, lo)
    tt = np.column_stack([t[ti[0]], t[ti[1]]]).ravel()
    yy = np.column_stack(yi).ravel()
    return tt, yy


def _line(ax, t, y, *args, **kw):
    ax.plot(*_envelope(np.asarray(t), np.asarray(y, dtype=float)), *args, **kw)


def _shade(ax, segments: list[SegmentReport], label: bool = False) -> None:
    """Shade the controller segments of a limb on an axis (with their names: `label`)."""
    for seg in segments:
        t0, t1 = seg.t_start, seg.t_end
        color = colour(seg.controller)
        ax.axvspan(t0, t1, color=color, alpha=0.08, lw=0)
        if label:
            ax.text((t0 + t1) / 2, 0.5, seg.controller, transform=ax.get_xaxis_transform(),
                    ha="center", va="center", fontsize=9, color=color)


class _Pages:
    """The figures of one bag: stacked axes titled by the bag's name, saved as PNGs in one
    folder with fixed margins (`paths`: what was written)."""

    def __init__(self, plt, out: Path, title: str):
        self.plt, self.out, self.title = plt, out, title
        self.paths: list[Path] = []

    def figure(self, rows: int, what: str):
        fig, axes = self.plt.subplots(rows, 1, sharex=True, figsize=(10, 2.4 * rows + 0.6),
                                      squeeze=False)
        fig.suptitle(f"{self.title}: {what}")
        return fig, axes[:, 0]

    def save(self, fig, name: str) -> None:
        fig.axes[-1].set_xlabel("t [s]")
        h = fig.get_figheight()           # fixed margins: tight_layout would draw it twice
        fig.subplots_adjust(left=0.09, right=0.98, bottom=0.55 / h, top=1 - 0.45 / h,
                            hspace=0.12)
        p = self.out / name
        fig.savefig(p, dpi=100)
        self.plt.close(fig)
        self.paths.append(p)


def _tracking(pages: _Pages, series: dict, segments: dict) -> None:
    fig, axes = pages.figure(len(segments), "tracking of the actuated joints")
    for ax, i in zip(axes, segments):
        s = series[i]
        _line(ax, s.t, np.degrees(s.reference), "k--", lw=1, label=r"$\theta_{ref}$")
        _line(ax, s.t, np.degrees(s.position), lw=1, label=r"$\theta$")
        ax.set_ylabel(f"limb {i} [deg]")
        _shade(ax, segments[i])
        ax.legend(loc="upper right", fontsize=8)
    pages.save(fig, "tracking.png")


def _platform(pages: _Pages, platform: dict) -> None:
    fig, axes = pages.figure(3, "platform position vs reference")
    for k, (ax, axis) in enumerate(zip(axes, "xyz")):
        if "reference" in platform:
            t, xyz = platform["reference"]
            _line(ax, t, xyz[:, k] * 1e3, "k--", lw=1, label="reference")
        if "position" in platform:
            t, xyz = platform["position"]
            _line(ax, t, xyz[:, k] * 1e3, lw=1, label="position")
        ax.set_ylabel(f"{axis} [mm]")
        ax.legend(loc="upper right", fontsize=8)
    pages.save(fig, "platform.png")


def _errors(pages: _Pages, series: dict, segments: dict) -> None:
    fig, axes = pages.figure(len(segments), "tracking error")
    for ax, i in zip(axes, segments):
        s = series[i]
        _line(ax, s.t, s.error * RAD2DEG, lw=1)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"e{i} [deg]")
        _shade(ax, segments[i])
    pages.save(fig, "errors.png")


def _voltages(pages: _Pages, series: dict, segments: dict) -> None:
    fig, axes = pages.figure(len(segments), "armature voltage (applied)")
    for ax, i in zip(axes, segments):
        s = series[i]
        _line(ax, s.t, s.voltage, lw=1)
        if np.any(s.saturated):
            ax.plot(s.t[s.saturated], s.voltage[s.saturated], "r.", ms=2, label="saturated")
            ax.legend(loc="upper right", fontsize=8)
        ax.set_ylabel(f"u{i} [V]")
        _shade(ax, segments[i])
    pages.save(fig, "voltages.png")


def _controllers(pages: _Pages, series: dict, segments: dict) -> None:
    fig, axes = pages.figure(len(segments), "controller in use")
    for ax, i in zip(axes, segments):
        s = series[i]
        ax.step(s.t, s.epoch, where="post", lw=1, color="k")
        ax.set_ylabel(f"limb {i} epoch")
        ax.set_ylim(-0.5, max(1, int(s.epoch.max()) if s.epoch.size else 1) + 0.5)
        _shade(ax, segments[i], label=True)
    pages.save(fig, "controllers.png")


def plot(analysis: BagAnalysis, out_dir: str | Path) -> list[Path]:
    """PNGs of one bag in `out_dir` (tracking, platform if recorded, errors, voltages,
    controllers; none when no limb has a step); returns the paths written."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    series, info = analysis.series, analysis.info
    segments = {i: analysis.report.limbs[i].segments for i in sorted(series) if len(series[i])}
    if not segments:
        return []
    pages = _Pages(plt, out, Path(info.path).name)
    _tracking(pages, series, segments)
    if info.platform:
        _platform(pages, info.platform)
    _errors(pages, series, segments)
    _voltages(pages, series, segments)
    _controllers(pages, series, segments)
    return pages.paths
