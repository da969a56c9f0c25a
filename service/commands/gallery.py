"""`coactive coactivations` and `coactive babble-map`: seeing what motor babble found."""

from __future__ import annotations

import argparse
from pathlib import Path

from service.body.character import load
from service.commands import help_line
from service.dance.preparation import DanceOptions
from service.motion.babble import BabbleConfig
from service.motion.moves import ExplorationConfig
from service.progress import progress_bar
from service.seeing.babble_map import COLOUR_BY, MapSettings, babble_map
from service.seeing.gallery import GalleryError, GallerySettings, coactivation_gallery
from service.seeing.preview import PreviewError

ERRORS = (GalleryError, PreviewError)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 240x180, got {text!r}") from None
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(f"width and height must be at least 16, got {text!r}")
    return w, h


def _options(args):
    """The prepare options of the dance with the same flags, so both share one cached corpus."""
    return DanceOptions(babble=BabbleConfig(episodes=args.babble_episodes, seed=args.seed),
                        exploration=ExplorationConfig(count=args.moves, seed=args.seed), seed=args.seed)


def _common(p: argparse.ArgumentParser, default_folder: str) -> None:
    p.add_argument("character", help="built-in name (see `coactive characters`) or path to a character file")
    p.add_argument("--output-dir", "-o", type=Path, default=None, metavar="FOLDER",
                   help=f"folder to write into, created if missing (default: {default_folder})")
    p.add_argument("--k", "-k", type=int, default=8, help="how many top coactivations (default: %(default)s)")
    p.add_argument("--babble-episodes", type=int, default=BabbleConfig().episodes,
                   help="motor babble episodes; use the dance's value to reuse its cached corpus (default: %(default)s)")
    p.add_argument("--moves", type=int, default=ExplorationConfig().count,
                   help="move vocabulary size, part of the cache key shared with `dance` (the vocabulary is built "
                        "too on first use) (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed of the babble, the move exploration and the t-SNE (default: 0)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bars")


def _progress(args):
    return progress_bar(args.quiet)


def _folder(args, suffix: str) -> Path:
    if args.output_dir is not None:
        return args.output_dir

    return Path("out") / f"{load(args.character).name}-{suffix}"


def cmd_coactivations(args) -> int:
    ch = load(args.character)
    settings = GallerySettings(k=args.k, amplitude=args.amplitude, period=args.period, fps=args.fps,
                               phases=args.phases, tile=args.tile_size)
    gallery = coactivation_gallery(ch, _folder(args, "coactivations"), settings, _options(args), _progress(args))
    shown = ", ".join(f"C{i + 1} {s:.3g}" for i, s in enumerate(gallery.singular_values[: gallery.k]))
    print(f"{ch.name}: top {gallery.k} of {len(gallery.singular_values)} coactivations"
          f"{' (cached corpus)' if gallery.cached else ''}; singular values {shown}")
    print(f"  wrote {gallery.png} and {len(gallery.clips)} USD clips in {gallery.png.parent}")
    return 0


def cmd_babble_map(args) -> int:
    ch = load(args.character)
    settings = MapSettings(colour_by=args.colour_by, k=args.k, max_poses=args.max_poses,
                           perplexity=args.perplexity, seed=args.seed)
    result = babble_map(ch, _folder(args, "babble-map"), settings, _options(args), _progress(args))
    print(f"{ch.name}: t-SNE of {len(result.index)} babble poses, coloured by {args.colour_by}")
    print(f"  wrote {result.png}")
    return 0


def register(subparsers) -> None:
    g = GallerySettings()
    p = subparsers.add_parser(
        "coactivations", help=help_line("coactivations"),
        description="Excite each of the character's top-k coactivations (from its cached motor babble) with a "
                    "sinusoid a(t) = A sin(2πt/period)/√m, m the corpus' pose count, and apply the joint targets "
                    "u = a·C_i kinematically (no dynamics). Writes coactivation_NN.usda (one period each) and "
                    "coactivations.png (rows: coactivations, columns: phases) with the singular-value spectrum "
                    "beside it. The first run babbles and builds the vocabulary as `dance` does (cached).")
    _common(p, "out/CHARACTER-coactivations")
    p.add_argument("--amplitude", "-a", type=float, default=g.amplitude,
                   help="A: excitation in standard deviations of the babble along each coactivation; the same for "
                        "all, so lower ranks move less (default: %(default)s)")
    p.add_argument("--period", type=float, default=g.period, help="seconds of one cycle, one clip (default: %(default)s)")
    p.add_argument("--fps", type=float, default=g.fps, help="frame rate of the USD clips (default: %(default)s)")
    p.add_argument("--phases", type=int, default=g.phases, help="filmstrip columns over one cycle (default: %(default)s)")
    p.add_argument("--tile-size", type=_size, default=g.tile, metavar="WxH",
                   help=f"size of each filmstrip picture (default: {g.tile[0]}x{g.tile[1]})")
    p.set_defaults(func=cmd_coactivations)

    s = MapSettings()
    p = subparsers.add_parser(
        "babble-map", help=help_line("babble-map"),
        description="Embed the character's (cached) motor-babble poses in 2-D with t-SNE (scikit-learn, seeded) and "
                    "write babble_map.png. Colour by episode, or by dominant coactivation: the top-k coactivation "
                    "with the largest |projection| of the pose onto its direction.")
    _common(p, "out/CHARACTER-babble-map")
    p.add_argument("--colour-by", "--color-by", choices=COLOUR_BY, default=s.colour_by,
                   help="what the colours show (default: %(default)s)")
    p.add_argument("--max-poses", type=int, default=s.max_poses,
                   help="map at most this many poses, a seeded subsample (t-SNE is quadratic) (default: %(default)s)")
    p.add_argument("--perplexity", type=float, default=s.perplexity,
                   help="t-SNE perplexity, capped at a third of the poses mapped (default: %(default)s)")
    p.set_defaults(func=cmd_babble_map)
