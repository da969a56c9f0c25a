"""Long calls cannot starve the short ones, against a real `coactive serve` on loopback.

The server has one worker, kept busy all module long by a vocabulary job that does not end
(100,000 babble episodes) on an uploaded character, and small limits: 2 watch streams,
2 uploads, 2 heavy calls, uploads ended after 1 s idle or 3 s in all. Tests run in order.
"""

import json
import threading

import grpc
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc

from client_plugin.batch import Client, upload_requests
from service.api import coactive_pb2 as pb

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

ARGS = ("--workers", "1", "--queue", "1", "--babble-episodes", "100000", "--moves", "2",
        "--rpc-threads", "12", "--max-watch-streams", "2", "--max-uploads", "2", "--max-heavy-calls", "2",
        "--max-reflection-streams", "1", "--upload-idle-s", "1", "--upload-total-s", "3")


@pytest.fixture(scope="module")
def home(tmp_path_factory):
    return tmp_path_factory.mktemp("admission-home")


@pytest.fixture(scope="module")
def server(home, local_server):
    s = local_server(home, *ARGS)
    yield s
    s.kill()  # the job would hold a graceful stop until it ends; its worker ends with the server


@pytest.fixture(scope="module")
def client(server):
    c = Client(server.channel(), retries=0)
    yield c
    c.channel.close()


@pytest.fixture(scope="module")
def lizard(client, repo_root):
    data = json.loads((repo_root / "characters" / "salamander.json").read_text())
    request = pb.UploadCharacterRequest(filename="lizard.json", data=json.dumps({**data, "name": "lizard"}).encode())
    return client.characters.UploadCharacter(request, timeout=60)


@pytest.fixture(scope="module")
def job(client, lizard):
    """A vocabulary job that holds the one worker for the whole module."""
    return client.jobs.StartJob(pb.StartJobRequest(kind=pb.JOB_KIND_VOCABULARY, character="lizard"), timeout=30)


def short_calls_answer(server, client):
    """Health, describe and list answer while the long calls are open."""
    with server.channel() as channel:
        status = health_pb2_grpc.HealthStub(channel).Check(health_pb2.HealthCheckRequest(), timeout=10).status
    assert status == health_pb2.HealthCheckResponse.SERVING
    assert client.characters.DescribeCharacter(pb.DescribeCharacterRequest(name="salamander"), timeout=10).dofs
    assert client.jobs.ListJobs(pb.ListJobsRequest(), timeout=10).jobs


def test_watch_streams_beyond_their_limit_are_refused_and_short_calls_still_answer(server, client, job, code_of):
    streams = [client.jobs.WatchJob(pb.GetJobRequest(job_id=job.id), timeout=120) for _ in range(2)]
    for stream in streams:
        assert next(stream).id == job.id  # admitted: it holds one of the two watch slots
    code, message = code_of(client.jobs.WatchJob, pb.GetJobRequest(job_id=job.id), timeout=30)
    assert code == grpc.StatusCode.RESOURCE_EXHAUSTED and "--max-watch-streams" in message
    short_calls_answer(server, client)
    for stream in streams:
        stream.cancel()
    for _ in range(100):  # the slots come back once the cancelled streams' handlers have seen it
        again = client.jobs.WatchJob(pb.GetJobRequest(job_id=job.id), timeout=30)
        try:
            assert next(again).id == job.id
            break
        except grpc.RpcError as e:
            assert e.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
            threading.Event().wait(0.1)
    again.cancel()
    assert again.code() == grpc.StatusCode.CANCELLED


def test_stalled_uploads_are_limited_and_ended_by_the_idle_timeout(server, client, code_of, write_song, tmp_path):
    release = threading.Event()

    def stalled():  # a header, then nothing
        yield pb.UploadSongRequest(header=pb.UploadHeader(filename="stalled.wav", size=100_000))
        release.wait(60)

    ended = []

    def upload():
        ended.append(code_of(client.songs.UploadSong, stalled(), timeout=60))

    threads = [threading.Thread(target=upload) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    release.set()
    codes = sorted((code.name, message) for code, message in ended)
    assert [code for code, _ in codes] == ["DEADLINE_EXCEEDED", "DEADLINE_EXCEEDED", "RESOURCE_EXHAUSTED"]
    assert all("no data of the upload arrived" in message for _, message in codes[:2])  # the server ended them
    assert "--max-uploads" in codes[2][1]
    short_calls_answer(server, client)
    song = write_song(tmp_path / "fine.wav")
    assert client.songs.UploadSong(upload_requests(song), timeout=60).id  # the slots came back


def test_an_upload_slower_than_the_total_limit_is_ended(client, code_of):
    release = threading.Event()

    def dribble():  # a byte at a time, never idle for 1 s, never done
        yield pb.UploadSongRequest(header=pb.UploadHeader(filename="slow.wav", size=1_000_000))
        while not release.wait(0.3):
            yield pb.UploadSongRequest(chunk=b"\0")

    code, message = code_of(client.songs.UploadSong, dribble(), timeout=60)
    release.set()
    assert code == grpc.StatusCode.DEADLINE_EXCEEDED and "took longer than this server's limit of 3 s" in message


def test_identical_analyses_wait_on_one_task_and_heavy_calls_are_limited(client, job, write_song, tmp_path):
    song = client.songs.UploadSong(upload_requests(write_song(tmp_path / "new.wav", seed=3)), timeout=60)
    # The job holds the one worker and the queue has one place. Of three identical analyses at
    # once, two are admitted (--max-heavy-calls 2) and wait on one queued task until their
    # deadline; before de-duplication the second found the queue full (RESOURCE_EXHAUSTED).
    calls = [client.songs.AnalyzeSong.future(pb.AnalyzeSongRequest(song_id=song.id), timeout=8) for _ in range(3)]
    ended = sorted((c.exception().code().name, c.exception().details()) for c in calls)
    assert [code for code, _ in ended] == ["DEADLINE_EXCEEDED", "DEADLINE_EXCEEDED", "RESOURCE_EXHAUSTED"], ended
    assert "--max-heavy-calls" in ended[2][1]


def test_a_character_is_not_deleted_while_its_job_runs(client, lizard, job, code_of):
    code, message = code_of(client.characters.DeleteCharacter, pb.DeleteCharacterRequest(name="lizard"), timeout=30)
    assert code == grpc.StatusCode.FAILED_PRECONDITION and job.id in message
    assert client.characters.DescribeCharacter(pb.DescribeCharacterRequest(name=lizard.id), timeout=30).name == "lizard"
