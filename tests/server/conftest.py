"""Fixtures of the service tests: a real server process (service.server.local_server), small songs,
and `code_of`, the one way these tests read the gRPC status of a failed call."""

import json
import time

import grpc
import pytest

from client_plugin.batch import Client
from service.api import coactive_pb2 as pb

# Small budgets for a server whose jobs must finish within a test.
SMALL = ("--babble-episodes", "6", "--moves", "2")


@pytest.fixture(scope="session")
def local_server():
    """The LocalServer class: local_server(home, *args) starts `coactive serve` in a subprocess."""
    from service.server.local_server import LocalServer

    return LocalServer


@pytest.fixture(scope="session")
def small_server_args():
    """Server options with tiny job budgets (6 babble episodes, 2 moves)."""
    return list(SMALL)


@pytest.fixture(scope="session")
def write_song():
    """write_song(path, bpm=120.0, seed=0) -> path: a generated 12-second song written as a WAV."""
    import soundfile as sf

    from service.music.songgen import SongSpec, synthesize

    def write(path, bpm: float = 120.0, seed: int = 0):
        s = synthesize(SongSpec(bpm=bpm, duration=12), seed=seed)
        sf.write(path, s.y, s.sr)
        return path

    return write


def _code_of(call, *args, **kwargs) -> tuple[grpc.StatusCode, str]:
    with pytest.raises(grpc.RpcError) as e:
        result = call(*args, **kwargs)
        if hasattr(result, "__next__"):  # a server stream fails on its first read
            list(result)
    return e.value.code(), e.value.details()


@pytest.fixture(scope="session")
def code_of():
    """code_of(call, *args, **kwargs) -> (grpc.StatusCode, details): calls `call`, which must fail with
    an RpcError (a stream is read to its end), and returns the error's status code and details."""
    return _code_of


def _kill_at_checkpoint(server, job_id: str, latest, seconds: float = 180):
    client = Client(server.channel(), retries=0)
    deadline = time.monotonic() + seconds
    while not ((path := latest()) and path.exists() and json.loads(path.read_text())["steps"] > 0):
        got = client.jobs.GetJob(pb.GetJobRequest(job_id=job_id), timeout=30)
        assert time.monotonic() < deadline and got.state != pb.JOB_STATE_SUCCEEDED, "no checkpoint before the end"
        time.sleep(0.05)
    server.kill()
    client.channel.close()
    server.start()
    client = Client(server.channel(), retries=0)
    assert client.jobs.GetJob(pb.GetJobRequest(job_id=job_id), timeout=30).state == pb.JOB_STATE_INTERRUPTED
    return client, path, json.loads(path.read_text())["steps"]


@pytest.fixture(scope="session")
def kill_at_checkpoint():
    """kill_at_checkpoint(server, job_id, latest) -> (client, path, steps): once `latest()` gives a training's
    latest.json with steps past 0, kill -9 the server and start it again; the job is then interrupted, and
    the client is a new one on the restarted server."""
    return _kill_at_checkpoint
