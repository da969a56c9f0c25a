"""Recommender latency through gRPC: recommend, re-recommend after one lock and alternatives for one count.

A real `coactive serve` on loopback (`LocalServer`) gets a generated 3-minute song, which it
uploads and analyses as any client's song. The salamander's 200-move vocabulary is written
into the server's store where a vocabulary job writes it (`preparation.save_artifacts`: a
real 12-episode babble and its coactivations, then the vocabulary and the `complete`
marker), so the server finds it as it would a job's. The 200 moves are not found by physics
(random exploration validates every move and would take hours on this machine): they are
unvalidated random moves of the salamander's shape (`moves.random_move`) with the synthetic
features `bench_recommender` times in process (`bench_choreography.synthetic_vocabulary`) and
their move graph. Recommend, re-recommend and alternatives read only the features and the
graph, so their cost is that of a discovered vocabulary of 200; performing this one would
not be meaningful.

Each client process, on its own channel and as its own user, loops rounds of: recommend,
lock one count, re-recommend, alternatives for one count; with 1 client, then 16 at once
(no think time, so the 16 share the server's cores and queue behind each other). The same
search is timed in process on the server's analysis for the service layer's share.

    python -m bench.bench_recommender_grpc            # writes BENCHMARKS.md
    python -m bench.bench_recommender_grpc --quick    # fewer rounds, prints only
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import tempfile
import time
from pathlib import Path

import grpc
import numpy as np
import soundfile as sf

from bench.bench_choreography import synthetic_vocabulary
from bench.report import write_section
from client_plugin.batch import Client, upload_requests
from service.api import coactive_pb2 as pb
from service.body import character
from service.dance import editing
from service.dance.preparation import save_artifacts
from service.dance.vocabulary import Vocabulary
from service.motion.babble import babble
from service.motion.coactivation import coactivations
from service.motion.move_graph import build_move_graph
from service.motion.moves import random_move
from service.executor import make_executor
from service.music.songgen import SongSpec, synthesize
from service.server import worker
from service.server.choreographies import ChoreographyBook, Choreographies
from service.server.config import Config
from service.server.db import Store
from service.server.engine import Engine
from service.server.local_server import LocalServer

MOVES = 200
BABBLE = 12
SERVER_ARGS = ("--babble-episodes", str(BABBLE), "--moves", str(MOVES))
WORKERS = 2  # the server's worker processes, as `coactive serve` starts them by default
CALLS = ("recommend", "lock", "re-recommend", "alternatives")


def server_options() -> worker.ServiceOptions:
    """The options the server runs with under SERVER_ARGS: they key where it looks for the vocabulary."""
    return worker.ServiceOptions(babble_episodes=BABBLE, moves=MOVES)


def prepare_vocabulary(seed: int = 0) -> Path:
    """The salamander's 200-move vocabulary in the store of COACTIVE_HOME, where a vocabulary job would put it.

    Babble and coactivations are real (they are cheap); the moves are unvalidated random
    moves with synthetic features, so the search sees 200 moves without hours of physics.
    """
    ch = character.load("salamander")
    options = server_options()
    folder = worker.vocabulary_folder(ch, options)
    dance = options.dance()
    corpus = babble(ch, dance.babble)
    rng = np.random.default_rng(seed)
    moves = np.array([random_move(ch, rng, dance.exploration) for _ in range(MOVES)])
    features = synthetic_vocabulary(MOVES, dofs=ch.dof_count, seed=seed)
    vocab = Vocabulary(moves=moves, features=features, graph=build_move_graph(features), lag=0.0, attempts=0)
    save_artifacts(folder, ch, dance, corpus, coactivations(corpus.poses), vocab)
    return folder


def client_rounds(address: str, song_id: str, user: str, rounds: int, start_at: float) -> dict[str, list[float]]:
    """`rounds` of recommend, lock one count, re-recommend, alternatives for one count: seconds per call."""
    client = Client(grpc.insecure_channel(address), retries=0)
    times: dict[str, list[float]] = {k: [] for k in CALLS}

    def timed(kind, call, request):
        t = time.perf_counter()
        answer = call(request, timeout=60)
        times[kind].append(time.perf_counter() - t)
        return answer

    chors = client.choreographies
    while time.monotonic() < start_at:
        time.sleep(0.001)
    for r in range(rounds):
        chor = timed("recommend", chors.Recommend, pb.RecommendRequest(song_id=song_id, character="salamander",
                                                                      user=user))
        count = (7 * r) % len(chor.moves)
        chor = timed("lock", chors.Lock, pb.LockRequest(choreography_id=chor.id, version=chor.version, count=count))
        chor = timed("re-recommend", chors.Rerecommend,
                     pb.EditRequest(choreography_id=chor.id, version=chor.version))
        timed("alternatives", chors.Alternatives,
              pb.AlternativesRequest(choreography_id=chor.id, count=(count + 1) % len(chor.moves), top=5))
    client.channel.close()
    return times


def load(address: str, song_id: str, clients: int, rounds: int) -> tuple[dict[str, list[float]], float]:
    """`clients` processes started together, each as its own user: every call's seconds by kind, and the
    seconds from their common start to the last one's end."""
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(clients) as pool:
        pool.map(time.sleep, [0.0] * clients)  # every client process is up before the clock starts
        start_at = time.monotonic() + 0.5
        results = pool.starmap(client_rounds, [(address, song_id, f"animator{i}", rounds, start_at)
                                               for i in range(clients)], chunksize=1)
        elapsed = time.monotonic() - start_at
    return {k: [t for r in results for t in r[k]] for k in CALLS}, elapsed


