"""Figures of the dance report: `plot_profile` (the performed velocity profile against the melody line), and
`save_figure` / `write_png`, which every PNG of the seeing layer is written through."""

from __future__ import annotations

from pathlib import Path

import matplotlib

# headless: figures are only ever written to files. The other seeing modules take `plt` from
# here, so the backend is chosen in one place before pyplot is first imported.
matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.ndimage import gaussian_filter1d  # noqa: E402

from service.store import atomic_path  # noqa: E402


def write_png(fig, path: Path, **savefig) -> None:
    """Write a matplotlib figure as a PNG atomically, then free it."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", **savefig)
    plt.close(fig)


def save_figure(fig, path: Path, title: str = "", **savefig) -> None:
    """Title, lay out and write a matplotlib figure as a PNG atomically, then free it."""
    if title:
        fig.axes[0].set_title(title, fontsize=10)
    fig.tight_layout()
    write_png(fig, path, **savefig)


def plot_profile(path: Path, speed_times, body_speed, beats, melody_line, eight_counts, title: str = "") -> None:
    """The seed's Figure 4.4: body speed and melody line over time, beats as light lines.

    Parameters
    ----------
    path : Path
        The PNG to write (atomically).
    speed_times, body_speed : array_like
        (T,) sample times (s) and the body's speed at them; the speed is smoothed over
        40 ms and normalised to its maximum.
    beats : array_like
        (B,) beat times (s), drawn as light lines.
    melody_line : array_like
        The melody line per beat, in [0, 1].
    eight_counts : array_like
        (P, 2) start and end times (s) of the eight-counts; starts drawn dashed.
    title : str
        The figure's title.
    """
    times = np.asarray(speed_times, dtype=float)
    speed = np.asarray(body_speed, dtype=float)
    if len(times) > 2:  # the raw 120 Hz speed jitters with every contact; 40 ms keeps the beats visible
        speed = gaussian_filter1d(speed, 0.04 / float(np.median(np.diff(times))))
    melody = np.asarray(melody_line, dtype=float)
    fig, ax = plt.subplots(figsize=(12, 3.6), dpi=100)
    for b in beats:
        ax.axvline(b, color="0.85", lw=0.6, zorder=0)
    for start, _ in eight_counts:
        ax.axvline(start, color="0.6", lw=0.9, ls="--", zorder=0)
    scale = speed.max() if speed.size and speed.max() > 0 else 1.0
    ax.plot(speed_times, speed / scale, color="tab:blue", lw=1.0, label="body speed (normalised, 40 ms smoothing)")
    ax.plot(beats[: len(melody)], melody, color="tab:orange", lw=1.6, label="melody line")
    ax.set_xlabel("time (s)")
    ax.set_ylim(0, 1.05)
    ax.set_xlim(0, max(float(speed_times[-1]) if len(speed_times) else 1.0, 1.0))
    ax.legend(loc="upper right", fontsize=8)
    save_figure(fig, path, title)
