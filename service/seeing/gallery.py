"""A gallery of what motor babble found: each top coactivation excited on its own (seed Figures 3.3-3.9).

`coactivation_gallery(character, out_dir)` writes one USD clip per top coactivation,
excited by a sinusoid over one period and applied kinematically, and a PNG filmstrip
beside the singular-value spectrum. The excitation's scale is in docs/design/seeing.md.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from exporters.usd import Clip, write_clip
from service.body.character import Character
from service.body.physics import World
from service.dance.preparation import DanceOptions, prepare
from service.motion.coactivation import Coactivations
from service.progress import silent
from service.seeing.plots import plt, write_png
from service.seeing.render import Scene

CLEARANCE = 0.001  # m between the lowest link and the ground


class GalleryError(ValueError):
    """Gallery or babble-map settings or an output folder that cannot be used; the message says which."""


@dataclass(frozen=True)
class GallerySettings:
    k: int = 8
    amplitude: float = 2.0  # A, in standard deviations of the babble along each coactivation
    period: float = 2.0  # seconds of one excitation cycle
    fps: float = 30.0
    phases: int = 6  # filmstrip columns, evenly over one period
    tile: tuple[int, int] = (240, 180)  # filmstrip picture size (width, height)


@dataclass
class Gallery:
    clips: list[Path]
    png: Path
    singular_values: np.ndarray
    k: int
    cached: bool
    paths: list[Path] = field(default_factory=list)  # every file written, clips first


def check_folder(folder: Path) -> Path:
    """Create an output folder if missing; fail with one line if it cannot hold our files."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise GalleryError(f"cannot write into {folder}: it is a file, not a folder")
    parent = folder if folder.exists() else next((p for p in folder.parents if p.exists()), Path("."))
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise GalleryError(f"cannot write into {folder}: {parent} is not writable (choose another output folder)")
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def excitation(settings: GallerySettings, corpus_size: int) -> np.ndarray:
    """(F,) excitation a(t) over one period, F = period·fps frames (the cycle's end is its start)."""
    frames = max(2, round(settings.period * settings.fps))
    t = np.arange(frames) / settings.fps
    return settings.amplitude * np.sin(2 * np.pi * t / settings.period) / np.sqrt(max(corpus_size, 1))


