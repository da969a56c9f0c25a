"""`coactive analyze`: the music analysis of a song, as a line or as JSON."""

from __future__ import annotations

import json

from service.music.analysis import AudioError, analyze

ERRORS = (AudioError,)


def register(sub) -> None:
    p = sub.add_parser("analyze", help="print the music analysis of a song",
                       description="Beats, tempo, eight-counts, segments and melody line of SONG.")
    p.add_argument("song", help="audio file: wav, flac, ogg or mp3")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (tempo, beats, eight_counts, segments, melody_line, ...)")
    p.add_argument("--quiet", "-q", action="store_true", help="accepted for symmetry; analysis shows no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    data = analyze(args.song).to_dict()
    if args.json:
        print(json.dumps(data))
    else:
        print(f"{args.song}: tempo {data['tempo']:.1f} BPM, {len(data['beats'])} beats, "
              f"{len(data['eight_counts'])} eight-counts, {len(set(data['segments']))} section labels")
    return 0
