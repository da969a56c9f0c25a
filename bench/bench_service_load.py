"""The service stays up for everyone: short calls beside hundreds of long ones, and memory over a soak.

A real `coactive serve` process with its default limits (64 request threads; 16 watch
streams, 8 uploads, 16 heavy calls at once; uploads ended after 30 s idle) and a small
vocabulary (12 babble episodes, 4 moves: edits cost the same on any vocabulary). A move
discovery job with a budget it never spends runs all along, so WatchJob streams stay open.

1. Baseline: 16 client processes edit their own choreographies for BENCH_LOAD_SECONDS
   while a prober calls Health.Check every 20 ms.
2. The same, with 200 WatchJob streams and 50 stalled uploads (a header, then nothing; each
   re-opened a second after it ends) held open by this process. Reported: how many were
   admitted and refused, health and edit p50/p99 (goal: p99 under 100 ms, as in the
   baseline) and failed calls (goal: 0).
3. A soak of BENCH_SOAK_SECONDS of mixed calls (recommend with random seeds on random songs
   of 8, get, edit, analyse, describe) by 4 client threads; the server's resident memory is
   sampled every 5 s (goal: flat within 10% after the first tenth of the soak).
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import soundfile as sf

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import grpc  # noqa: E402
from grpc_health.v1 import health_pb2, health_pb2_grpc  # noqa: E402

from bench.bench_service import CLIENTS, percentile, run_load  # noqa: E402
from bench.report import write_section  # noqa: E402
from client_plugin.batch import Client, upload_requests  # noqa: E402
from service.api import coactive_pb2 as pb  # noqa: E402
from service.music.songgen import SongSpec, synthesize  # noqa: E402
from service.server.local_server import LocalServer  # noqa: E402

LOAD_SECONDS = float(os.environ.get("BENCH_LOAD_SECONDS", "60"))
SOAK_SECONDS = float(os.environ.get("BENCH_SOAK_SECONDS", "600"))
WATCHES = 200
STALLED = 50
SOAK_SONGS = 8
SERVER_ARGS = ("--babble-episodes", "12", "--moves", "4")


def rss_mb(pid: int) -> float:
    """The process's resident memory in MB (from /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


class Prober(threading.Thread):
    """Health.Check every 20 ms until stopped: latencies and failures."""

    def __init__(self, address: str):
        super().__init__(daemon=True)
        self.address, self.times, self.failed = address, [], 0
        self.stop = threading.Event()

    def run(self):
        with grpc.insecure_channel(self.address) as channel:
            health = health_pb2_grpc.HealthStub(channel)
            while not self.stop.wait(0.02):
                t = time.perf_counter()
                try:
                    health.Check(health_pb2.HealthCheckRequest(), timeout=5)
                    self.times.append(time.perf_counter() - t)
                except grpc.RpcError:
                    self.failed += 1


class Hold:
    """200 WatchJob streams and 50 stalled uploads held open from this process."""

    def __init__(self, address: str, job_id: str):
        self.channel = grpc.insecure_channel(address)
        self.client = Client(self.channel, retries=0)
        self.release = threading.Event()
        self.watches = [self.client.jobs.WatchJob(pb.GetJobRequest(job_id=job_id), timeout=3600)
                        for _ in range(WATCHES)]
        self.uploads = {"opened": 0, "refused": 0, "ended idle": 0}
        self._lock = threading.Lock()
        self.keepers = [threading.Thread(target=self._keep_stalled, daemon=True) for _ in range(STALLED)]
        for t in self.keepers:
            t.start()

    def _stalled(self):
        yield pb.UploadSongRequest(header=pb.UploadHeader(filename="stalled.wav", size=10_000_000))
        self.release.wait()

    def _keep_stalled(self):
        while not self.release.is_set():
            with self._lock:
                self.uploads["opened"] += 1
            try:
                self.client.songs.UploadSong(self._stalled(), timeout=3600)
            except grpc.RpcError as e:
                key = "refused" if e.code() == grpc.StatusCode.RESOURCE_EXHAUSTED else "ended idle"
                with self._lock:
                    self.uploads[key] += 1
            self.release.wait(1.0)

    def watch_counts(self) -> tuple[int, int]:
        """(open, refused) of the WatchJob streams."""
        refused = sum(1 for w in self.watches if w.done() and w.code() == grpc.StatusCode.RESOURCE_EXHAUSTED)
        return sum(1 for w in self.watches if not w.done()), refused

    def close(self):
        self.release.set()
        for w in self.watches:
            w.cancel()
        for t in self.keepers:
            t.join(30)
        self.channel.close()


