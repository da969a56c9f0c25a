"""The gRPC service under load: recommend and edit latency with 16 clients on loopback.

A real `coactive serve` process with the default options (salamander, 24-move vocabulary)
gets a generated 3-minute song. Then 16 client processes (as 16 animators' sessions would be,
so no client waits on another's interpreter lock), each on its own channel, loop
for a bounded time and count: recommend a choreography, then edit it four times (set
move, each on the version the last answer gave); then the same clients only edit.
Reported: p50 and p99 latency of each
kind of call, throughput and failed calls (goals: edit p99 <= 100 ms, 0 failures). The
service layer's cost is the ratio of recommend through gRPC (one client, idle server)
to the same search in process (`editing.start` on the same analysis and vocabulary).
"""

from __future__ import annotations

import os
import sys
import tempfile
import multiprocessing
import time
from pathlib import Path

import numpy as np
import soundfile as sf

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.report import median, write_section  # noqa: E402
from client_plugin.batch import Client, upload_requests  # noqa: E402
from service.api import coactive_pb2 as pb  # noqa: E402
from service.server.local_server import LocalServer  # noqa: E402
from service.music.songgen import SongSpec, synthesize  # noqa: E402

CLIENTS = int(os.environ.get("BENCH_CLIENTS", "16"))
SECONDS = float(os.environ.get("BENCH_SECONDS", "60"))
MAX_ROUNDS = int(os.environ.get("BENCH_MAX_ROUNDS", "2000"))  # per client, so the run is bounded in count too
EDIT_SECONDS = float(os.environ.get("BENCH_EDIT_SECONDS", "30"))
EDITS_PER_ROUND = 4


def percentile(xs, q) -> float:
    return float(np.percentile(xs, q)) * 1000 if xs else float("nan")


def load_client(address, song_id, stop_at, recommend: bool = True) -> tuple[dict, int]:
    """Rounds of one recommend and four edits (or, without `recommend`, edits of one choreography)."""
    import grpc

    client = Client(grpc.insecure_channel(address), retries=0)
    mine = {"recommend": [], "edit": []}
    errors = 0
    chor = None
    for round_ in range(MAX_ROUNDS):
        if time.monotonic() > stop_at:
            break
        try:
            if recommend or chor is None:
                t = time.perf_counter()
                chor = client.choreographies.Recommend(pb.RecommendRequest(song_id=song_id, character="salamander",
                                                                           seed=round_), timeout=30)
                if recommend:
                    mine["recommend"].append(time.perf_counter() - t)
            for k in range(EDITS_PER_ROUND):
                count = (round_ + k) % len(chor.moves)
                move = (chor.moves[count] + 1) % chor.vocabulary_size
                t = time.perf_counter()
                chor = client.choreographies.SetMove(pb.SetMoveRequest(choreography_id=chor.id, version=chor.version,
                                                                       count=count, move=move), timeout=30)
                mine["edit"].append(time.perf_counter() - t)
        except grpc.RpcError:
            errors += 1
    client.channel.close()
    return mine, errors


