"""A map of the babble corpus: a 2-D t-SNE embedding of its poses (seed Figures 3.3, 3.7).

`babble_map(character, out_dir)` embeds the character's babble corpus (`embed`) and
writes babble_map.png, the poses coloured by episode or by dominant coactivation
(`dominant_coactivation`). Large corpora are subsampled (seeded) to `max_poses`, since
t-SNE's cost grows with the square of the count. More in docs/design/seeing.md.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sklearn.manifold import TSNE
from threadpoolctl import threadpool_limits

from service.body.character import Character
from service.dance.preparation import DanceOptions, prepare
from service.motion.coactivation import Coactivations
from service.progress import silent
from service.seeing.gallery import GalleryError, check_folder
from service.seeing.plots import plt, save_figure

COLOUR_BY = ("episode", "coactivation")


@dataclass(frozen=True)
class MapSettings:
    colour_by: str = "coactivation"
    k: int = 8  # coactivations considered for the dominant one
    max_poses: int = 1500
    perplexity: float = 30.0
    seed: int = 0


@dataclass
class BabbleMap:
    coords: np.ndarray  # (p, 2) t-SNE coordinates
    index: np.ndarray  # (p,) row of each mapped pose in the corpus
    episode: np.ndarray  # (p,)
    dominant: np.ndarray  # (p,) 0-based index of the dominant coactivation
    png: Path | None = None


def dominant_coactivation(poses: np.ndarray, coacts: Coactivations, k: int) -> np.ndarray:
    """(m,) index of the top-k coactivation with the largest |projection| of each pose on its unit direction."""
    c = coacts.matrix(min(k, len(coacts.singular_values)))
    norm = np.linalg.norm(c, axis=1, keepdims=True)
    directions = np.divide(c, norm, out=np.zeros_like(c), where=norm > 0)
    return np.abs(np.asarray(poses) @ directions.T).argmax(axis=1)


def embed(corpus, coacts: Coactivations, settings: MapSettings = MapSettings()) -> BabbleMap:
    """t-SNE of (a seeded subsample of) the corpus' poses."""
    _check(settings)
    m = len(corpus.poses)
    if m < 3:
        raise GalleryError(f"the babble corpus holds {m} poses; a map needs at least 3")
    rng = np.random.default_rng(settings.seed)
    index = np.sort(rng.choice(m, settings.max_poses, replace=False)) if m > settings.max_poses else np.arange(m)
    poses = corpus.poses[index]
    perplexity = min(settings.perplexity, (len(index) - 1) / 3)
    # one thread: on a busy machine OpenMP's spinning threads slow the embedding down many times over
    with threadpool_limits(1):
        coords = TSNE(n_components=2, perplexity=perplexity, init="pca",
                      random_state=settings.seed).fit_transform(poses)
    return BabbleMap(coords=coords, index=index, episode=corpus.episode[index],
                     dominant=dominant_coactivation(poses, coacts, settings.k))


def _check(s: MapSettings) -> None:
    if s.colour_by not in COLOUR_BY:
        raise GalleryError(f"colour by must be one of {COLOUR_BY}, got {s.colour_by!r}")
    if s.k < 1:
        raise GalleryError(f"k must be at least 1, got {s.k}")
    if s.max_poses < 3:
        raise GalleryError(f"max poses must be at least 3, got {s.max_poses}")
    if not s.perplexity > 0:
        raise GalleryError(f"perplexity must be positive, got {s.perplexity}")


def babble_map(character: Character, out_dir: str | os.PathLike, settings: MapSettings = MapSettings(),
               options=None, progress=None) -> BabbleMap:
    """Embed the character's (cached) babble corpus and write babble_map.png into `out_dir`.

    Parameters
    ----------
    character : Character
        The body whose babble is mapped.
    out_dir : str or os.PathLike
        The folder to write into; created when missing.
    settings : MapSettings
        Colouring ("episode" or "coactivation"), the coactivations considered, the most
        poses embedded, t-SNE's perplexity and the seed.
    options : DanceOptions, optional
        The dance's options: the corpus comes from `service.dance.preparation.prepare`,
        cached under the dance's key when they match (default: the dance's defaults).
    progress : Progress, optional
        Called while the corpus is prepared.

    Returns
    -------
    BabbleMap
        The coordinates, the corpus rows mapped, their episodes and dominant
        coactivations, and the PNG written.

    Raises
    ------
    GalleryError
        For settings or a folder that cannot be used, or a corpus of fewer than 3 poses.
    """
    _check(settings)
    folder = check_folder(Path(out_dir))
    artifacts = prepare(character, options or DanceOptions(), progress or silent)
    result = embed(artifacts.corpus, artifacts.coactivations, settings)
    result.png = folder / "babble_map.png"
    plot_map(result.png, result, settings.colour_by,
             title=f"{character.name}: t-SNE of {len(result.index)} of {len(artifacts.corpus.poses)} babble poses")
    return result


def plot_map(path: Path, result: BabbleMap, colour_by: str, title: str = "") -> None:
    """Scatter the map's points coloured by episode or by dominant coactivation, and write the PNG."""
    fig, ax = plt.subplots(figsize=(7.5, 6.5), dpi=100)
    x, y = result.coords.T
    if colour_by == "episode":
        points = ax.scatter(x, y, c=result.episode, cmap="viridis", s=8, linewidths=0)
        fig.colorbar(points, ax=ax, label="babble episode")
    else:
        cmap = plt.get_cmap("tab10" if result.dominant.max() < 10 else "tab20")
        for i in np.unique(result.dominant):
            sel = result.dominant == i
            ax.scatter(x[sel], y[sel], color=cmap(i % cmap.N), s=8, linewidths=0, label=f"C{i + 1}")
        ax.legend(title="dominant coactivation", fontsize=8, markerscale=2, loc="best")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlabel("t-SNE 1")
    ax.set_ylabel("t-SNE 2")
    save_figure(fig, path, title)
