"""Moves that mark the beat (issue 28): each character's dances of real songs with the moves that mark the beat
poorly at the song's tempo left out (`beat_marks`), against the same dances with every move.

For each character, songs of bench/realmusic.py (`--split heldout`: the first `--songs` of the held-out split,
renders and recordings alternating, as `bench_bold_real` takes them; `--split train`: songs spread over the train
split) are danced by `pipeline.dance`, the function `coactive dance` runs, at energy calm and at energy bold
(`--energy`), controller auto (the committed policy), twice: with `DanceOptions.beat_marks` (the default) and
without. Reported per character and arm: survival, the Beat Alignment Score against the beats the dance was
choreographed to (σ = 50 ms, the report's own), the paired difference over the songs with its standard error, the
distinct moves a dance uses and the moves the rule left out. The marks are measured first, per character
(`beat_marks.beat_marks` at every checked tempo, kept in the vocabulary's folder; one tempo of them timed on its
own); the dances then run on `--workers` processes.

    nice -n 10 python -m bench.bench_beat_marks [--split heldout|train] [--songs N] [--energy E ...] [--workers N]
                                                [--coordinated SHARE] [CHARACTER ...]

Energy calm dances the default calm vocabulary, energy bold the bold vocabulary `coactive dance --energy bold` builds;
each energy writes its own section. `--split train` prints without writing BENCHMARKS.md (it is for choosing; the
held-out split reports).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from bench.bench_bold import try_coordinated
from bench.bench_bold_real import held_out, train_songs
from bench.report import write_section
from service.body.character import load
from service.dance.beat_marks import MARK_KEEP, MARK_MIN, MARK_TEMPOS, beat_marks
from service.dance.energy import ENERGIES, space_of
from service.dance.preparation import DanceOptions, prepare
from service.motion.babble import BabbleConfig
from service.pipeline import dance

CHARACTERS = ("salamander", "snake", "caterpillar", "kangaroo", "cheetah")
OPTIONS = DanceOptions(babble=BabbleConfig(workers=1))


def measure_marks(name: str, energy: str, workers: int = 1) -> float:
    """Seconds to measure the marks of the character's default vocabulary for `energy` (its calm one, or its bold
    one for lively and bold) at one tempo (120 BPM, nothing kept), on one process; its marks at every checked tempo
    are then measured into its folder where they are not there yet, on `workers` processes."""
    ch = load(name)
    artifacts = prepare(ch, replace(OPTIONS, exploration=replace(OPTIONS.exploration, space=space_of(energy))))
    vocab = artifacts.vocabulary
    t0 = time.perf_counter()
    beat_marks(ch, vocab.moves, vocab.own_lags, (120.0,), None)
    seconds = time.perf_counter() - t0
    beat_marks(ch, vocab.moves, vocab.own_lags, MARK_TEMPOS, artifacts.folder, workers=workers)
    return seconds


def dance_one(job) -> dict:
    """One dance of one song: its survival, BAS, distinct moves and the moves the rule left out."""
    name, path, marks, out, energy = job
    r = dance(path, name, out, options=replace(OPTIONS, beat_marks=marks), energy=energy)
    return {"fell": bool(r.fell), "bas": float(r.beat_alignment_score),
            "distinct": int(r.evaluation["distinct_moves"]), "left_out": len(r.beat_left_out),
            "vocabulary": int(r.vocabulary_size)}


def run(energy: str, names: list[str], songs: list, split: str, workers: int) -> str:
    """Both arms' dances of every character at one energy, as a BENCHMARKS.md section body."""
    measured = {}
    for name in names:
        measured[name] = measure_marks(name, energy, workers)
        print(f"{name} ({energy}): marks at one tempo in {measured[name]:.0f} s", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        jobs = [(name, str(song.path), marks, str(Path(tmp) / f"{name}-{i}-{int(marks)}.usda"), energy)
                for name in names for i, song in enumerate(songs) for marks in (True, False)]
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
            results = list(pool.map(dance_one, jobs))
        wall = time.perf_counter() - t0
    by = {(j[0], j[1], j[2]): r for j, r in zip(jobs, results)}
    rows = []
    for name in names:
        on = [by[(name, str(s.path), True)] for s in songs]
        off = [by[(name, str(s.path), False)] for s in songs]
        diff = np.array([a["bas"] - b["bas"] for a, b in zip(on, off)])
        se = float(diff.std(ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else float("nan")
        for arm, rs in (("every move", off), ("moves that mark the beat", on)):
            rows.append(
                f"| {name} | {arm} | {sum(not r['fell'] for r in rs)} of {len(rs)} | "
                f"{np.mean([r['bas'] for r in rs]):.3f} | {min(r['bas'] for r in rs):.3f} | "
                + (f"{diff.mean():+.3f} ± {se:.3f} | " if rs is on else "| ")
                + f"{np.mean([r['distinct'] for r in rs]):.1f} | "
                + (f"{np.mean([r['left_out'] for r in rs]):.1f} of {rs[0]['vocabulary']} | " if rs is on else "0 | ")
                + (f"{measured[name]:.0f} |" if rs is on else "|"))
    return (
        f"Each character danced {len(songs)} {split} real songs ({', '.join(s.name for s in songs)}; 60 s at most) "
        f"through `pipeline.dance`, the function `coactive dance` runs: energy {energy}, the default "
        f"{'calm' if energy == 'calm' else 'bold'} vocabulary, controller "
        "auto (the committed policy), default fall retries; once with every move the tempo checks leave, once with the "
        f"moves whose practice marks the beat at the song's tempo (Beat Alignment Score >= {MARK_MIN:g} with their own "
        f"lead, under the open-loop clock) or, where fewer reach it, the best-marking {MARK_KEEP:.0%} of them "
        "(`service/dance/beat_marks.py`, docs/design/dance.md *Moves that mark the beat*). BAS: the report's own, "
        "σ = 50 ms against the beats the dance was choreographed to, a dance that falls scored as danced. Paired "
        "difference: marks minus every move, song by song, with its standard error. Distinct moves: per dance. "
        "Marks (s): seconds to measure the vocabulary's marks at one tempo (120 BPM) on one process; a song at a tempo "
        f"not measured before needs those either side of it ({', '.join(f'{t:g}' for t in MARK_TEMPOS)} BPM), once "
        f"per vocabulary, kept in its folder. The {len(results)} dances took {wall:.0f} s on "
        f"{workers} processes. Goal (issue 28): BAS >= 0.80.\n\n"
        "| character | moves | survival | BAS mean | BAS worst | paired difference | distinct moves | left out "
        "| marks (s) |\n|---|---|---|---|---|---|---|---|---|\n" + "\n".join(rows)
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("characters", nargs="*", default=list(CHARACTERS))
    ap.add_argument("--split", choices=("heldout", "train"), default="heldout")
    ap.add_argument("--songs", type=int, default=15, help="songs per character (default: 15)")
    ap.add_argument("--energy", choices=ENERGIES, nargs="+", default=["calm", "bold"],
                    help="the dances' energies, a section each (default: calm bold)")
    ap.add_argument("--workers", type=int, default=2, help="processes the dances run on (default: 2)")
    ap.add_argument("--print-only", action="store_true", help="print the section instead of writing BENCHMARKS.md")
    ap.add_argument("--coordinated", type=float, metavar="SHARE",
                    help="explore the bold vocabularies with this share of their fresh moves along the babble's "
                         "coordinations (an experiment: implies --print-only)")
    args = ap.parse_args()
    try_coordinated(args.coordinated)
    songs = held_out(args.songs) if args.split == "heldout" else train_songs(args.songs)
    split = "held-out" if args.split == "heldout" else "train-split"
    for energy in args.energy:
        body = run(energy, args.characters, songs, split, args.workers)
        if not (args.print_only or args.split == "train" or args.coordinated is not None):
            write_section(f"beat-marks-{energy}", f"Moves that mark the beat: energy {energy}", body)
        print(body, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
