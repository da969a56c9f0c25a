"""Choreography benchmark: how long the beam search takes for a 3-minute song.

A synthetic song of 48 eight-counts (3 minutes at 128 BPM if a count spans eight beats;
96 counts if it spans eight half-beats, timed too) with verse/chorus/bridge sections and
a melody line that swells and falls, against random vocabularies of 50, 100 and 200
moves joined by `build_move_graph`. Reported: the median and fastest wall time of
`choreograph` (beam width 8, also 32), with and without animator locks, of
`build_move_graph`, and of `alternatives` for one count.

    python -m bench.bench_choreography            # writes BENCHMARKS.md
    python -m bench.bench_choreography --quick    # fewer runs, prints only
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from service.dance.choreography import alternatives, choreograph
from service.motion.move_graph import MoveFeatures, build_move_graph

COUNTS = 48
SECTIONS = [0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2]  # verse, chorus, bridge: four counts each, played four times


def synthetic_song(counts: int = COUNTS, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(counts * 8) / 8
    melody = 0.5 + 0.3 * np.sin(2 * np.pi * t / 12) + 0.15 * np.sin(2 * np.pi * t) + 0.05 * rng.standard_normal(t.size)
    segment = np.resize(SECTIONS, counts)
    return np.clip(melody, 0, 1).reshape(counts, 8), segment


def synthetic_vocabulary(moves: int, dofs: int = 48, seed: int = 0) -> list[MoveFeatures]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(moves):
        phase = np.linspace(0, 2 * np.pi, 32) * rng.integers(1, 4) + rng.uniform(0, 2 * np.pi)
        profile = rng.uniform(0.5, 5.0) * (1 + np.abs(np.sin(phase)))
        out.append(MoveFeatures(profile, profile.mean(), rng.uniform(0.02, 0.2), rng.uniform(0, 5e-3),
                                str(rng.choice(["forward", "backward", "still"])), rng.random(dofs) < 0.3))
    return out


def timed(fn, runs: int) -> str:
    """Median and fastest of `runs` calls, in ms."""
    fn()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return f"{1e3 * np.median(times):.1f} ({1e3 * np.min(times):.1f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer runs, print only")
    args = parser.parse_args()
    runs = 5 if args.quick else 30
    melody, segment = synthetic_song()
    rows = []
    for moves in (50, 100, 200):
        feats = synthetic_vocabulary(moves)
        graph_ms = timed(lambda: build_move_graph(feats), max(3, runs // 5))
        graph = build_move_graph(feats)
        degree = np.mean([len(nb) for nb in graph.neighbours])
        locks = {5: 1, 20: 2, 21: 3, 40: 4}
        b8 = timed(lambda: choreograph(melody, segment, feats, graph, beam_width=8), runs)
        b8_locked = timed(lambda: choreograph(melody, segment, feats, graph, beam_width=8, locked=locks), runs)
        b32 = timed(lambda: choreograph(melody, segment, feats, graph, beam_width=32), runs)
        dance = choreograph(melody, segment, feats, graph)
        alt = timed(lambda: alternatives(20, dance, melody, segment, feats, graph), runs)
        rows.append(f"| {moves} | {degree:.1f} | {b8} | {b8_locked} | {b32} | {alt} | {graph_ms} |")
    long_melody, long_segment = synthetic_song(2 * COUNTS)
    feats = synthetic_vocabulary(200)
    graph = build_move_graph(feats)
    long_song = timed(lambda: choreograph(long_melody, long_segment, feats, graph, beam_width=8), runs)
    body = "\n".join([
        f"`choreograph` on a synthetic 3-minute song ({COUNTS} eight-counts, sections of four counts) "
        f"with random move vocabularies; milliseconds, median (fastest) of {runs} runs, one process. "
        f"The machine is shared with other jobs, so medians carry their load; the fastest run comes closest to the cost on an idle core.",
        "",
        "| moves | mean neighbours | B=8 | B=8, 4 locks | B=32 | `alternatives` (one count) | `build_move_graph` |",
        "|---|---|---|---|---|---|---|",
        *rows,
        "",
        f"{2 * COUNTS} eight-counts, 200 moves, B=8: {long_song} ms.",
    ])
    print(body)
    if not args.quick:
        from bench.report import write_section

        write_section("choreography", "Beam search", body)


if __name__ == "__main__":
    main()
