"""`coactive`: the command line over the pipeline.

Every failure an animator can cause (a bad song, an unknown character, an unwritable
output) ends in one line on stderr that names the problem, and a non-zero exit.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from service.progress import progress_bar

EXIT_USAGE = 2
EXIT_INPUT = 3


def _summary(report: dict) -> str:
    lines = [
        f"{report['character']} dancing to {Path(report['song']).name}",
        f"  tempo {report['tempo']:.1f} BPM, {report['duration']:.1f} s, {len(report['eight_counts'])} eight-counts, "
        f"vocabulary of {report['vocabulary_size']} moves{' (cached)' if report['artifacts_cached'] else ''}",
        "  moves per eight-count: " + " ".join(str(c["move"]) for c in report["eight_counts"]),
    ]
    if report["fell"]:
        lines.append(f"  FELL at {report['fall_time']:.2f} s: {report['fall_reason']}")
    else:
        lines.append("  stayed on its feet for the whole song")
    lines.append(f"  beat alignment score {report['beat_alignment_score']:.3f} (sigma 50 ms), "
                 f"lag compensation {report['lag_compensation'] * 1000:.0f} ms"
                 + (f" (each move its own: {1000 * min(leads):.0f}-{1000 * max(leads):.0f} ms)"
                    if (leads := [c["lead"] for c in report["eight_counts"] if "lead" in c]) else ""))
    lines.append(f"  controller: {report.get('controller', 'open-loop beat clock')}")
    lines.append("  timings: " + ", ".join(f"{k} {v:.2f} s" for k, v in report["timings"].items()))
    lines.append("  wrote " + ", ".join(report["outputs"].values()))
    return "\n".join(lines)


def _size(text: str) -> tuple[int, int]:
    """WxH, e.g. 640x360, as (width, height)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 640x360, got {text!r}") from None
    if w < 16 or h < 16 or w % 2 or h % 2:
        raise argparse.ArgumentTypeError(f"width and height must be even and at least 16, got {text!r}")
    return w, h


def cmd_dance(args) -> int:
    from service.motion.babble import BabbleConfig
    from service.motion.moves import ExplorationConfig
    from service.dance.preparation import DanceOptions
    from service.pipeline import dance

    options = DanceOptions(
        babble=BabbleConfig(episodes=args.babble_episodes, seed=args.seed, workers=args.workers),
        exploration=ExplorationConfig(count=args.moves, seed=args.seed),
        beam_width=args.beam_width,
        fps=args.fps,
        seed=args.seed,
    )
    report = dance(args.song, args.character, args.output, options, progress_bar(args.quiet), preview=args.preview,
                   preview_fps=args.preview_fps, preview_size=args.preview_size, controller=args.controller,
                   vocabulary=args.vocabulary)
    for warning in report.get("character_warnings", []):
        print(f"coactive: warning: {warning}", file=sys.stderr)
    print(_summary(report))
    return 1 if report["fell"] and args.fail_on_fall else 0


def cmd_analyze(args) -> int:
    from service.music.analysis import analyze

    analysis = analyze(args.song)
    data = analysis.to_dict()
    if args.json:
        print(json.dumps(data))
    else:
        print(f"{args.song}: tempo {data['tempo']:.1f} BPM, {len(data['beats'])} beats, "
              f"{len(data['eight_counts'])} eight-counts, {len(set(data['segments']))} section labels")
    return 0


def cmd_demo_song(args) -> int:
    from service.music.songgen import write_demo_song

    song = write_demo_song(args.output, seed=args.seed)
    print(f"wrote {args.output}: {len(song.beats)} beats, {len(song.y) / song.sr:.1f} s")
    return 0


