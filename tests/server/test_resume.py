"""Resuming a vocabulary job from its checkpoints: after a `kill -9` of the server in the middle of
the babble, Jobs.ResumeJob finishes the job without babbling the checkpointed episodes again."""

import time

import grpc
import numpy as np
import pytest

from client_plugin.batch import Client
from service.api import coactive_pb2 as pb
from service.body import character
from service.dance import preparation
from service.motion.babble import BabbleConfig, babble, run_episodes
from service.server import worker

EPISODES = 64


@pytest.fixture(scope="module")
def home(tmp_path_factory):
    return tmp_path_factory.mktemp("resume-home")


@pytest.fixture(scope="module")
def server(home, local_server):
    s = local_server(home, "--babble-episodes", str(EPISODES), "--moves", "2", "--workers", "1")
    yield s
    s.stop()


def test_a_resumed_corpus_is_the_uninterrupted_one(tmp_path):
    ch = character.load("snake")
    config = BabbleConfig(episodes=6, seed=3)
    preparation._save_episodes(tmp_path / "babble-000000.npz", run_episodes(ch, config, range(0, 4)))
    seen = []
    corpus, resumed = preparation.checkpointed_babble(ch, config, tmp_path, lambda *p: seen.append(p), chunk=4)
    assert resumed == {"babble_episodes": 4, "babble_run": 2}
    assert seen == [("babble", 4, 6), ("babble", 6, 6)]  # progress starts past the checkpoint
    whole = babble(ch, config)
    assert np.array_equal(corpus.poses, whole.poses) and np.array_equal(corpus.episode, whole.episode)
    assert (corpus.kept, corpus.discarded, corpus.steps) == (whole.kept, whole.discarded, whole.steps)
    assert [p.name for p in tmp_path.iterdir()] == ["babble.npz"]
    again, resumed = preparation.checkpointed_babble(ch, config, tmp_path, chunk=4)
    assert resumed == {"babble_episodes": 6, "babble_run": 0} and np.array_equal(again.poses, whole.poses)


@pytest.mark.slow
def test_kill_9_mid_job_then_resume_skips_the_checkpointed_babble(server, home, code_of):
    client = Client(server.channel(), retries=0)
    job = client.jobs.StartJob(pb.StartJobRequest(kind=pb.JOB_KIND_VOCABULARY, character="salamander"), timeout=30)
    deadline = time.monotonic() + 120
    while True:
        got = client.jobs.GetJob(pb.GetJobRequest(job_id=job.id), timeout=30)
        if got.stage == "babble" and got.done >= preparation.CHECKPOINT_EPISODES:
            break
        assert time.monotonic() < deadline and got.state != pb.JOB_STATE_SUCCEEDED, "no checkpoint before the end"
        time.sleep(0.02)
    server.kill()
    client.channel.close()
    checkpoints = home / "service" / "artifacts" / "jobs" / job.id
    assert (checkpoints / "babble-000000.npz").exists()

    server.start()
    client = Client(server.channel(), retries=0)
    interrupted = client.jobs.GetJob(pb.GetJobRequest(job_id=job.id), timeout=30)
    assert interrupted.state == pb.JOB_STATE_INTERRUPTED
    saved = worker.checkpoint_summary(str(checkpoints))
    resumed = client.jobs.ResumeJob(pb.GetJobRequest(job_id=job.id), timeout=30)
    assert resumed.id == job.id and f"checkpoint: {saved}" in resumed.message
    seen = list(client.jobs.WatchJob(pb.GetJobRequest(job_id=job.id), timeout=300))
    assert seen[-1].state == pb.JOB_STATE_SUCCEEDED, seen[-1].message
    skipped = int(seen[-1].message.split("resumed: ")[1].split()[0])
    assert skipped >= preparation.CHECKPOINT_EPISODES and skipped % preparation.CHECKPOINT_EPISODES == 0
    assert f"{skipped} babble episodes from the checkpoint, {EPISODES - skipped} run" in seen[-1].message
    assert all(s.done >= skipped for s in seen if s.stage == "babble" and s.state == pb.JOB_STATE_RUNNING)
    assert not checkpoints.exists()
    assert client.characters.DescribeCharacter(pb.DescribeCharacterRequest(name="salamander"),
                                               timeout=30).vocabulary_ready

    code, message = code_of(client.jobs.ResumeJob, pb.GetJobRequest(job_id=job.id), timeout=30)
    assert code == grpc.StatusCode.FAILED_PRECONDITION and "succeeded" in message
    code, _ = code_of(client.jobs.ResumeJob, pb.GetJobRequest(job_id="nope"), timeout=30)
    assert code == grpc.StatusCode.NOT_FOUND
    client.channel.close()
