"""The learning jobs against a real server process: move discovery by the GAN, dance-policy training
that Perform then dances with, cancelling a training job, and `kill -9` during training then
Jobs.ResumeJob from the last checkpoint. Budgets are tiny: a few moves, a few hundred PPO steps."""

import json
import time

import grpc
import numpy as np
import pytest

from client_plugin.batch import Client, upload_requests
from service.api import coactive_pb2 as pb
from service.body import character
from service.dance.controller import load_policy
from service.dance.vocabulary import load_saved as load_vocabulary
from service.learning.search import validate
from service.motion.moves import ValidityConfig

TINY_TRAINING = dict(checkpoint_every=256, validation_episodes=1, validation_beats=8)


@pytest.fixture(scope="module")
def home(tmp_path_factory):
    return tmp_path_factory.mktemp("learning-home")


@pytest.fixture(scope="module")
def server(home, small_server_args, local_server):
    s = local_server(home, *small_server_args, "--workers", "2")
    yield s
    s.stop()


@pytest.fixture(scope="module")
def vocabulary(server):
    """The snake's vocabulary, which dance-policy training needs, built by a vocabulary job."""
    with server.channel() as channel:
        client = Client(channel, retries=0)
        job = client.jobs.StartJob(pb.StartJobRequest(kind=pb.JOB_KIND_VOCABULARY, character="snake"), timeout=30)
        end = watch(client, job.id)[-1]
    assert end.state == pb.JOB_STATE_SUCCEEDED and end.result.moves == 2, end.message
    return end


@pytest.fixture()
def client(server):
    c = Client(server.channel(), retries=0)
    yield c
    c.channel.close()


def watch(client, job_id, timeout=240):
    return list(client.jobs.WatchJob(pb.GetJobRequest(job_id=job_id), timeout=timeout))


def test_bad_learning_jobs_are_refused_with_what_to_fix(client, code_of):
    code, message = code_of(client.jobs.StartJob, pb.StartJobRequest(kind=pb.JOB_KIND_DISCOVERY, character="snake",
                                                                     count=1000), timeout=30)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "count must be 1 to 256" in message
    code, message = code_of(client.jobs.StartJob, pb.StartJobRequest(kind=pb.JOB_KIND_DANCE_POLICY, character="snake",
                                                                     validation_beats=12), timeout=30)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "8, 16 or 32" in message
    for bad, says in ((dict(validation_moves=-1), "validation_moves must be 0 or more"),
                      (dict(balance_guard=0.05), "balance_guard must be 0 (off) or from 0.1 to 1"),
                      (dict(balance_reflex=-0.5), "balance_reflex must be from 0 (off) to 2"),
                      (dict(residual=1.5), "residual must be from 0 (off) to 1 radians")):
        code, message = code_of(client.jobs.StartJob, pb.StartJobRequest(kind=pb.JOB_KIND_DANCE_POLICY,
                                                                         character="snake", **bad), timeout=30)
        assert code == grpc.StatusCode.INVALID_ARGUMENT and says in message
    code, message = code_of(client.jobs.StartJob, pb.StartJobRequest(kind=pb.JOB_KIND_DANCE_POLICY,
                                                                     character="caterpillar"), timeout=30)
    assert code == grpc.StatusCode.FAILED_PRECONDITION and "JOB_KIND_VOCABULARY" in message


def test_a_gan_discovery_job_streams_progress_and_stores_a_usable_vocabulary(client):
    job = client.jobs.StartJob(pb.StartJobRequest(kind=pb.JOB_KIND_DISCOVERY, character="snake",
                                                  method=pb.DISCOVERY_METHOD_GAN, count=3, budget=24), timeout=30)
    assert job.request.method == pb.DISCOVERY_METHOD_GAN and job.request.count == 3 and job.request.budget == 24
    seen = watch(client, job.id)
    end = seen[-1]
    assert end.state == pb.JOB_STATE_SUCCEEDED, end.message
    progress = [s.done for s in seen if s.state == pb.JOB_STATE_RUNNING and s.stage == "moves"]
    assert progress and progress == sorted(progress) and all(s.total == 3 for s in seen if s.stage == "moves")
    result = end.result
    assert 1 <= result.moves <= 3 and result.moves <= result.validations <= 24
    assert f"{result.moves} moves by gan in {result.validations} physics validations" in end.message
    snake = character.load("snake")
    vocab = load_vocabulary(snake, result.artifact)
    assert len(vocab) == result.moves and len(vocab.features) == result.moves
    assert validate((snake, vocab.moves[0], ValidityConfig())).valid  # the oracle agrees again
    assert json.loads(result.json)["method"] == "gan"
    listed = {j.id: j for j in client.jobs.ListJobs(pb.ListJobsRequest(), timeout=30).jobs}
    assert listed[job.id].kind == pb.JOB_KIND_DISCOVERY and listed[job.id].result.validations == result.validations


