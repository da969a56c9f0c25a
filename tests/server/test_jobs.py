"""A server with a token and TLS, one worker and no queue: authentication, cancellation, a job
that survives its client going away, a full executor, and `kill -9` in the middle of a job."""

import shutil
import subprocess
import sys
import time

import grpc
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc

from client_plugin.batch import Client, upload_requests
from service.api import coactive_pb2 as pb

TOKEN = "s3cret-token"
AUTH = (("authorization", f"Bearer {TOKEN}"),)


@pytest.fixture(scope="module")
def tls(tmp_path_factory):
    if shutil.which("openssl") is None:
        return None
    folder = tmp_path_factory.mktemp("tls")
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj", "/CN=localhost",
                    "-addext", "subjectAltName=DNS:localhost,IP:127.0.0.1", "-keyout", str(folder / "key.pem"),
                    "-out", str(folder / "cert.pem")], check=True, capture_output=True)
    return folder


@pytest.fixture(scope="module")
def server(tmp_path_factory, tls, local_server):
    home = tmp_path_factory.mktemp("secure-home")
    args = ["--token", TOKEN, "--workers", "1", "--queue", "0", "--babble-episodes", "100000", "--moves", "2"]
    if tls:
        args += ["--cert", str(tls / "cert.pem"), "--key", str(tls / "key.pem")]
    s = local_server(home, *args, ca=tls / "cert.pem" if tls else None)
    yield s
    s.stop()


@pytest.fixture(scope="module")
def client(server):
    c = Client(server.channel(), metadata=AUTH, retries=0)
    yield c
    c.channel.close()


def start(client, character):
    return client.jobs.StartJob(pb.StartJobRequest(kind=pb.JOB_KIND_VOCABULARY, character=character),
                                metadata=AUTH, timeout=30)


def wait_running(client, job_id):
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        job = client.jobs.GetJob(pb.GetJobRequest(job_id=job_id), metadata=AUTH, timeout=30)
        if job.state == pb.JOB_STATE_RUNNING and job.done > 0:
            return job
        time.sleep(0.1)
    raise AssertionError("the job never ran")


def test_a_missing_or_wrong_token_is_unauthenticated_but_health_needs_none(server, client, code_of):
    stub = Client(server.channel(), retries=0)
    code, message = code_of(stub.characters.ListCharacters, pb.ListCharactersRequest(), timeout=30)
    assert code == grpc.StatusCode.UNAUTHENTICATED and "authorization: Bearer" in message
    code, message = code_of(stub.characters.ListCharacters, pb.ListCharactersRequest(), timeout=30,
                            metadata=(("authorization", "Bearer nope"),))
    assert code == grpc.StatusCode.UNAUTHENTICATED and "wrong" in message
    assert client.characters.ListCharacters(pb.ListCharactersRequest(), metadata=AUTH, timeout=30).characters
    status = health_pb2_grpc.HealthStub(stub.channel).Check(health_pb2.HealthCheckRequest(), timeout=30).status
    assert status == health_pb2.HealthCheckResponse.SERVING
    stub.channel.close()


def test_a_job_survives_its_watcher_going_away_fills_the_executor_and_is_cancelled(client, tmp_path, code_of, write_song):
    job = start(client, "salamander")
    watch = client.jobs.WatchJob(pb.GetJobRequest(job_id=job.id), metadata=AUTH, timeout=120)
    next(watch)
    watch.cancel()
    running = wait_running(client, job.id)
    assert running.stage == "babble" and running.total == 100000
    assert start(client, "salamander").id == job.id  # the same character's running job, not a second one

    song = client.songs.UploadSong(upload_requests(write_song(tmp_path / "s.wav")), metadata=AUTH, timeout=60)
    code, message = code_of(client.songs.AnalyzeSong, pb.AnalyzeSongRequest(song_id=song.id), metadata=AUTH,
                            timeout=60)
    assert code == grpc.StatusCode.RESOURCE_EXHAUSTED and "busy" in message

    cancelled = client.jobs.CancelJob(pb.GetJobRequest(job_id=job.id), metadata=AUTH, timeout=60)
    assert cancelled.state == pb.JOB_STATE_CANCELLED


def test_kill_9_in_the_middle_of_a_job_marks_it_interrupted(server, client):
    job = start(client, "snake")
    wait_running(client, job.id)
    server.kill()
    server.start()
    with server.channel() as channel:
        c = Client(channel, metadata=AUTH, retries=0)
        got = c.jobs.GetJob(pb.GetJobRequest(job_id=job.id), metadata=AUTH, timeout=30)
        assert got.state == pb.JOB_STATE_INTERRUPTED and "Jobs.ResumeJob" in got.message
        again = start(c, "snake")
        assert again.id != job.id
        assert c.jobs.CancelJob(pb.GetJobRequest(job_id=again.id), metadata=AUTH, timeout=60).state == pb.JOB_STATE_CANCELLED


def test_serve_refuses_a_public_bind_without_a_token():
    out = subprocess.run([sys.executable, "-m", "service.cli", "serve", "--host", "0.0.0.0", "--port", "0"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 3 and "needs a token" in out.stderr
    out = subprocess.run([sys.executable, "-m", "service.cli", "serve", "--cert", "c.pem", "--port", "0"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 3 and "--key" in out.stderr
