"""Dances in each body's own style (issue 29): per-DOF moves against moves in the coactivation basis.

The snake and the caterpillar are one body babbled along different axes. Each gets two
vocabularies, explored by Algorithm 1 with the default babble and seed: per-DOF sinusoids
(`--basis joint`, today's default) and sinusoids on the excitations of its own top-k
coactivations (`--basis coactivation`). Each vocabulary dances the same generated songs
(seeds the tuning never used) with the open-loop clock, so the two kinds of move are
judged by the same controller (the committed policies were trained on the per-DOF
vocabularies). Per dance: survival, the Beat Alignment Score against the danced beats, and
the style figure: the share of the performed joint motion (the DOF angles recorded at
each frame, about their mean) in the span of the body's own top-k coactivations, and in
the span of the other body's. A filmstrip of the two bodies dancing the first song in
their coactivation vocabularies goes to docs/images/style-filmstrip.png.

    python -m bench.bench_style            # writes BENCHMARKS.md and the filmstrip
    python -m bench.bench_style --quick    # one short song, prints only
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import soundfile as sf

from bench.report import write_section
from service.body.character import load
from service.dance.choreography import choreograph_song
from service.dance.performance import beat_alignment_score, kinematic_beats, perform
from service.dance.preparation import DanceOptions, prepare
from service.motion.coactivation import span_share
from service.motion.moves import ExplorationConfig
from service.music import analysis as music
from service.music.songgen import SongSpec, synthesize
from service.seeing.render import Camera, follow_targets, render_frames

PAIR = ("snake", "caterpillar")
K = ExplorationConfig().coactivations
SONGS = [("funk-96", SongSpec(bpm=96.0, duration=40.0, style="funk")),
         ("rock-124", SongSpec(bpm=124.0, duration=40.0, style="rock", syncopation=0.2)),
         ("disco-140", SongSpec(bpm=140.0, duration=40.0, style="disco"))]
FILMSTRIP = Path(__file__).resolve().parent.parent / "docs" / "images" / "style-filmstrip.png"


def options(basis: str) -> DanceOptions:
    base = DanceOptions()
    return replace(base, exploration=replace(base.exploration, basis=basis))


def dance(character, artifacts, song_path: Path):
    m = music.analyze(song_path)
    vocab = artifacts.vocabulary
    chor = choreograph_song(m, vocab.features, vocab.graph)
    perf = perform(character, vocab.score(m.beats, m.count_beats, chor.moves, m.duration), lead=vocab.lag)
    danced = m.beats[(m.beats >= m.eight_counts[0, 0]) & (m.beats <= m.eight_counts[-1, 1])]
    bas = beat_alignment_score(danced, kinematic_beats(perf.speed_times, perf.body_speed))
    return perf, bas


def filmstrip(characters, performances, path: Path, frames: int = 6) -> None:
    """One row per body: `frames` evenly spaced frames of its performance past the first and last two seconds,
    seen from the side, side by side."""
    rows = []
    for ch, perf in zip(characters, performances):
        picks = np.linspace(perf.fps * 2, len(perf.frame_times) - 1 - perf.fps * 2, frames).round().astype(int)
        targets = follow_targets(perf.link_positions, perf.fps)[picks]
        images = render_frames(ch, perf.link_positions[picks], perf.link_orientations[picks], 320, 200,
                               targets=targets, camera=Camera(direction=(0.0, -1.0, 0.55)))
        rows.append(np.concatenate(list(images), axis=1))
    path.parent.mkdir(parents=True, exist_ok=True)
    plt.imsave(path, np.concatenate(rows, axis=0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    songs = SONGS[:1] if args.quick else SONGS
    if args.quick:
        songs = [(songs[0][0], replace(songs[0][1], duration=16.0))]
    start = time.time()
    rows, strip = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        os.environ.setdefault("COACTIVE_HOME", str(Path(tmp) / "home"))
        paths = []
        for i, (name, spec) in enumerate(songs):
            song = synthesize(spec, seed=7100 + i)
            paths.append(Path(tmp) / f"{name}.wav")
            sf.write(paths[-1], song.y, song.sr)
        bodies = {n: load(n) for n in PAIR}
        prepared = {(n, b): prepare(bodies[n], options(b)) for n in PAIR for b in ("joint", "coactivation")}
        spans = {n: prepared[(n, "joint")].coactivations.matrix(K) for n in PAIR}
        for n in PAIR:
            other = PAIR[1 - PAIR.index(n)]
            for b in ("joint", "coactivation"):
                art = prepared[(n, b)]
                for (song_name, _), path in zip(songs, paths):
                    perf, bas = dance(bodies[n], art, path)
                    own, theirs = span_share(perf.joint_angles, spans[n]), span_share(perf.joint_angles, spans[other])
                    rows.append((n, b, song_name, len(art.vocabulary.moves), not perf.fell, bas, own, theirs))
                    print(rows[-1], flush=True)
                    if b == "coactivation" and song_name == songs[0][0]:
                        strip[n] = perf
    table = [f"| body | moves drawn | vocabulary size | songs | survived | BAS (mean) | own top-{K} span | "
             "other body's span |",
             "|---|---|---|---|---|---|---|---|"]
    for n in PAIR:
        for b in ("joint", "coactivation"):
            r = [x for x in rows if x[0] == n and x[1] == b]
            table.append(f"| {n} | {'per DOF' if b == 'joint' else 'coactivation basis'} | {r[0][3]} | {len(r)} | "
                         f"{sum(x[4] for x in r)}/{len(r)} | {np.mean([x[5] for x in r]):.3f} | "
                         f"{np.mean([x[6] for x in r]):.2f} | {np.mean([x[7] for x in r]):.2f} |")
    text = "\n".join([
        f"Wall time {time.time() - start:.0f} s, one process. "
        f"The snake and the caterpillar (one body, babbled along different axes), each with a per-DOF vocabulary "
        f"and one in the basis of its own top-{K} coactivations (default babble, exploration and seed), dancing "
        f"{len(songs)} generated songs of {songs[0][1].duration:.0f} s (held-out seeds 7100+) with the open-loop "
        "clock. Style: the share of the performed joint motion (DOF angles at each frame, about their mean) that "
        f"lies in the span of the body's own top-{K} coactivations and in the other body's; a random {K}-dimensional "
        f"span would hold about {K}/{bodies[PAIR[0]].dof_count} of an evenly spread motion. BAS against the "
        "danced beats.", "",
        *table, "",
        "![The snake (top) and the caterpillar (bottom) dancing the same song in their coactivation vocabularies]"
        "(docs/images/style-filmstrip.png)",
    ])
    print(text)
    if not args.quick:
        filmstrip([load(n) for n in PAIR], [strip[n] for n in PAIR], FILMSTRIP)
        write_section("style", "Dances in each body's own style: per-DOF moves against the coactivation basis", text)


if __name__ == "__main__":
    main()