@pytest.mark.slow
def test_a_trained_policy_is_what_perform_dances_with(client, vocabulary, tmp_path, code_of, write_song):
    job = client.jobs.StartJob(pb.StartJobRequest(kind=pb.JOB_KIND_DANCE_POLICY, character="snake", steps=200,
                                                  validation_moves=1, balance_reflex=0.5, residual=0.3,
                                                  **TINY_TRAINING), timeout=30)
    assert job.request.validation_moves == 1 and job.request.balance_reflex == 0.5 and job.request.residual == 0.3
    seen = watch(client, job.id)
    end = seen[-1]
    assert end.state == pb.JOB_STATE_SUCCEEDED, end.message
    done = [s.done for s in seen if s.state == pb.JOB_STATE_RUNNING and s.stage == "training"]
    assert done and done == sorted(done) and all(s.total == 200 for s in seen if s.stage == "training")
    assert end.result.steps == 256  # one whole rollout
    assert end.result.exported_steps in (0, 256) and end.result.resumed_from == 0
    policy = load_policy(end.result.artifact)
    assert policy.meta["job"] == job.id and policy.meta["steps"] == 256
    # one of the snake's two moves judged alone, never practised; the reflex kept as the policy's control
    assert len(policy.meta["judged_moves"]) == 1 and set(policy.meta["judged_moves"]).isdisjoint(
        policy.meta["train_moves"])
    assert policy.control.balance_reflex == 0.5 and policy.control.balance_guard == 0.0
    snake = character.load("snake")
    assert policy.control.residual == 0.3 and len(policy.layers[-1][1]) == len(snake.joints) + snake.dof_count

    song = client.songs.UploadSong(upload_requests(write_song(tmp_path / "s.wav")), timeout=60)
    client.songs.AnalyzeSong(pb.AnalyzeSongRequest(song_id=song.id), timeout=120)
    chor = client.choreographies.Recommend(pb.RecommendRequest(song_id=song.id, character="snake"), timeout=60)

    def perform(controller):
        parts = list(client.performances.Perform(pb.PerformRequest(choreography_id=chor.id, controller=controller),
                                                 timeout=240))
        assert b"".join(p.usda_chunk for p in parts[:-1]).startswith(b"#usda")
        return json.loads(parts[-1].report_json)

    danced = perform("")
    assert danced["controller"].startswith("policy ") and danced["policy"]["job"] == job.id
    clock = perform("clock")
    assert clock["controller"] == "open-loop beat clock" and clock["policy"] is None
    code, message = code_of(client.performances.Perform, pb.PerformRequest(choreography_id=chor.id, controller="pd"), timeout=30)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "auto, policy, clock" in message


def test_a_training_job_is_cancelled(client, vocabulary, code_of):
    job = client.jobs.StartJob(pb.StartJobRequest(kind=pb.JOB_KIND_DANCE_POLICY, character="snake", steps=100_000,
                                                  seed=2, **TINY_TRAINING), timeout=30)
    deadline = time.monotonic() + 120
    while (got := client.jobs.GetJob(pb.GetJobRequest(job_id=job.id), timeout=30)).done == 0:
        assert time.monotonic() < deadline and got.state in (pb.JOB_STATE_QUEUED, pb.JOB_STATE_RUNNING), got.message
        time.sleep(0.1)
    same = client.jobs.StartJob(pb.StartJobRequest(kind=pb.JOB_KIND_DANCE_POLICY, character="snake", steps=100_000,
                                                   seed=2, **TINY_TRAINING), timeout=30)
    assert same.id == job.id  # the running job, not a second one
    code, message = code_of(client.jobs.StartJob, pb.StartJobRequest(kind=pb.JOB_KIND_DANCE_POLICY, character="snake",
                                                                     steps=5, **TINY_TRAINING), timeout=30)
    assert code == grpc.StatusCode.FAILED_PRECONDITION and job.id in message and "other parameters" in message
    cancelled = client.jobs.CancelJob(pb.GetJobRequest(job_id=job.id), timeout=60)
    assert cancelled.state == pb.JOB_STATE_CANCELLED and "ResumeJob" in cancelled.message
    time.sleep(0.5)
    assert client.jobs.GetJob(pb.GetJobRequest(job_id=job.id), timeout=30).state == pb.JOB_STATE_CANCELLED


@pytest.mark.slow
def test_kill_9_during_training_then_resume_goes_on_from_the_last_checkpoint(server, home, vocabulary,
                                                                            kill_at_checkpoint):
    client = Client(server.channel(), retries=0)
    job = client.jobs.StartJob(pb.StartJobRequest(kind=pb.JOB_KIND_DANCE_POLICY, character="snake", steps=300,
                                                  seed=1, **TINY_TRAINING), timeout=30)
    client.channel.close()
    latest = home / "service" / "artifacts" / "jobs" / job.id / "train" / "latest.json"
    client, latest, saved = kill_at_checkpoint(server, job.id, lambda: latest)
    resumed = client.jobs.ResumeJob(pb.GetJobRequest(job_id=job.id), timeout=30)
    assert resumed.id == job.id and f"checkpoint: training step {saved}" in resumed.message
    seen = watch(client, job.id)
    end = seen[-1]
    assert end.state == pb.JOB_STATE_SUCCEEDED, end.message
    assert end.result.resumed_from == saved >= 256 and end.result.steps == 512
    done = [s.done for s in seen if s.state == pb.JOB_STATE_RUNNING and s.stage == "training"]
    assert done and min(done) > saved  # no step before the checkpoint was trained again
    assert f"resumed from the checkpoint of step {saved}" in end.message
    assert np.isfinite(end.result.validation_bas)
    client.channel.close()
