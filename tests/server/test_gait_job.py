"""The gait job against a real server process (issue 29): JOB_KIND_GAIT trains a gait in the
coactivation space with a tiny PPO budget, plays it and keeps its clip, which Jobs.GetGaitClip streams
and USD's validators accept; the same request again reuses the cached gait; bad requests are
INVALID_ARGUMENT naming the field, and a clip asked of the wrong job is FAILED_PRECONDITION."""

import json

import grpc
import pytest

from client_plugin.batch import Client
from exporters.validate import validate
from service.api import coactive_pb2 as pb

GAIT = {"kind": pb.JOB_KIND_GAIT, "character": "snake", "speed": 0.5, "top_k": 2, "steps": 128, "seconds": 1.0}


@pytest.fixture(scope="module")
def home(tmp_path_factory):
    return tmp_path_factory.mktemp("gait-home")


@pytest.fixture(scope="module")
def server(home, small_server_args, local_server):
    s = local_server(home, *small_server_args, "--workers", "1")
    yield s
    s.stop()


@pytest.fixture()
def client(server):
    c = Client(server.channel(), retries=0)
    yield c
    c.channel.close()


def finished(client, job_id):
    return list(client.jobs.WatchJob(pb.GetJobRequest(job_id=job_id), timeout=300))[-1]


def clip_of(client, job_id):
    parts = list(client.jobs.GetGaitClip(pb.GetJobRequest(job_id=job_id), timeout=60))
    return b"".join(p.usda_chunk for p in parts[:-1]), json.loads(parts[-1].report_json)


@pytest.mark.slow
def test_a_gait_job_trains_plays_and_streams_a_valid_clip_then_reuses_its_gait(client, tmp_path):
    job = client.jobs.StartJob(pb.StartJobRequest(**GAIT), timeout=30)
    end = finished(client, job.id)
    assert end.state == pb.JOB_STATE_SUCCEEDED, end.message
    assert end.request.speed == 0.5 and end.request.top_k == 2 and end.request.steps == 128
    assert end.request.preferred_axis == "character"  # the default, filled in
    data, report = clip_of(client, job.id)
    assert report["policy"]["origin"] == "trained" and report["coactivations"] == [1, 2]
    assert report["character"] == "snake" and report["measures"]["mean_abs_speed_error"] >= 0
    clip = tmp_path / "gait.usda"
    clip.write_bytes(data)
    assert validate(clip) == []
    assert data.startswith(b"#usda")

    again = finished(client, client.jobs.StartJob(pb.StartJobRequest(**GAIT), timeout=30).id)
    assert again.state == pb.JOB_STATE_SUCCEEDED and again.id != job.id
    assert json.loads(again.result.json)["policy"]["origin"] == "cached"
    # the same policy played from rest: the same animation (the layer's metadata says where the policy came from)
    assert clip_of(client, again.id)[0].split(b"\n)\n", 1)[1] == data.split(b"\n)\n", 1)[1]


@pytest.mark.slow
def test_kill_9_during_a_gait_training_then_resume_takes_it_up_from_the_last_checkpoint(server, home,
                                                                                      kill_at_checkpoint):
    client = Client(server.channel(), retries=0)
    # a speed of its own, so that no gait another test cached matches; 3 rollouts of 1024, a checkpoint after each
    before = set(home.glob("gaits/snake-*/training/latest.json"))  # other tests' trainings
    job = client.jobs.StartJob(pb.StartJobRequest(**{**GAIT, "speed": 0.4, "steps": 3000}), timeout=30)
    client.channel.close()
    client, _, saved = kill_at_checkpoint(
        server, job.id, lambda: next(iter(set(home.glob("gaits/snake-*/training/latest.json")) - before), None))
    resumed = client.jobs.ResumeJob(pb.GetJobRequest(job_id=job.id), timeout=30)
    assert resumed.id == job.id and "taken up from its last checkpoint" in resumed.message
    end = finished(client, job.id)
    assert end.state == pb.JOB_STATE_SUCCEEDED, end.message
    assert end.result.resumed_from == saved >= 1024 and end.result.steps == 3072
    assert f"resumed from the checkpoint of step {saved}" in end.message
    client.channel.close()