def in_process(home: Path, song_id: str, runs: int) -> dict[str, list[float]]:
    """The same recommend, re-recommend and alternatives on the server's analysis and vocabulary, in this process."""
    analysis = Store(home / "service").analysis(song_id)
    vocab = Vocabulary.load(worker.vocabulary_folder(character.load("salamander"), server_options()))
    ctx = editing.Context(np.asarray(analysis["count_melody"]), np.asarray(analysis["count_segments"]),
                          vocab.features, vocab.graph, beam_width=server_options().beam_width)
    session = editing.start(ctx)
    times: dict[str, list[float]] = {"recommend": [], "re-recommend": [], "alternatives": []}
    for r in range(runs):
        count = (7 * r) % ctx.counts
        locked = editing.lock(session, ctx, session.version, count)
        for kind, fn in (("recommend", lambda: editing.start(ctx)),
                         ("re-recommend", lambda: editing.rerecommend(locked, ctx, locked.version)),
                         ("alternatives", lambda: editing.ranked_alternatives(locked, ctx, (count + 1) % ctx.counts, 5))):
            t = time.perf_counter()
            fn()
            times[kind].append(time.perf_counter() - t)
    return times


class Call:
    """The little of a gRPC call's context the servicers read: no deadline, a client that stays."""

    def time_remaining(self):
        return None

    def is_active(self) -> bool:
        return True

    def add_callback(self, callback) -> bool:
        return True

    def abort(self, code, details):
        raise RuntimeError(f"{code}: {details}")


def servicer_parts(song_id: str, runs: int) -> dict[str, list[float]]:
    """One Recommend's parts, timed in the servicer called in this process on the bench's store (no gRPC):
    the whole call, the wait for the search on a worker process, the answer (scoring and message),
    the store's write, and serialising the answer."""
    engine = Engine(Config(options=server_options()), Store(), make_executor(WORKERS, 16))
    servicer = Choreographies(engine, ChoreographyBook(engine))
    times: dict[str, list[float]] = {k: [] for k in ("call", "search", "answer", "store", "serialise")}

    def timing(kind, fn):
        def timed(*args, **kwargs):
            t = time.perf_counter()
            out = fn(*args, **kwargs)
            times[kind].append(time.perf_counter() - t)
            return out
        return timed

    servicer._search = timing("search", servicer._search)
    servicer._message = timing("answer", servicer._message)
    engine.db.add_choreography = timing("store", engine.db.add_choreography)
    request = pb.RecommendRequest(song_id=song_id, character="salamander")
    try:
        for _ in range(runs + WORKERS):
            t = time.perf_counter()
            answer = servicer.Recommend(request, Call())
            times["call"].append(time.perf_counter() - t)
            t = time.perf_counter()
            answer.SerializeToString()
            times["serialise"].append(time.perf_counter() - t)
    finally:
        engine.shutdown()
    return {k: v[WORKERS:] for k, v in times.items()}  # the first calls load each worker's tables


def cpu_seconds(pid: int) -> float:
    """User and system CPU seconds of the process and its live descendants (the executor's workers), from /proc."""
    ticks = os.sysconf("SC_CLK_TCK")
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    total = (int(fields[11]) + int(fields[12])) / ticks
    for task in Path(f"/proc/{pid}/task").iterdir():
        for child in (task / "children").read_text().split():
            total += cpu_seconds(int(child))
    return total