def main() -> None:
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        song = synthesize(SongSpec(bpm=122.0, duration=180.0, style="rock", syncopation=0.2), seed=11)
        path = tmp / "song3min.wav"
        sf.write(path, song.y, song.sr)
        (tmp / "home").mkdir()
        server = LocalServer(tmp / "home")
        os.environ["COACTIVE_HOME"] = str(tmp / "home")
        try:
            client = Client(server.channel(), retries=0)
            uploaded = client.songs.UploadSong(upload_requests(path), timeout=120)
            client.songs.AnalyzeSong(pb.AnalyzeSongRequest(song_id=uploaded.id), timeout=600)
            job = client.jobs.StartJob(pb.StartJobRequest(kind=pb.JOB_KIND_VOCABULARY, character="salamander"),
                                       timeout=30)
            last = list(client.jobs.WatchJob(pb.GetJobRequest(job_id=job.id), timeout=1800))[-1]
            assert last.state == pb.JOB_STATE_SUCCEEDED, last.message

            request = pb.RecommendRequest(song_id=uploaded.id, character="salamander")
            client.choreographies.Recommend(request, timeout=60)
            grpc_times = []
            for _ in range(30):
                t = time.perf_counter()
                chor = client.choreographies.Recommend(request, timeout=60)
                grpc_times.append(time.perf_counter() - t)
            local_times = in_process_recommend(server.home, uploaded.id)

            latencies, failures, elapsed = run_load(server.address, uploaded.id, SECONDS, recommend=True)
            edits_only, edit_failures, edit_elapsed = run_load(server.address, uploaded.id, EDIT_SECONDS,
                                                               recommend=False)
            load_after = os.getloadavg()[0]
            client.channel.close()
        finally:
            server.stop()

    calls = sum(len(v) for v in latencies.values())
    rows = [f"| {kind}, mixed | {len(v)} | {percentile(v, 50):.1f} | {percentile(v, 99):.1f} |"
            for kind, v in latencies.items()]
    e = edits_only["edit"]
    rows.append(f"| edit, edits only | {len(e)} | {percentile(e, 50):.1f} | {percentile(e, 99):.1f} |")
    ratio = median(grpc_times) / median(local_times)
    body = f"""
Salamander, default vocabulary ({chor.vocabulary_size} moves), a generated 3-minute song at 122 BPM
({len(chor.moves)} eight-counts). Server: `coactive serve` on 127.0.0.1, the embedded SQLite store
(WAL, sync NORMAL: an accepted edit survives a kill -9 of the server).

{CLIENTS} client processes, each on its own channel, for {elapsed:.0f} s (at most {MAX_ROUNDS} rounds each); a round is one
recommend and {EDITS_PER_ROUND} edits (set move, on the version the last answer gave).

| call | count | p50 ms | p99 ms |
|---|---|---|---|
{chr(10).join(rows)}

Mixed: {calls / elapsed:.0f} calls/s, {sum(failures)} failed calls (goal 0). Then {CLIENTS} clients for
{edit_elapsed:.0f} s doing only edits (each on its own choreography): {len(e) / edit_elapsed:.0f} edits/s,
{sum(edit_failures)} failed. Edit p99 goal: 100 ms. The clients have no think time, so the server runs
saturated and every call also waits for the calls queued before it; the client processes run on the
same cores as the server. Recommend's beam search runs on the executor's worker processes, edits and
everything else in the server process. Load average (1 min) {load_before:.1f} before the run and
{load_after:.1f} after the load phases, on {os.cpu_count()} cores (the figure after includes this benchmark's own client processes).

Service layer cost, one client on an idle server: recommend through gRPC {median(grpc_times) * 1000:.1f} ms (median of 30)
against {median(local_times) * 1000:.1f} ms for the same search in process: ratio {ratio:.2f}.
"""
    print(body)
    write_section("service", "gRPC service", body, command="python -m bench.bench_service")


def run_load(address, song_id, seconds, recommend):
    """CLIENTS client processes started together; CLOCK_MONOTONIC is shared, so one stop time bounds them all."""
    latencies = {"recommend": [], "edit": []}
    failures: list[int] = []
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(CLIENTS) as pool:
        pool.map(time.sleep, [0.0] * CLIENTS)  # every client process is up before the clock starts
        stop_at = time.monotonic() + seconds
        t0 = time.perf_counter()
        results = pool.starmap(load_client, [(address, song_id, stop_at, recommend)] * CLIENTS, chunksize=1)
        elapsed = time.perf_counter() - t0
    for mine, errors in results:
        for k, v in mine.items():
            latencies[k] += v
        failures.append(errors)
    return latencies, failures, elapsed


def in_process_recommend(home: Path, song_id: str) -> list[float]:
    """`editing.start` on the analysis and vocabulary the server stored: the search without the service."""
    from service.body import character
    from service.dance import editing
    from service.server import worker
    from service.server.db import Store
    from service.dance.vocabulary import Vocabulary

    analysis = Store(home / "service").analysis(song_id)
    options = worker.ServiceOptions()
    vocab = Vocabulary.load(worker.vocabulary_folder(character.load("salamander"), options))
    ctx = editing.Context(np.asarray(analysis["count_melody"]), np.asarray(analysis["count_segments"]),
                          vocab.features, vocab.graph, beam_width=options.beam_width)
    editing.start(ctx)
    times = []
    for _ in range(30):
        t = time.perf_counter()
        editing.start(ctx)
        times.append(time.perf_counter() - t)
    return times


if __name__ == "__main__":
    main()