@pytest.mark.slow
def test_a_gait_job_with_an_automatic_selection_names_the_coactivations_it_kept(client):
    request = {**GAIT, "top_k": 0, "auto_k": 3, "sparsity": 50.0}
    end = finished(client, client.jobs.StartJob(pb.StartJobRequest(**request), timeout=30).id)
    assert end.state == pb.JOB_STATE_SUCCEEDED, end.message
    assert end.request.auto_k == 3 and end.request.sparsity == 50.0
    report = json.loads(end.result.json)
    assert report["selection"]["kind"] == "auto" and report["selection"]["sparsity"] == 50.0
    assert report["coactivations"] and set(report["coactivations"]) <= {1, 2, 3}


@pytest.mark.slow
def test_a_gait_job_runs_with_feet_that_take_turns(client):
    # the snake's two ends stand in for a pair of feet: the plumbing is the kangaroo's run's, at a snake's cost
    request = {**GAIT, "alternate": ["seg1", "seg9"]}
    end = finished(client, client.jobs.StartJob(pb.StartJobRequest(**request), timeout=30).id)
    assert end.state == pb.JOB_STATE_SUCCEEDED, end.message
    assert list(end.request.alternate) == ["seg1", "seg9"] and end.request.alternation_weight == 0.4
    report = json.loads(end.result.json)
    assert report["gait"]["alternate"] == ["seg1", "seg9"] and report["gait"]["alternation_weight"] == 0.4
    assert sum(report["measures"]["sides"].values()) == pytest.approx(1.0)


@pytest.mark.slow
def test_a_gait_job_plays_its_pattern_on_its_own_clock_blow_up_rule_and_speed_reward(client):
    request = {**GAIT, "clock_hz": 2.0, "pattern": [pb.PatternTerm(coactivation=2, amplitude=-0.3, phase=0.75)],
               "max_joint_velocity": 200.0, "velocity_tolerance": 0.5}
    end = finished(client, client.jobs.StartJob(pb.StartJobRequest(**request), timeout=30).id)
    assert end.state == pb.JOB_STATE_SUCCEEDED, end.message
    assert end.request.clock_hz == 2.0
    assert [(t.coactivation, t.amplitude, t.phase) for t in end.request.pattern] == [(2, -0.3, 0.75)]
    gait = json.loads(end.result.json)["gait"]
    assert gait["clock_hz"] == 2.0 and gait["pattern"] == [0.0, -0.3] and gait["pattern_phase"] == [0.0, 0.75]
    assert end.request.max_joint_velocity == 200.0 and gait["max_joint_velocity"] == 200.0
    assert end.request.velocity_tolerance == 0.5 and gait["velocity_tolerance"] == 0.5


@pytest.mark.slow
def test_a_gait_job_hands_its_start_to_the_walk_which_refuses_another_control_space(client):
    """The committed snake gait was trained on the default babble's coactivations; this server's small babble
    gives others, so the job fails naming why instead of training from an actor of another control space."""
    request = {**GAIT, "top_k": 4, "speed": 1.5, "start_from": "snake-1mps-top4.pt"}
    end = finished(client, client.jobs.StartJob(pb.StartJobRequest(**request), timeout=30).id)
    assert end.request.start_from == "snake-1mps-top4.pt"
    assert end.state == pb.JOB_STATE_FAILED and "cannot start from" in end.message
    assert "control space is another one" in end.message, end.message


