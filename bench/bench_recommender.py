"""Recommender benchmark: search quality against the exact optimum, learning from a simulated animator,
and the latency of recommend, re-recommend after one lock and alternatives, in process.

Search quality: random songs of 7 counts and vocabularies of 5 moves, small enough to score
every dance the graph allows; the beam's best score as a fraction of the optimum for B = 1,
4, 8, 16, 24, 32, 64, left to right and highlights first. Learning: simulated animators
(`service.dance.animator`) with seeded hidden weights edit the recommendations of 10
songs in turn until satisfied, with the weights re-fitted after each song or not, then 3
held-out songs. Latency: a synthetic 3-minute song of 96 eight-counts (bench_choreography's)
and 200 moves, the per-song tables cached as the service caches them; the dances found there are
measured by `evaluation.evaluate`, as the dance report measures a performed one. Latency through
gRPC is `bench_recommender_grpc`'s.

    python -m bench.bench_recommender            # writes BENCHMARKS.md
    python -m bench.bench_recommender --quick    # fewer runs, prints only
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

from bench.bench_choreography import synthetic_song, synthetic_vocabulary
from service.dance.animator import Animator, edit_until_satisfied
from service.dance.choreography import (
    DEFAULT_BEAM_WIDTH,
    ORDERS,
    TERMS,
    _adjacency,
    _highlight_moves,
    _histories,
    _stacked,
    _terms,
    alternatives,
    choreograph,
    score_tables,
)
from service.dance.editing import Context
from service.dance.evaluation import evaluate
from service.dance.preferences import Taste, fit_taste
from service.motion.move_graph import build_move_graph

WIDTHS = (1, 4, 8, 16, 24, 32, 64)
NARROW = 8  # the default width before the search was compiled; its latency is timed beside the default's


def optimum(melody, segment, feats, graph, held: dict[int, int] | None = None) -> float:
    """The best total score over every dance the graph allows, by enumeration; `held` counts keep their move."""
    t = score_tables(melody, segment, feats)
    p, q = melody.shape[0], len(feats)
    adj = _adjacency(graph, q)
    dances = np.array(list(itertools.product(range(q), repeat=p)))
    dances = dances[adj[dances[:, :-1], dances[:, 1:]].all(axis=1)]
    for count, move in (held or {}).items():
        dances = dances[dances[:, count] == move]
    echo = np.where(t.echo >= 0, dances[:, np.maximum(t.echo, 0)], -1)
    total = _stacked(_terms(t, np.arange(p)[None, :], _histories(dances), echo, dances)).sum(axis=(0, 2))
    return float(total.max())


def search_quality(instances: int) -> str:
    ratios = {(o, b): [] for o in (*ORDERS, "held") for b in WIDTHS}
    for i in range(instances):
        rng = np.random.default_rng(i)
        feats = synthetic_vocabulary(5, seed=i)
        graph = build_move_graph(feats, k=2)
        melody, segment = rng.random((7, 8)), rng.integers(0, 2, 7)
        best = optimum(melody, segment, feats, graph)
        t = score_tables(melody, segment, feats)
        held = _highlight_moves(t, _adjacency(graph, len(feats)), {}, melody.mean(axis=1))
        best_held = optimum(melody, segment, feats, graph, held)
        for o, b in ratios:
            order = "highlights_first" if o == "held" else o
            found = choreograph(melody, segment, feats, graph, beam_width=b, order=order).total_score
            top = best_held if o == "held" else best
            ratios[(o, b)].append(found / top if top > 0 else float(found >= top))
    names = {"left_to_right": "left to right", "highlights_first": "highlights first",
             "held": "highlights first, against the optimum with its highlights held"}
    rows = [f"| {names[o]} | " + " | ".join(f"{np.mean(ratios[(o, b)]):.3f} ({np.min(ratios[(o, b)]):.3f})"
                                            for b in WIDTHS) + " |" for o in names]
    return "\n".join([f"Beam score / exact optimum, mean (worst) over {instances} random instances of 7 counts and "
                      f"5 moves (every dance the graph allows enumerated); the default width is {DEFAULT_BEAM_WIDTH}. "
                      "Highlights first holds the best-fitting move on each peak before it searches, which the "
                      "unconstrained optimum need not dance; the third row compares it with the best dance that "
                      "holds the same highlights, the search's own shortfall.", "",
                      "| order | " + " | ".join(f"B={b}" for b in WIDTHS) + " |",
                      "|---|" + "---|" * len(WIDTHS), *rows])


def learning(animators: int, songs: int = 10, held_out: int = 3) -> str:
    feats = synthetic_vocabulary(30)
    graph = build_move_graph(feats)

    def song(i):
        melody, segment = synthetic_song(24, seed=1000 + i)
        return Context(melody, segment, feats, graph)

    table = {False: np.zeros((animators, songs + held_out)), True: np.zeros((animators, songs + held_out))}
    for a in range(animators):
        rng = np.random.default_rng(a)
        hidden = {k: float(v) for k, v in zip(TERMS, rng.uniform(0.0, 3.0, len(TERMS)))}
        hidden["transition"] = 0.0
        animator = Animator(hidden, tolerance=0.05)
        for learn in (False, True):
            prefs, taste = [], Taste()
            for i in range(songs + held_out):
                edited = edit_until_satisfied(animator, song(i if i < songs else 500 + i), taste)
                table[learn][a, i] = edited.edits
                if learn and i < songs:
                    prefs += edited.preferences
                    taste = fit_taste(prefs)
    header = "| | " + " | ".join(str(i + 1) for i in range(songs)) + " | held out |"
    rows = [f"| {'with learning' if learn else 'default weights'} | "
            + " | ".join(f"{table[learn][:, i].mean():.1f}" for i in range(songs))
            + f" | {table[learn][:, songs:].mean():.1f} |" for learn in (False, True)]
    return "\n".join([f"Edits per song until the simulated animator is satisfied, mean over {animators} animators "
                      "with seeded hidden weights (24 counts, 30 moves); with learning the weights are re-fitted "
                      "after each song, and the held-out songs use the weights learned from all 10.", "",
                      header, "|---|" + "---|" * (songs + 1), *rows])


def percentiles(fn, runs: int) -> str:
    fn()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return f"{1e3 * np.percentile(times, 50):.1f} / {1e3 * np.percentile(times, 99):.1f}"


def latency(runs: int) -> str:
    melody, segment = synthetic_song(96)
    feats = synthetic_vocabulary(200)
    graph = build_move_graph(feats)
    ctx = Context(melody, segment, feats, graph)
    tables = ctx.tables
    dance = choreograph(melody, segment, feats, graph, tables=tables)
    rows, judged = [], []
    for order in ORDERS:
        rec = percentiles(lambda: choreograph(melody, segment, feats, graph, tables=tables, order=order), runs)
        rerec = percentiles(lambda: choreograph(melody, segment, feats, graph, tables=tables, order=order,
                                                locked={40: dance.moves[40]}), runs)
        cold = percentiles(lambda: choreograph(melody, segment, feats, graph, order=order), max(5, runs // 5))
        rows.append(f"| {order.replace('_', ' ')} | {rec} | {rerec} | {cold} |")
        measured = evaluate(choreograph(melody, segment, feats, graph, tables=tables, order=order).moves, segment)
        judged.append(f"| {order.replace('_', ' ')} | {measured.distinct_moves} | {measured.longest_repeat} | "
                      f"{measured.section_consistency:.2f} |")
    narrow = percentiles(lambda: choreograph(melody, segment, feats, graph, tables=tables, beam_width=NARROW), runs)
    rows.append(f"| left to right, B={NARROW} | {narrow} | | |")
    alt = percentiles(lambda: alternatives(40, dance, melody, segment, feats, graph, tables=tables), runs)
    return "\n".join([f"In process, one thread: 96 eight-counts, 200 moves, the default B={DEFAULT_BEAM_WIDTH}; ms p50 / p99 of {runs} calls.", "",
                      "| order | recommend (tables cached) | re-recommend after one lock | recommend building "
                      "the tables |", "|---|---|---|---|", *rows, "",
                      f"`alternatives` for one count (tables cached): {alt} ms.", "",
                      "The recommended dances of that song, measured by `evaluation.evaluate` (the dance report's "
                      "measures; no performance here, so no beat alignment or speed-melody correlation):", "",
                      "| order | distinct moves | longest repeat | section consistency |", "|---|---|---|---|",
                      *judged])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer runs, print only")
    args = parser.parse_args()
    body = "\n\n".join([search_quality(5 if args.quick else 30), learning(1 if args.quick else 4),
                        latency(10 if args.quick else 200)])
    print(body)
    if not args.quick:
        from bench.report import write_section

        write_section("recommender", "Recommender: search quality, learning, latency", body,
                      "python -m bench.bench_recommender")


if __name__ == "__main__":
    main()
