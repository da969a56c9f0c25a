"""`coactive analyze`: the music analysis of a song, as a line or as JSON."""

from __future__ import annotations

import json

from service.commands import help_line
from service.music.analysis import AudioError, analyze, read_beats

ERRORS = (AudioError,)


def register(sub) -> None:
    p = sub.add_parser("analyze", help=help_line("analyze"),
                       description="Beats, tempo, eight-counts, segments and melody line of SONG.")
    p.add_argument("song", help="audio file: wav, flac, ogg or mp3")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (tempo, beats, eight_counts, segments, melody_line, ...)")
    add_beat_options(p)
    p.add_argument("--quiet", "-q", action="store_true", help="accepted for symmetry; analysis shows no progress bar")
    p.set_defaults(func=run)


def add_beat_options(p) -> None:
    """--tempo and --beats, the animator's corrections of the beats, for `analyze` and `dance` alike."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--tempo", type=float, metavar="BPM",
                   help="tempo hint: the beats keep to this tempo (the one you tap along to)")
    g.add_argument("--beats", metavar="FILE",
                   help="beat times to use instead of tracking: one time in seconds a line (a DAW's or "
                        "Audacity's label export works) or a JSON list")


def beat_options(args) -> dict:
    """The keyword arguments of `analyze` (and `pipeline.dance`) for --tempo and --beats."""
    return {"tempo": args.tempo, "beats": read_beats(args.beats) if args.beats else None}


def run(args) -> int:
    data = analyze(args.song, **beat_options(args)).to_dict()
    if args.json:
        print(json.dumps(data))
    else:
        print(f"{args.song}: tempo {data['tempo']:.1f} BPM, {len(data['beats'])} beats, "
              f"{len(data['eight_counts'])} eight-counts, {len(set(data['segments']))} section labels")
    return 0