def cmd_characters(args) -> int:
    from service.body.character import builtin_names, load

    for name in builtin_names():
        ch = load(name)
        print(f"{name}: {len(ch.links)} links, {len(ch.joints)} joints, {ch.dof_count} DOF. {ch.description}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from service.motion.babble import BabbleConfig
    from service.motion.moves import ExplorationConfig

    parser = argparse.ArgumentParser(
        prog="coactive",
        description="Make physically simulated characters dance to any song, without motion capture.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("dance", help="choreograph and perform a song; write a USD clip, a JSON report and a PNG",
                       description="Analyse SONG, choreograph one move per eight-count, perform it in physics and "
                                   "write OUTPUT (.usda/.usdc) with OUTPUT.json and OUTPUT.png beside it. The "
                                   "character's babble corpus and move vocabulary are built on first use and "
                                   "cached under $COACTIVE_HOME (default ~/.coactive).")
    p.add_argument("song", help="audio file: wav, flac, ogg or mp3")
    p.add_argument("--character", "-c", default="salamander", help="built-in name, or the path to a character .json, URDF or MJCF file (default: salamander)")
    p.add_argument("--output", "-o", default="out/dance.usda", help="USD clip to write (default: out/dance.usda)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random process (default: 0)")
    p.add_argument("--moves", type=int, default=ExplorationConfig().count, help="size of the move vocabulary to build (default: %(default)s)")
    p.add_argument("--babble-episodes", type=int, default=BabbleConfig().episodes, help="motor babble episodes (default: %(default)s)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="processes for motor babble; the corpus is the same for any count (default: this machine's cores, %(default)s)")
    p.add_argument("--beam-width", type=int, default=8, help="beam width of the choreography search (default: 8)")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate of the USD clip (default: 30)")
    p.add_argument("--preview", metavar="OUT.mp4", type=Path, default=None,
                   help="also render the performance to this video (H.264 with the song, .mp4/.mov/.mkv); checked "
                        "before any work starts")
    p.add_argument("--preview-fps", type=float, default=30.0, metavar="FPS",
                   help="frame rate of the preview video (default: 30; 15 halves the frames to render)")
    p.add_argument("--preview-size", type=_size, default=(640, 360), metavar="WxH",
                   help="preview picture size, even numbers (default: 640x360; 320x180 renders about 4x faster)")
    p.add_argument("--controller", choices=("auto", "policy", "clock"), default="auto",
                   help="who keeps the character on the beat: its trained policy (policies/CHARACTER.pt, from "
                        "`coactive train-dance`), the open-loop beat clock, or auto: the policy when one was trained "
                        "on this vocabulary, else the clock (default: auto)")
    p.add_argument("--vocabulary", type=Path, default=None, metavar="FOLDER",
                   help="dance with a vocabulary saved by `coactive moves` instead of the cached one (no babble)")
    p.add_argument("--fail-on-fall", action="store_true", help="exit with status 1 when the character falls")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_dance)

    p = sub.add_parser("analyze", help="print the music analysis of a song",
                       description="Beats, tempo, eight-counts, segments and melody line of SONG.")
    p.add_argument("song", help="audio file: wav, flac, ogg or mp3")
    p.add_argument("--json", action="store_true", help="print one JSON object (tempo, beats, eight_counts, segments, melody_line, ...)")
    p.add_argument("--quiet", "-q", action="store_true", help="accepted for symmetry; analysis shows no progress bar")
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser("demo-song", help="write the bundled demo song (generated, about 75 s)",
                       description="Synthesise the demo song (drums, bass and chords; verse and repeated chorus).")
    p.add_argument("output", nargs="?", default="out/demo.wav", help="wav file to write (default: out/demo.wav)")
    p.add_argument("--seed", type=int, default=0, help="seed of the generator (default: 0)")
    p.set_defaults(func=cmd_demo_song)

    p = sub.add_parser("characters", help="list the built-in characters")
    p.set_defaults(func=cmd_characters)

    for module in _command_modules():
        module.register(sub)
    return parser


def _command_modules():
    """Further subcommands: every module in service/commands/ with a `register(subparsers)`."""
    import importlib
    import pkgutil

    import service.commands as package

    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        yield importlib.import_module(f"service.commands.{info.name}")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from service.body.character import CharacterError
    from service.music.analysis import AudioError
    from service.pipeline import DanceError
    from exporters.usd import ExportError

    user_errors = (AudioError, CharacterError, DanceError, ExportError)
    user_errors += tuple(e for m in _command_modules() for e in getattr(m, "ERRORS", ()))
    try:
        return args.func(args)
    except user_errors as e:
        print(f"coactive: error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except OSError as e:
        print(f"coactive: error: {e.strerror or e}: {e.filename or ''}".rstrip(": "), file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("coactive: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
