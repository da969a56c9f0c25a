"""Preview frames of a calm and a bold dance per character (issue 28): docs/images/bold-CHARACTER.png.

For every built-in character, the first generated song of `bench.bench_bold` (108 BPM, held-out
seed 31) is danced twice by the open-loop beat clock: with the character's calm vocabulary (the
cached default one) and with `--energy bold` cut from a small bold vocabulary built as
`bench.bench_bold` builds it (the calm moves and `--bold` moves from the bold move space, seed 1).
The bold vocabulary is cached under ~/.cache/coactive-bench/bold, keyed by everything it is
built from, so a second run only dances and draws. Each picture has two rows of `--frames`
frames (calm above, bold below), evenly over the first eight-count in which the bold dance
chose a lively or bold move (the first eight-count if it chose none), the same eight-count of
the song in both rows, seen by the same camera (`service.seeing.render`, following the body).

    nice -n 15 python -m bench.bold_frames [--bold N] [--frames N] [--song 0|1] [CHARACTER ...]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from bench.bench_bold import CHARACTERS, SONGS, cached_bold, songs
from service.body.character import load
from service.dance.choreography import choreograph_song
from service.dance.controller import perform_with_policy
from service.dance.energy import energy_vocabulary
from service.dance.preparation import DanceOptions, prepare
from service.dance.vocabulary import Vocabulary
from service.motion.babble import BabbleConfig
from service.seeing.render import Camera, follow_targets, render_frames

IMAGES = Path(__file__).resolve().parent.parent / "docs" / "images"
TILE = (160, 120)
LABEL_HEIGHT = 14
CAMERA = Camera(margin=0.75)  # the preview's view, closer: the body fills more of a small tile


def dance(ch, vocab: Vocabulary, music):
    """The clock's performance of the song choreographed from `vocab`, and the move of each eight-count."""
    chor = choreograph_song(music, vocab.features, vocab.graph, seed=0)
    score = vocab.score(music.beats, music.count_beats, chor.moves, music.duration)
    return perform_with_policy(ch, score, None, lead=vocab.lag), list(chor.moves)


def shown_count(tiers: list[str], moves: list[int]) -> int:
    """The first eight-count whose move is not calm, or 0 when every move is."""
    return next((i for i, m in enumerate(moves) if tiers[m] != "calm"), 0)


def frame_picks(frame_times: np.ndarray, start: float, end: float, frames: int) -> np.ndarray:
    """Indices of the recorded frames nearest `frames` times evenly spread over [start, end)."""
    wanted = np.linspace(start, end, frames, endpoint=False)
    return np.rint(np.interp(wanted, frame_times, np.arange(len(frame_times)))).astype(int)


def row(ch, perf, picks: np.ndarray, label: str) -> np.ndarray:
    """The frames at `picks` side by side under a one-line label, seen by `CAMERA` following the body."""
    targets = follow_targets(perf.link_positions, perf.fps)[picks]
    images = render_frames(ch, perf.link_positions[picks], perf.link_orientations[picks], *TILE, targets=targets,
                           camera=CAMERA)
    strip = np.concatenate(list(images), axis=1)
    head = Image.new("RGB", (strip.shape[1], LABEL_HEIGHT), (255, 255, 255))
    ImageDraw.Draw(head).text((4, 1), label, fill=(0, 0, 0))
    return np.concatenate([np.asarray(head), strip], axis=0)


def character_frames(name: str, music, bold_count: int, frames: int) -> dict:
    ch = load(name)
    t0 = time.perf_counter()
    calm_artifacts = prepare(ch, DanceOptions(babble=BabbleConfig(workers=1)))
    calm = calm_artifacts.vocabulary
    bold, _ = energy_vocabulary(cached_bold(ch, calm_artifacts, bold_count)[0], "bold", clock=True)
    built = time.perf_counter() - t0
    calm_perf, calm_moves = dance(ch, calm, music)
    bold_perf, bold_moves = dance(ch, bold, music)
    i = shown_count(bold.tiers, bold_moves)
    start, end = (float(x) for x in music.eight_counts[i])
    rows = []
    for what, perf, moves, tiers in (("calm", calm_perf, calm_moves, ["calm"] * len(calm)),
                                     ("energy bold", bold_perf, bold_moves, bold.tiers)):
        label = (f"{name}, {what}: eight-count {i + 1} ({start:.1f}-{end:.1f} s), move {moves[i]} ({tiers[moves[i]]})"
                 + (f", FELL at {perf.fall_time:.1f} s" if perf.fell else ""))
        rows.append(row(ch, perf, frame_picks(perf.frame_times, start, end, frames), label))
    path = IMAGES / f"bold-{name}.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.concatenate(rows, axis=0)).save(path, optimize=True)
    return {"name": name, "path": path, "count": i + 1, "calm_move": calm_moves[i], "bold_move": bold_moves[i],
            "bold_tier": bold.tiers[bold_moves[i]], "bold_tiers": [bold.tiers[m] for m in bold_moves],
            "fell": (calm_perf.fell, bold_perf.fell), "build": built, "seconds": time.perf_counter() - t0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("characters", nargs="*", default=list(CHARACTERS))
    ap.add_argument("--bold", type=int, default=6, help="bold-space moves per character (default: 6, as the "
                                                        "BENCHMARKS.md run of bench_bold)")
    ap.add_argument("--frames", type=int, default=6, help="frames per row (default: 6)")
    ap.add_argument("--song", type=int, default=0, choices=range(len(SONGS)),
                    help="which of bench_bold's generated songs to dance (default: 0, 108 BPM, seed 31)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        music = songs(args.song + 1, Path(tmp))[args.song]
    for name in args.characters:
        r = character_frames(name, music, args.bold, args.frames)
        print(f"{name}: eight-count {r['count']}, calm move {r['calm_move']}, bold move {r['bold_move']} "
              f"({r['bold_tier']}); bold dance's tiers {' '.join(t[0] for t in r['bold_tiers'])}; fell (calm, bold) "
              f"{r['fell']}; vocabularies {r['build']:.0f} s, all {r['seconds']:.0f} s; wrote {r['path']} "
              f"({r['path'].stat().st_size // 1024} KB)", flush=True)
    print(f"wall time {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