def ms(xs, q) -> str:
    return f"{1e3 * np.percentile(xs, q):.1f}" if xs else "-"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer rounds, print only")
    args = parser.parse_args()
    single_rounds, many_rounds = (5, 2) if args.quick else (60, 15)
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        home = Path(tmp) / "home"
        home.mkdir()
        os.environ["COACTIVE_HOME"] = str(home)
        prepare_vocabulary()
        song = synthesize(SongSpec(bpm=122.0, duration=180.0, style="rock", syncopation=0.2), seed=11)
        path = Path(tmp) / "song3min.wav"
        sf.write(path, song.y, song.sr)
        server = LocalServer(home, *SERVER_ARGS)
        try:
            client = Client(server.channel(), retries=0)
            song_id = client.songs.UploadSong(upload_requests(path), timeout=120).id
            client.songs.AnalyzeSong(pb.AnalyzeSongRequest(song_id=song_id), timeout=600)
            chor = client.choreographies.Recommend(pb.RecommendRequest(song_id=song_id, character="salamander"),
                                                   timeout=120)  # warms the caches: analysis, vocabulary, tables
            client.channel.close()
            measured, cpu, cores = {}, {}, {}
            for n in (1, 16):
                before = cpu_seconds(server.proc.pid)
                measured[n], elapsed = load(server.address, song_id, n, single_rounds if n == 1 else many_rounds)
                spent = cpu_seconds(server.proc.pid) - before
                cpu[n], cores[n] = spent / (n * (single_rounds if n == 1 else many_rounds)), spent / elapsed
            local = in_process(home, song_id, 3 if args.quick else 30)
        finally:
            server.stop()
        parts = servicer_parts(song_id, 3 if args.quick else 30)
    load_after = os.getloadavg()[0]
    rows = []
    for kind in CALLS:
        cells = " | ".join(f"{ms(measured[n][kind], 50)} / {ms(measured[n][kind], 99)}" for n in (1, 16))
        local_cell = f"{ms(local[kind], 50)} / {ms(local[kind], 99)}" if kind in local else "-"
        rows.append(f"| {kind} | {cells} | {local_cell} |")
    body = f"""
Salamander with a {chor.vocabulary_size}-move vocabulary, a generated 3-minute song at 122 BPM
({len(chor.moves)} eight-counts, analysed by the server), beam width {server_options().beam_width}, left to right.
The vocabulary is not discovered by physics: the benchmark writes it into the server's store where a
vocabulary job would (a real {BABBLE}-episode babble, then {MOVES} unvalidated random moves with the synthetic
features and move graph `bench_recommender` times in process), because random exploration of {MOVES} validated
moves takes hours here; recommend, re-recommend and alternatives read only the features and the graph.

Each client process (its own channel, its own user) loops: recommend, lock one count, re-recommend,
alternatives for the next count. 1 client: {single_rounds} rounds; 16 clients at once, no think time:
{many_rounds} rounds each ({16 * many_rounds} calls of each kind). In process: the same calls on the server's
analysis and vocabulary in this process, {3 if args.quick else 30} runs. ms p50 / p99.

| call | 1 client | 16 clients | in process |
|---|---|---|---|
{chr(10).join(rows)}

Where the time goes. With 1 client, recommend spends {ms(local["recommend"], 50)} ms (in-process median) in the
beam search and the rest of its {ms(measured[1]["recommend"], 50)} ms in the service. One Recommend in the servicer,
called in this process on the same store without gRPC ({3 if args.quick else 30} calls, medians): {ms(parts["call"], 50)} ms in all, of
which waiting for the search on a worker process (the search and the hop to it) {ms(parts["search"], 50)} ms,
the answer (scoring every count under the animator's weights, the message) {ms(parts["answer"], 50)} ms and
the store's write (SQLite) {ms(parts["store"], 50)} ms; serialising the answer {1e3 * np.median(parts["serialise"]):.2f} ms; the rest
of the 1-client time is gRPC and the loopback. CPU time of the server and its worker
processes per round (four calls), from /proc: {1e3 * cpu[1]:.0f} ms with 1 client, {1e3 * cpu[16]:.0f} ms with 16,
and with 16 clients the server and its workers used {cores[16]:.2f} cores on average over the phase. With no
think time 16 clients keep 16 rounds in flight, so each round waits for the others' CPU: 16 x
{1e3 * cpu[16]:.0f} ms / {cores[16]:.2f} cores = {16e3 * cpu[16] / cores[16]:.0f} ms per round, which the calls of a round
share. The 16-client figures are that queue, set by the CPU per call and the cores this machine leaves the server.

The 2 cores are shared with the client processes and with whatever else runs on the machine (load average
{load_before:.1f} before the run, {load_after:.1f} after it), so these figures are noisy.
"""
    print(body)
    if not args.quick:
        write_section("recommender-grpc", "Recommender through gRPC: latency with 1 and 16 clients", body,
                      "python -m bench.bench_recommender_grpc")


if __name__ == "__main__":
    main()
