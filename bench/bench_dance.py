"""Dance quality on songs the pipeline has not seen: does the salamander stay up and move on the beat?

Each song is generated with a seed the tuning never used, 30 s to 4 min, 80-160 BPM,
several styles; the Beat Alignment Score (σ = 50 ms) is judged on the music beats of the
danced eight-counts. Baseline: the same dance with the clock not led by the measured lag;
between them, the clock led by the lag over all the moves, each move not led by its own.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import soundfile as sf

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.report import write_section  # noqa: E402
from service.music import analysis as music  # noqa: E402
from service.body.character import load  # noqa: E402
from service.dance.choreography import choreograph_song  # noqa: E402
from service.dance.performance import Score, beat_alignment_score, kinematic_beats, perform  # noqa: E402
from service.dance.preparation import DanceOptions, prepare  # noqa: E402
from service.music.songgen import SongSpec, synthesize  # noqa: E402

SONGS = [
    ("ballad-84", SongSpec(bpm=84.0, duration=30.0, style="ballad")),
    ("funk-98-swing", SongSpec(bpm=98.0, duration=60.0, style="funk", swing=0.5)),
    ("rock-128-sync", SongSpec(bpm=128.0, duration=90.0, style="rock", syncopation=0.3)),
    ("disco-144", SongSpec(bpm=144.0, duration=120.0, style="disco")),
    ("ramp-100-160", SongSpec(bpm=100.0, bpm_end=160.0, duration=240.0, style="rock")),
]


def main() -> None:
    character = load("salamander")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        os.environ.setdefault("COACTIVE_HOME", str(Path(tmp) / "home"))
        vocab = prepare(character, DanceOptions()).vocabulary
        for i, (name, spec) in enumerate(SONGS):
            song = synthesize(spec, seed=5000 + i)
            path = Path(tmp) / f"{name}.wav"
            sf.write(path, song.y, song.sr)
            m = music.analyze(path)
            chor = choreograph_song(m, vocab.features, vocab.graph)
            led = vocab.score(m.beats, m.count_beats, chor.moves, m.duration)
            one_lag = Score(led.beats, led.count_beats, led.moves, led.duration, whole_grid=led.whole_grid)
            start, end = led.dance_span()
            danced = m.beats[(m.beats >= start - 1e-6) & (m.beats <= end + 1e-6)]
            result = {}
            for setting, score, lead in (("unled", one_lag, 0.0), ("one lag", one_lag, vocab.lag),
                                         ("own lags", led, vocab.lag)):
                perf = perform(character, score, lead=lead)
                bas = beat_alignment_score(danced, kinematic_beats(perf.speed_times, perf.body_speed))
                result[setting] = (bas, perf)
            bas, perf = result["own lags"]
            rows.append((name, spec.duration, m.tempo, len(chor.moves), len(set(chor.moves)), perf.fell,
                         result["unled"][0], result["one lag"][0], bas))
    table = "\n".join(
        f"| {n} | {d:.0f} | {t:.1f} | {c} | {u} | {'fell' if f else 'stayed up'} | {b0:.3f} | {b1:.3f} | {b:.3f} "
        f"| {b / b0:.2f}x |"
        for n, d, t, c, u, f, b0, b1, b in rows
    )
    mean0, mean1, mean = (sum(r[k] for r in rows) / len(rows) for k in (6, 7, 8))
    lags = vocab.lags * 1000
    body = f"""
Salamander, default vocabulary ({len(vocab)} moves; lag over all the moves {vocab.lag * 1000:.0f} ms, each
move's own {lags.min():.0f}-{lags.max():.0f} ms). One performance per song and setting (physics is
deterministic). "On its feet" is the dance as `coactive dance --controller clock` plays it, each move led by its
own lag.

| song | seconds | tempo found | eight-counts | distinct moves | on its feet | BAS, clock not led | BAS, led by the lag over all moves | BAS, each move led by its own lag | ratio to not led |
|---|---|---|---|---|---|---|---|---|---|
{table}

Mean Beat Alignment Score: {mean:.3f} with each move led by its own lag, {mean1:.3f} led by the lag over all the
moves, against {mean0:.3f} unled (goal: 0.5 or more).
"""
    write_section("dance", "Dance quality on unseen songs", body, command="python -m bench.bench_dance")
    print(body)


if __name__ == "__main__":
    main()