def phase(address: str, song_id: str) -> dict:
    prober = Prober(address)
    prober.start()
    latencies, failures, elapsed = run_load(address, song_id, LOAD_SECONDS, recommend=False)
    prober.stop.set()
    prober.join(10)
    return {"health": prober.times, "health_failed": prober.failed, "edit": latencies["edit"],
            "edit_failed": sum(failures), "elapsed": elapsed}


def soak(server: LocalServer, song_ids: list[str]) -> tuple[list[tuple[float, float]], int, int]:
    """Mixed calls by 4 threads for SOAK_SECONDS; the server's RSS every 5 s, calls made and failed."""
    stop_at = time.monotonic() + SOAK_SECONDS
    counts = {"calls": 0, "failed": 0}
    lock = threading.Lock()

    def client_loop(seed: int):
        rng = np.random.default_rng(seed)
        client = Client(grpc.insecure_channel(server.address), retries=0)
        while time.monotonic() < stop_at:
            song = song_ids[int(rng.integers(len(song_ids)))]
            try:
                client.songs.AnalyzeSong(pb.AnalyzeSongRequest(song_id=song), timeout=120)
                chor = client.choreographies.Recommend(pb.RecommendRequest(
                    song_id=song, character="salamander", seed=int(rng.integers(2 ** 31))), timeout=60)
                count = int(rng.integers(len(chor.moves)))
                client.choreographies.SetMove(pb.SetMoveRequest(
                    choreography_id=chor.id, version=chor.version, count=count,
                    move=(chor.moves[count] + 1) % chor.vocabulary_size), timeout=30)
                client.choreographies.GetChoreography(pb.GetChoreographyRequest(choreography_id=chor.id), timeout=30)
                client.characters.DescribeCharacter(pb.DescribeCharacterRequest(name="salamander"), timeout=30)
                made = 5
                failed = 0
            except grpc.RpcError:
                made, failed = 1, 1
            with lock:
                counts["calls"] += made
                counts["failed"] += failed
        client.channel.close()

    threads = [threading.Thread(target=client_loop, args=(seed,), daemon=True) for seed in range(4)]
    for t in threads:
        t.start()
    start, samples = time.monotonic(), []
    while time.monotonic() < stop_at:
        samples.append((time.monotonic() - start, rss_mb(server.proc.pid)))
        time.sleep(5)
    for t in threads:
        t.join(180)
    samples.append((time.monotonic() - start, rss_mb(server.proc.pid)))
    return samples, counts["calls"], counts["failed"]


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "home").mkdir()
        server = LocalServer(tmp / "home", *SERVER_ARGS)
        try:
            client = Client(server.channel(), retries=0)
            song_ids = []
            for i in range(SOAK_SONGS):
                song = synthesize(SongSpec(bpm=100.0 + 8 * i, duration=60.0), seed=i)
                path = tmp / f"song{i}.wav"
                sf.write(path, song.y, song.sr)
                song_ids.append(client.songs.UploadSong(upload_requests(path), timeout=120).id)
            client.songs.AnalyzeSong(pb.AnalyzeSongRequest(song_id=song_ids[0]), timeout=600)
            job = client.jobs.StartJob(pb.StartJobRequest(kind=pb.JOB_KIND_VOCABULARY, character="salamander"),
                                       timeout=30)
            last = list(client.jobs.WatchJob(pb.GetJobRequest(job_id=job.id), timeout=1800))[-1]
            assert last.state == pb.JOB_STATE_SUCCEEDED, last.message
            endless = client.jobs.StartJob(pb.StartJobRequest(kind=pb.JOB_KIND_DISCOVERY, character="salamander",
                                                              method=pb.DISCOVERY_METHOD_RANDOM, count=256,
                                                              budget=10 ** 9), timeout=30)

            baseline = phase(server.address, song_ids[0])
            hold = Hold(server.address, endless.id)
            time.sleep(5)  # every stream and upload has been answered or admitted
            watches_open, watches_refused = hold.watch_counts()
            loaded = phase(server.address, song_ids[0])
            watches_open_after, _ = hold.watch_counts()
            uploads = dict(hold.uploads)
            hold.close()
            samples, soak_calls, soak_failed = soak(server, song_ids)
            client.jobs.CancelJob(pb.GetJobRequest(job_id=endless.id), timeout=60)
            client.channel.close()
        finally:
            server.stop()

    def row(name, p):
        return (f"| {name} | {len(p['health'])} | {percentile(p['health'], 50):.1f} | "
                f"{percentile(p['health'], 99):.1f} | {p['health_failed']} | {len(p['edit'])} | "
                f"{percentile(p['edit'], 50):.1f} | {percentile(p['edit'], 99):.1f} | {p['edit_failed']} |")

    warm = [m for t, m in samples if t >= SOAK_SECONDS / 10]
    first, end, peak = warm[0], samples[-1][1], max(m for _, m in samples)
    body = f"""
Default limits (64 request threads; at once at most 16 watch streams, 8 uploads, 16 heavy calls;
uploads ended after 30 s without data). Salamander with a 4-move vocabulary, 60 s generated songs.
A move discovery job runs all along on one of the two workers (so WatchJob streams stay open and
one core is busy throughout). {CLIENTS} client processes edit their own choreographies (set move,
no think time) for {LOAD_SECONDS:.0f} s in each phase; a prober calls Health.Check every 20 ms.

| phase | health calls | health p50 ms | health p99 ms | health failed | edits | edit p50 ms | edit p99 ms | edits failed |
|---|---|---|---|---|---|---|---|---|
{row("baseline", baseline)}
{row(f"{WATCHES} WatchJob + {STALLED} stalled uploads", loaded)}

Of the {WATCHES} WatchJob streams, {watches_open} were admitted and held open ({watches_open_after} still open
after the phase) and {watches_refused} refused at once with RESOURCE_EXHAUSTED (`--max-watch-streams`).
The {STALLED} stalled uploads (each re-opened a second after it ended) made {uploads['opened']} attempts:
{uploads['refused']} refused with RESOURCE_EXHAUSTED (`--max-uploads`), {uploads['ended idle']} admitted
and ended by the server's idle timeout (DEADLINE_EXCEEDED). Goal: health and edit p99 under 100 ms,
0 failed calls.

Soak: {SOAK_SECONDS:.0f} s of mixed calls (analyse, recommend with a random seed on one of {SOAK_SONGS}
songs, set move, get, describe) by 4 client threads: {soak_calls} calls, {soak_failed} failed. Server
resident memory {first:.0f} MB at {SOAK_SECONDS / 10:.0f} s, {end:.0f} MB at the end, peak {peak:.0f} MB:
{100 * (end - first) / first:+.1f}% (goal: within 10%).
"""
    print(body)
    write_section("service_load", "gRPC service: admission and memory under hostile load", body,
                  command=f"BENCH_LOAD_SECONDS={LOAD_SECONDS:g} BENCH_SOAK_SECONDS={SOAK_SECONDS:g} "
                          "python -m bench.bench_service_load")


if __name__ == "__main__":
    main()