@pytest.mark.parametrize("change, message", [
    ({"speed": 0.0}, "speed must be"),
    ({"speed": 50.0}, "at most 10 m/s"),
    ({"seconds": -1.0}, "seconds must be"),
    ({"joint_space": True}, "give one control space, not top_k and joint_space"),
    ({"top_k": 0, "coactivations": [2, 2]}, "distinct 1-based indices"),
    ({"top_k": 999}, "this character has"),
    ({"preferred_axis": "diagonal"}, "preferred_axis must be one of character, vertical, lateral, none"),
    ({"auto_k": 3}, "give one control space, not top_k and auto_k"),
    ({"top_k": 0, "auto_k": 99}, "this character has"),
    ({"top_k": 0, "auto_k": 3, "sparsity": -0.5}, "sparsity must be 0 or more"),
    ({"sparsity": 0.1}, "set auto_k too"),
    ({"alternate": ["head"]}, "alternate must name two different links"),
    ({"alternate": ["head", "head"]}, "alternate must name two different links"),
    ({"alternation_weight": 0.5}, "name the two links too"),
    ({"alternate": ["seg1", "hoof"]}, "alternate: snake has no link 'hoof'; its links are"),
    ({"alternate": ["seg1", "seg9"], "alternation_weight": -1.0}, "alternation_weight must be 0 or more"),
    ({"clock_hz": -1.0}, "clock_hz must be above 0 and at most 10 Hz"),
    ({"clock_hz": 20.0}, "clock_hz must be above 0 and at most 10 Hz"),
    ({"pattern": [pb.PatternTerm(coactivation=2, amplitude=1.5)]}, "an amplitude from -1 to 1"),
    ({"pattern": [pb.PatternTerm(coactivation=0, amplitude=0.3)]}, "each pattern term is a 1-based coactivation"),
    ({"pattern": [pb.PatternTerm(coactivation=2, amplitude=0.3, phase=1.0)]}, "a phase from 0 up to 1"),
    ({"pattern": [pb.PatternTerm(coactivation=2, amplitude=0.3)] * 2}, "names each coactivation once"),
    ({"pattern": [pb.PatternTerm(coactivation=3, amplitude=0.3)]}, "pattern names [3], outside the control space"),
    ({"top_k": 0, "auto_k": 3, "pattern": [pb.PatternTerm(coactivation=1, amplitude=0.3)]}, "give coactivations instead"),
    ({"start_from": "snake-9mps.pt"}, "start_from must name a committed gait, a file in policies/gaits"),
    ({"start_from": "../gaits/snake-1mps-top4.pt"}, "start_from must name a committed gait"),
    ({"start_from": "cheetah-1mps-top8.pt"}, "start_from cheetah-1mps-top8.pt is another character's gait"),
    ({"velocity_tolerance": -0.5}, "velocity_tolerance must be above 0 and at most 10"),
    ({"velocity_tolerance": 20.0}, "velocity_tolerance must be above 0 and at most 10"),
    ({"max_joint_velocity": -5.0}, "max_joint_velocity must be a positive number of rad/s (0 for the character's own"),
    ({"max_joint_velocity": float("inf")}, "max_joint_velocity must be a positive number"),
])
def test_bad_gait_requests_name_the_field(client, code_of, change, message):
    code, details = code_of(client.jobs.StartJob, pb.StartJobRequest(**{**GAIT, **change}), timeout=30)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and message in details, details


def test_a_clip_is_only_for_a_succeeded_gait_job(client, code_of):
    other = client.jobs.StartJob(pb.StartJobRequest(kind=pb.JOB_KIND_DISCOVERY, character="snake", count=1, budget=1,
                                                    method=pb.DISCOVERY_METHOD_RANDOM), timeout=30)
    code, details = code_of(client.jobs.GetGaitClip, pb.GetJobRequest(job_id=other.id), timeout=30)
    assert code == grpc.StatusCode.FAILED_PRECONDITION and "only a JOB_KIND_GAIT job has a clip" in details
    code, _ = code_of(client.jobs.GetGaitClip, pb.GetJobRequest(job_id="no-such-job"), timeout=30)
    assert code == grpc.StatusCode.NOT_FOUND
