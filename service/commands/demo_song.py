"""`coactive demo-song`: write the bundled demo song, generated with exactly known beats."""

from __future__ import annotations

from service.commands import help_line
from service.music.songgen import write_demo_song


def register(sub) -> None:
    p = sub.add_parser("demo-song", help=help_line("demo-song"),
                       description="Synthesise the demo song (drums, bass and chords; verse and repeated chorus).")
    p.add_argument("output", nargs="?", default="out/demo.wav", help="wav file to write (default: out/demo.wav)")
    p.add_argument("--seed", type=int, default=0, help="seed of the generator (default: 0)")
    p.set_defaults(func=run)


def run(args) -> int:
    song = write_demo_song(args.output, seed=args.seed)
    print(f"wrote {args.output}: {len(song.beats)} beats, {len(song.y) / song.sr:.1f} s")
    return 0
