"""The whole dance on real music: the salamander on the held-out songs of bench/realmusic.py.

Per song the default analysis (learned tracker) and, for comparison, the rule-based
tracker; each choreographed with the default vocabulary and danced by the beat clock led
by each move's lag. Reported: the Beat Alignment Score (σ = 50 ms) against the true beats
of the whole song (a beat of music with no move near it counts 0, so standing still costs),
the same against the beats it danced, and the share of the music (first to last audible
50 ms) that it dances at full amplitude and that whole eight-counts cover.

    python -m bench.bench_realdance
"""

from __future__ import annotations

import os
import tempfile
from contextlib import nullcontext
from functools import partial
from pathlib import Path
from unittest import mock

import numpy as np

from bench import beatnet
from bench.realmusic import corpus
from bench.report import write_section
from service.body.character import load
from service.dance.choreography import choreograph_song
from service.dance.performance import beat_alignment_score, kinematic_beats, perform
from service.dance.preparation import DanceOptions, prepare
from service.music import analysis as music
from service.music import beats as tracker

# "beatnet": the learned tracker with BeatNet's activations averaged in (bench/beatnet.py), tried and not adopted
METHODS = {"learned (the default)": "auto",
           **({"learned, the TCN and BeatNet averaged (tried, not adopted)": "beatnet"} if beatnet.available() else {}),
           "rule-based": "rules"}


def covered(spans: np.ndarray, span: tuple[float, float]) -> float:
    start, end = span
    inside = sum(max(0.0, min(b, end) - max(a, start)) for a, b in spans)
    return inside / max(end - start, 1e-9)


def dance(character, vocab, y, sr, method: str, truth: np.ndarray) -> dict:
    if method == "rules":
        m = music.analyze(y, sr=sr, beats=tracker.track(y, sr, method="rules").beats)
    else:
        with_partner = partial(tracker.track_learned, partner=beatnet.Partner()) if method == "beatnet" else None
        with mock.patch.object(tracker, "track_learned", with_partner) if with_partner else nullcontext():
            m = music.analyze(y, sr=sr)
    chor = choreograph_song(m, vocab.features, vocab.graph)
    score = vocab.score(m.beats, m.count_beats, chor.moves, m.duration)
    perf = perform(character, score, lead=vocab.lag)
    motion = kinematic_beats(perf.speed_times, perf.body_speed)
    start, end = score.dance_span()
    danced = m.beats[(m.beats >= start - 1e-6) & (m.beats <= end + 1e-6)]
    span = music.music_span(y, sr)
    return {"bas_true": beat_alignment_score(truth, motion), "bas_tracked": beat_alignment_score(danced, motion),
            "covered": covered(m.eight_counts, span), "danced": covered(np.array([[start, end]]), span),
            "fell": perf.fell}


def main() -> None:
    character = load("salamander")
    songs = corpus("heldout")
    rows = {name: [] for name in METHODS}
    with tempfile.TemporaryDirectory() as tmp:
        os.environ.setdefault("COACTIVE_HOME", str(Path(tmp) / "home"))
        vocab = prepare(character, DanceOptions()).vocabulary
        for song in songs:
            y, sr = music.load_audio(song.path)
            line = f"{song.name[:34]:34s}"
            for name, method in METHODS.items():
                r = dance(character, vocab, y, sr, method, song.beats)
                rows[name].append(r)
                line += f" | {method}: BAS true {r['bas_true']:.2f} tracked {r['bas_tracked']:.2f} " \
                        f"counts {r['covered']:.0%} danced {r['danced']:.0%}{' FELL' if r['fell'] else ''}"
            print(line, flush=True)
    table = ["| beats from | songs | BAS vs true beats | BAS vs its own beats | music danced (mean, worst) "
             "| music inside eight-counts (mean, worst) | falls |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, rs in rows.items():
        cov, dan = [r["covered"] for r in rs], [r["danced"] for r in rs]
        table.append(f"| {name} | {len(rs)} | {np.mean([r['bas_true'] for r in rs]):.3f} "
                     f"| {np.mean([r['bas_tracked'] for r in rs]):.3f} | {np.mean(dan):.1%}, {min(dan):.1%} "
                     f"| {np.mean(cov):.1%}, {min(cov):.1%} | {sum(r['fell'] for r in rs)} |")
    body = f"""
The salamander danced to the {len(songs)} held-out songs of *Beat tracking on real music* (60 s each,
time 0 the first note), default vocabulary, the beat clock led by each move's lag. BAS (σ = 50 ms)
against the true beats counts every beat of the music, danced or not; against its own beats, only
those it dances. Danced: the share of the audible music in which the moves play at full amplitude
(the whole beat grid: the beats before the first eight-count dance its move as a pickup, those
after the last its move); inside eight-counts: the share within whole counts.
Goals (issue 24): BAS against the true beats >= 0.70, music danced >= 95%.

{chr(10).join(table)}
"""
    write_section("realdance", "The dance on real music", body)
    print(body)


if __name__ == "__main__":
    main()
