"""`coactive dance`: the main job, a song and a character in, a USD clip with its report and picture out."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from service.body.character import CharacterError
from service.commands import help_line
from service.commands.analyze import add_beat_options, beat_options
from service.dance.controller import CONTROLLERS
from service.dance.energy import ENERGIES
from service.dance.preparation import DanceOptions
from service.motion.babble import BabbleConfig
from service.motion.moves import BASES, ExplorationConfig
from service.music.analysis import AudioError
from service.pipeline import DanceError, DanceReport, dance
from service.progress import progress_bar

ERRORS = (AudioError, CharacterError, DanceError)


def _size(text: str) -> tuple[int, int]:
    """WxH, e.g. 640x360, as (width, height)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 640x360, got {text!r}") from None
    if w < 16 or h < 16 or w % 2 or h % 2:
        raise argparse.ArgumentTypeError(f"width and height must be even and at least 16, got {text!r}")
    return w, h


def retry_count(text: str) -> int:
    """A count of re-choices: a whole number, 0 or more."""
    try:
        n = int(text)
    except ValueError:
        n = -1
    if n < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number of fall retries, 0 or more, got {text!r}")
    return n


def register(sub) -> None:
    p = sub.add_parser("dance", help=help_line("dance"),
                       description="Analyse SONG, choreograph one move per eight-count, perform it in physics and "
                                   "write OUTPUT (.usda/.usdc) with OUTPUT.json and OUTPUT.png beside it. The "
                                   "character's babble corpus and move vocabulary are built on first use and "
                                   "cached under $COACTIVE_HOME (default ~/.coactive).")
    p.add_argument("song", help="audio file: wav, flac, ogg or mp3")
    p.add_argument("--character", "-c", default="salamander",
                   help="built-in name, or the path to a character .json, URDF or MJCF file (default: salamander)")
    p.add_argument("--output", "-o", default="out/dance.usda", help="USD clip to write (default: out/dance.usda)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random process (default: 0)")
    p.add_argument("--moves", type=int, default=ExplorationConfig().count,
                   help="size of the move vocabulary to build (default: %(default)s)")
    p.add_argument("--babble-episodes", type=int, default=BabbleConfig().episodes,
                   help="motor babble episodes (default: %(default)s)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="processes for motor babble; the corpus is the same for any count "
                        "(default: this machine's cores, %(default)s)")
    p.add_argument("--beam-width", type=int, default=DanceOptions().beam_width,
                   help="beam width of the choreography search (default: %(default)s)")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate of the USD clip (default: 30)")
    p.add_argument("--preview", metavar="OUT.mp4", type=Path, default=None,
                   help="also render the performance to this video (H.264 with the song, .mp4/.mov/.mkv); checked "
                        "before any work starts")
    p.add_argument("--preview-fps", type=float, default=30.0, metavar="FPS",
                   help="frame rate of the preview video (default: 30; 15 halves the frames to render)")
    p.add_argument("--preview-size", type=_size, default=(640, 360), metavar="WxH",
                   help="preview picture size, even numbers (default: 640x360; smaller renders faster)")
    p.add_argument("--controller", choices=CONTROLLERS, default="auto",
                   help="who keeps the character on the beat: its trained policy (policies/CHARACTER.pt, from "
                        "`coactive train-dance`), the open-loop beat clock, or auto: the policy when one was trained "
                        "on this vocabulary, else the clock (default: auto)")
    p.add_argument("--energy", choices=ENERGIES, default="calm",
                   help="the liveliest moves the choreography may use: calm (today's vocabulary), lively or bold "
                        "(the character's bold vocabulary, built and judged by its controller on first use, cut "
                        "down to that tier and the calmer ones; moves only a trained policy holds are left out "
                        "when the open-loop clock dances) (default: calm)")
    p.add_argument("--basis", choices=BASES, default="joint",
                   help="how the vocabulary's moves are drawn: a sinusoid per DOF (joint), or sinusoids on the "
                        "excitations of the babble's top coactivations (coactivation), so a body babbled along "
                        "another axis dances in its own style (default: joint)")
    p.add_argument("--basis-coactivations", type=int, default=ExplorationConfig().coactivations, metavar="K",
                   help="k of the coactivation basis (default: %(default)s)")
    p.add_argument("--vocabulary", type=Path, default=None, metavar="FOLDER",
                   help="dance with a vocabulary saved by `coactive moves` instead of the cached one (no babble)")
    add_beat_options(p)
    p.add_argument("--fall-retries", type=retry_count, default=DanceOptions().fall_retries, metavar="N",
                   help="when the character falls, choose the eight-count it fell in anew (the counts before it "
                        "kept) and dance again, up to N times; the dance that stayed up longest is written "
                        "(default: %(default)s; 0 dances the first choreography as it is)")
    p.add_argument("--fail-on-fall", action="store_true", help="exit with status 1 when the character falls")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def summary(report: DanceReport) -> str:
    """The few lines `coactive dance` prints about a finished dance."""
    lines = [
        f"{report.character} dancing to {report.song}",
        f"  tempo {report.tempo:.1f} BPM, {report.duration:.1f} s, {len(report.eight_counts)} eight-counts, "
        f"vocabulary of {report.vocabulary_size} moves{' (cached)' if report.artifacts_cached else ''}, "
        f"energy {report.energy} (" + ", ".join(f"{n} {t}" for t, n in report.tiers.items() if n) + " counts)",
        "  moves per eight-count: " + " ".join(str(c["move"]) for c in report.eight_counts),
    ]
    if report.searched_without_marks:
        lines.append("  the body fell with the moves that mark the beat best, whatever counts were chosen anew: "
                     "searched again with every move that stands, and kept as it stayed up longer")
    for again in report.rechosen:
        lines.append(f"  eight-count {again['count']} chosen anew (it danced move {again['move']}; the body fell at "
                     f"{again['fall_time']:.2f} s: {again['fall_reason']})")
    if report.fell:
        lines.append(f"  FELL at {report.fall_time:.2f} s: {report.fall_reason}")
    else:
        lines.append("  stayed on its feet for the whole song")
    leads = [c["lead"] for c in report.eight_counts]
    lines.append(f"  beat alignment score {report.beat_alignment_score:.3f} "
                 f"(sigma {1000 * report.beat_alignment_sigma:.0f} ms), "
                 f"lag compensation {report.lag_compensation * 1000:.0f} ms"
                 + (f" (each move its own: {1000 * min(leads):.0f}-{1000 * max(leads):.0f} ms)" if leads else ""))
    e = report.evaluation
    lines.append(f"  {e['distinct_moves']} distinct moves, longest repeat {e['longest_repeat']} counts, "
                 f"section consistency {_figure(e['section_consistency'])}, "
                 f"speed-melody correlation {_figure(e['velocity_melody_correlation'])}")
    lines.append(f"  controller: {report.controller}; beats from the {report.beat_source}")
    if report.tempo_left_out:
        lines.append(f"  left out at {report.tempo:.0f} BPM, where they topple the body: moves "
                     + ", ".join(map(str, report.tempo_left_out)))
    if report.beat_left_out:
        lines.append(f"  left out at {report.tempo:.0f} BPM, where they mark the beat least: moves "
                     + ", ".join(map(str, report.beat_left_out)))
    start, end = report.danced["start"], report.danced["end"]
    lines.append(f"  danced {start:.1f}-{end:.1f} s of {report.duration:.1f} s")
    for part in report.uncovered:
        inside = min(part["end"], end) - max(part["start"], start) > 0.05
        side = "first" if part["start"] < (start + end) / 2 else "last"
        how = f"; its beats dance the {side} count's move" if inside else ""
        lines.append(f"  no eight-count {part['start']:.1f}-{part['end']:.1f} s: {part['why']}{how}")
    lines.append("  timings: " + ", ".join(f"{k} {v:.2f} s" for k, v in report.timings.items()))
    lines.append("  wrote " + ", ".join(report.outputs.values()))
    return "\n".join(lines)


def _figure(x: float | None) -> str:
    """A measure to two places, or "n/a" where `evaluate` has none (no repeated section, too few half-beats)."""
    return "n/a" if x is None else f"{x:.2f}"


def run(args) -> int:
    options = DanceOptions(
        babble=BabbleConfig(episodes=args.babble_episodes, seed=args.seed, workers=args.workers),
        exploration=ExplorationConfig(count=args.moves, seed=args.seed, basis=args.basis,
                                      coactivations=args.basis_coactivations),
        beam_width=args.beam_width,
        fps=args.fps,
        seed=args.seed,
        fall_retries=args.fall_retries,
    )
    report = dance(args.song, args.character, args.output, options, progress_bar(args.quiet), preview=args.preview,
                   preview_fps=args.preview_fps, preview_size=args.preview_size, controller=args.controller,
                   vocabulary=args.vocabulary, energy=args.energy, **beat_options(args))
    for warning in report.character_warnings:
        print(f"coactive: warning: {warning}", file=sys.stderr)
    print(summary(report))
    return 1 if report.fell and args.fail_on_fall else 0