def apply_kinematically(character: Character, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World link frames (F, L, 3), (F, L, 4) of joint poses (F, d) set directly, clipped to the joint limits.

    The root stays put above the origin; the whole clip is lifted by one amount so that
    its lowest moment just clears the ground, rather than bobbing frame by frame.
    """
    positions, orientations, lowest = [], [], []
    lift = 10.0 * (1.0 + character.root_height)  # high enough that set_pose never lifts a frame itself
    with World(character) as world:
        links = [-1] + world.joint_ids
        for pose in poses:
            world.set_pose(pose, root_height=lift)
            p, q = world.link_frames()
            positions.append(p)
            orientations.append(q)
            lowest.append(min(world.client.getAABB(world.body, i)[0][2] for i in links))
    positions = np.array(positions)
    positions[..., 2] += CLEARANCE - min(lowest)
    return positions, np.array(orientations)


def coactivation_motion(character: Character, coacts: Coactivations, index: int, settings: GallerySettings,
                        corpus_size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint poses (F, d) and link frames of coactivation `index` (0 = top) excited over one period."""
    a = excitation(settings, corpus_size)
    poses = a[:, None] * coacts.basis[index][None, :]
    positions, orientations = apply_kinematically(character, poses)
    return poses, positions, orientations


def coactivation_gallery(character: Character, out_dir: str | os.PathLike, settings: GallerySettings = GallerySettings(),
                         options=None, progress=None) -> Gallery:
    """Write coactivation_NN.usda per top-k coactivation and coactivations.png into `out_dir`.

    Parameters
    ----------
    character : Character
        The body whose babble is shown.
    out_dir : str or os.PathLike
        The folder to write into; created when missing.
    settings : GallerySettings
        How many coactivations, the excitation's amplitude and period, the frame rate,
        and the filmstrip's columns and picture size.
    options : DanceOptions, optional
        The dance's options: the corpus and coactivations come from
        `service.dance.preparation.prepare`, so they are the dance's own, cached under the
        same key when `options` match the dance's (default: the dance's defaults).
    progress : Progress, optional
        Called with ("babble", ...), ("moves", ...) while preparing and ("gallery", i, k).

    Returns
    -------
    Gallery
        The clips, the PNG, the singular values, k, and whether the corpus came from the cache.

    Raises
    ------
    GalleryError
        For settings or a folder that cannot be used.
    """
    _check_settings(settings)
    progress = progress or silent
    folder = check_folder(Path(out_dir))
    artifacts = prepare(character, options or DanceOptions(), progress)
    coacts, m = artifacts.coactivations, len(artifacts.corpus.poses)
    k = min(settings.k, len(coacts.singular_values))
    clips, strips = [], []
    columns = np.linspace(0, round(settings.period * settings.fps), settings.phases, endpoint=False).round().astype(int)
    with Scene(character, *settings.tile) as scene:
        rest = None
        for i in range(k):
            _, positions, orientations = coactivation_motion(character, coacts, i, settings, m)
            path = folder / f"coactivation_{i + 1:02d}.usda"
            clip = Clip(fps=settings.fps, link_names=[l.name for l in character.links],
                        positions=positions, orientations=orientations)
            write_clip(path, character, clip, name=f"{character.name}_coactivation_{i + 1}", layer_data={
                "coactivation": i + 1, "singular_value": float(coacts.singular_values[i]),
                "amplitude": settings.amplitude, "period": settings.period, "corpus_poses": m,
            })
            clips.append(path)
            if rest is None:  # one camera target for the whole gallery, so rows compare
                rest = positions[0].mean(axis=0)
            row = []
            for c in columns:
                scene.pose(positions[c], orientations[c])
                row.append(scene.draw(rest))
            strips.append(row)
            progress("gallery", i + 1, k)
    png = folder / "coactivations.png"
    plot_gallery(png, strips, coacts, k, columns / settings.fps, settings.period,
                 title=f"{character.name}: top {k} coactivations of {m} babble poses, A = {settings.amplitude:g}")
    return Gallery(clips=clips, png=png, singular_values=coacts.singular_values, k=k, cached=artifacts.cached,
                   paths=[*clips, png])


def _check_settings(s: GallerySettings) -> None:
    if s.k < 1:
        raise GalleryError(f"k must be at least 1, got {s.k}")
    if not (np.isfinite(s.amplitude) and s.amplitude > 0):
        raise GalleryError(f"amplitude must be a positive number, got {s.amplitude}")
    if not (np.isfinite(s.period) and s.period > 0) or not (np.isfinite(s.fps) and s.fps > 0):
        raise GalleryError(f"period and fps must be positive, got {s.period} s and {s.fps} fps")
    if s.phases < 1 or s.phases > round(s.period * s.fps):
        raise GalleryError(f"phases must be between 1 and the {round(s.period * s.fps)} frames of a period, got {s.phases}")
    if min(s.tile) < 16:
        raise GalleryError(f"picture size must be at least 16x16, got {s.tile[0]}x{s.tile[1]}")


def plot_gallery(path: Path, strips: list[list[np.ndarray]], coacts: Coactivations, k: int, phase_times: np.ndarray,
                 period: float, title: str = "") -> None:
    """Filmstrip (rows = coactivations, columns = phases) with the singular-value spectrum beside it."""
    rows, cols = len(strips), len(strips[0])
    h, w = strips[0][0].shape[:2]
    film = np.concatenate([np.concatenate(row, axis=1) for row in strips], axis=0)
    strip_width = 1.6 * cols * w / h
    fig = plt.figure(figsize=(strip_width + 5.5, max(1.6 * rows, 4.0) + 0.8), dpi=100)
    grid = fig.add_gridspec(1, 2, width_ratios=[strip_width, 5.0], wspace=0.12)
    ax = fig.add_subplot(grid[0])
    ax.imshow(film, interpolation="nearest")
    ax.set_xticks((np.arange(cols) + 0.5) * w, [f"{360 * t / period:.0f}°" for t in phase_times], fontsize=8)
    ax.set_yticks((np.arange(rows) + 0.5) * h, [f"C{i + 1}\nσ={coacts.singular_values[i]:.3g}" for i in range(rows)],
                  fontsize=8)
    ax.tick_params(length=0)
    ax.set_xlabel("phase of the excitation")
    for i in range(1, rows):
        ax.axhline(i * h - 0.5, color="white", lw=1.5)
    s = coacts.singular_values
    spec = fig.add_subplot(grid[1])
    n = np.arange(1, len(s) + 1)
    spec.bar(n, s, color=["tab:orange" if i < k else "0.7" for i in range(len(s))])
    spec.set_yscale("log" if s.min() > 0 and s.max() / s.min() > 50 else "linear")
    spec.set_xlabel("coactivation (ranked)")
    spec.set_ylabel("singular value σ")
    spec.set_title("singular-value spectrum (shown: orange)", fontsize=9)
    share = spec.twinx()
    share.plot(n, 100 * coacts.explained(), color="tab:blue", marker=".", lw=1)
    share.set_ylabel("cumulative energy (%)", color="tab:blue")
    share.set_ylim(0, 101)
    if title:
        fig.suptitle(title, fontsize=10)
    write_png(fig, path, bbox_inches="tight")
