"""Energy bold on real music (issue 28): every built-in character dances held-out real songs through `coactive dance`.

For each character, the first `--songs` held-out songs of bench/realmusic.py (real recordings
and renders of published MIDI that no tuning saw) are danced twice by `pipeline.dance`, the
function `coactive dance` runs: once at energy calm with the character's default vocabulary,
once at energy bold with the small bold vocabulary of `bench.bench_bold` (24 calm moves and
`--bold` bold-space moves, seed 1, cached under ~/.cache/coactive-bench/bold), as
`coactive dance SONG -c CHARACTER --vocabulary FOLDER --energy bold` would. The controller is
`auto` (the committed policy where it practised the vocabulary, else the open-loop clock).
Reported per character and energy: survival, the Beat Alignment Score against the beats the
dance was choreographed to (σ = 50 ms, the report's own), and the share of counts danced by
lively and by bold moves. Uses $COACTIVE_HOME's cached default vocabularies.

    nice -n 10 python -m bench.bench_bold_real [--songs N] [--skip K] [--bold N] [--fall-retries N] [CHARACTER ...]

`--vocabulary default` dances energy bold with the bold vocabulary `coactive dance --energy bold`
builds and caches itself (24 bold-space moves, seed 0) instead of the bench's small one, and
`--split train` takes `--songs` songs spread over the train split instead (for choosing, where
the held-out split only reports); both print without writing BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.bench_bold import CHARACTERS, bold_folder, cached_bold
from bench.realmusic import WITHOUT_PRODUCTIONS, corpus
from bench.report import write_section
from service.body.character import load
from service.dance.preparation import DanceOptions, prepare
from service.motion.babble import BabbleConfig
from service.pipeline import dance


def held_out(count: int, skip: int = 0) -> list:
    """`count` held-out songs after the first `skip`, renders and recordings alternating, so that both kinds are
    in any prefix."""
    songs = corpus("heldout")
    renders = [s for s in songs if s.kind != "recording"]
    recordings = [s for s in songs if s.kind == "recording"]
    mixed = [s for pair in zip(recordings, renders) for s in pair]
    mixed += renders[len(recordings):] + recordings[len(renders):]
    return mixed[skip:skip + count]


def train_songs(count: int) -> list:
    """`count` train-split songs spread evenly over bench/realmusic.py's train corpus (its order: by package), as
    it was before the sequencer productions joined it, so that the songs chosen stay those the figures were of."""
    songs = corpus("train", WITHOUT_PRODUCTIONS)
    return [songs[i] for i in np.linspace(0, len(songs) - 1, count).round().astype(int)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("characters", nargs="*", default=list(CHARACTERS))
    ap.add_argument("--songs", type=int, default=4, help="held-out songs per character (default: 4)")
    ap.add_argument("--skip", type=int, default=0,
                    help="held-out songs to pass over first, e.g. those a diagnosis has looked at (default: 0)")
    ap.add_argument("--bold", type=int, default=6, help="bold-space moves of the bold vocabulary (default: 6)")
    ap.add_argument("--fall-retries", type=int, default=DanceOptions().fall_retries,
                    help="counts a falling dance may choose anew, as `coactive dance --fall-retries` (default: %(default)s)")
    ap.add_argument("--vocabulary", choices=("bench", "default"), default="bench",
                    help="energy bold's vocabulary: the bench's small one, or the one `coactive dance --energy bold` "
                         "builds (default: bench)")
    ap.add_argument("--split", choices=("heldout", "train"), default="heldout",
                    help="songs from the held-out split, or spread over the train split (default: heldout)")
    ap.add_argument("--print-only", action="store_true", help="print the section instead of writing BENCHMARKS.md")
    args = ap.parse_args()
    songs = held_out(args.songs, args.skip) if args.split == "heldout" else train_songs(args.songs)
    args.print_only = args.print_only or args.vocabulary == "default" or args.split == "train"
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.characters:
            ch = load(name)
            artifacts = prepare(ch, DanceOptions(babble=BabbleConfig(workers=1)))
            folder = None
            if args.vocabulary == "bench":
                cached_bold(ch, artifacts, args.bold)
                folder = bold_folder(ch, artifacts, args.bold)
            for energy, vocabulary in (("calm", None), ("bold", folder)):
                reports = []
                for i, song in enumerate(songs):
                    t0 = time.perf_counter()
                    r = dance(song.path, name, Path(tmp) / f"{name}-{energy}-{i}.usda", vocabulary=vocabulary,
                              energy=energy, options=DanceOptions(babble=BabbleConfig(workers=1),
                                                                  fall_retries=args.fall_retries))
                    reports.append(r)
                    print(f"{name} {energy} {song.name[:30]:30s} fell {r.fell} BAS {r.beat_alignment_score:.3f} "
                          f"tiers {r.tiers} chosen anew {[(c['count'], c['move']) for c in r.rechosen]} "
                          f"{r.controller[:40]} {time.perf_counter() - t0:.0f} s", flush=True)
                counts = sum(sum(r.tiers.values()) for r in reports)
                rows.append(
                    f"| {name} | {energy} | {'policy' if reports[0].policy else 'open-loop clock'} | "
                    f"{100 * np.mean([not r.fell for r in reports]):.0f}% ({len(reports)}) | "
                    f"{np.mean([r.beat_alignment_score for r in reports]):.3f} | "
                    f"{min(r.beat_alignment_score for r in reports):.3f} | "
                    f"{sum(r.tiers['lively'] for r in reports) / counts:.0%} | "
                    f"{sum(r.tiers['bold'] for r in reports) / counts:.0%} | "
                    f"{sum(len(r.rechosen) for r in reports)} |")
    body = (
        f"{'Each built-in character' if args.characters == list(CHARACTERS) else 'The ' + ', '.join(args.characters)} "
        f"danced {len(songs)} {'held-out' if args.split == 'heldout' else 'train-split'} real songs "
        f"({', '.join(s.name for s in songs)}; 60 s "
        "at most, first note at 0) through `pipeline.dance`, the function `coactive dance` runs, controller auto: "
        "energy calm with the default vocabulary, and energy bold with "
        + (f"bench_bold's small bold vocabulary (24 calm and {args.bold} bold-space moves, `--vocabulary FOLDER "
           f"--energy bold`)" if args.vocabulary == "bench" else
           "the bold vocabulary `coactive dance --energy bold` builds (24 bold-space moves)")
        + f", with up to "
        f"{args.fall_retries} counts of a falling dance chosen anew (`--fall-retries`, docs/bold.md *Steadying*; the "
        "last column counts them over the songs). BAS: the report's own, σ = 50 ms against the beats the dance "
        "was choreographed to. Goals (issue 28): no fall, BAS >= 0.80.\n\n"
        "| character | energy | controller | survival (n) | BAS mean | BAS worst | counts lively | counts bold "
        "| counts chosen anew |\n"
        "|---|---|---|---|---|---|---|---|---|\n" + "\n".join(rows)
    )
    if not args.print_only:
        write_section("bold-real", "Energy bold on held-out real songs", body)
    print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
