"""The gRPC service against a real `coactive serve` process on loopback.

One server (small babble and vocabulary) serves the module in order: characters, songs,
the vocabulary job, choreography edits, performance, the batch client, many clients at
once, and last a `kill -9` in the middle of a burst of edits.
"""

import json
import re
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

import grpc
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc

from client_plugin.batch import Client, upload_requests
from exporters.validate import validate
from service.api import coactive_pb2 as pb
from service.server.db import Store

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def home(tmp_path_factory):
    return tmp_path_factory.mktemp("service-home")


@pytest.fixture(scope="module")
def server(home, small_server_args, local_server):
    s = local_server(home, *small_server_args, "--max-upload-mb", "1")
    yield s
    s.stop()


@pytest.fixture(scope="module")
def client(server):
    c = Client(server.channel(), retries=0)
    yield c
    c.channel.close()


@pytest.fixture(scope="module")
def songs(tmp_path_factory, write_song):
    folder = tmp_path_factory.mktemp("songs")
    return [write_song(folder / f"song{i}.wav", bpm=120 + 6 * i, seed=i) for i in range(2)]


def upload(client, path):
    return client.songs.UploadSong(upload_requests(path), timeout=60)


# ---------------------------------------------------------------- health, reflection, characters


def test_health_and_reflection(server):
    with server.channel() as channel:
        status = health_pb2_grpc.HealthStub(channel).Check(
            health_pb2.HealthCheckRequest(service="coactive.v1.Choreographies"), timeout=10).status
        assert status == health_pb2.HealthCheckResponse.SERVING
        stub = reflection_pb2_grpc.ServerReflectionStub(channel)
        answer = next(stub.ServerReflectionInfo(iter([reflection_pb2.ServerReflectionRequest(list_services="")]),
                                                timeout=10))
        names = {s.name for s in answer.list_services_response.service}
    assert {"coactive.v1.Songs", "coactive.v1.Jobs", "grpc.health.v1.Health"} <= names


def test_server_info_gives_the_version_and_what_perform_takes(client):
    from importlib import metadata

    info = client.server.GetServerInfo(pb.GetServerInfoRequest(), timeout=10)
    assert info.version == metadata.version("coactive") and info.api == "coactive.v1"
    assert list(info.controllers) == ["auto", "policy", "clock"] and info.fps == 30 and info.workers >= 1


def test_characters_list_and_describe(client, code_of):
    listed = client.characters.ListCharacters(pb.ListCharactersRequest(), timeout=30)
    assert "salamander" in [c.name for c in listed.characters]
    sal = client.characters.DescribeCharacter(pb.DescribeCharacterRequest(name="salamander"), timeout=30)
    assert sal.dofs and sal.links and not sal.vocabulary_ready
    assert all(d.limit.low <= d.babble_angle.low <= d.babble_angle.high <= d.limit.high for d in sal.dofs)
    code, message = code_of(client.characters.DescribeCharacter, pb.DescribeCharacterRequest(name="dragon"), timeout=30)
    assert code == grpc.StatusCode.NOT_FOUND and "salamander" in message


# ---------------------------------------------------------------- uploaded characters


def upload_character(client, filename, data, sidecar=None):
    request = pb.UploadCharacterRequest(filename=filename, data=data.encode() if isinstance(data, str) else data,
                                        sidecar=json.dumps(sidecar).encode() if sidecar else b"")
    return client.characters.UploadCharacter(request, timeout=60)


@pytest.fixture(scope="module")
def quad(client, quadruped_urdf, quadruped_sidecar):
    return upload_character(client, "robot.urdf", quadruped_urdf, quadruped_sidecar)


def test_an_uploaded_urdf_is_stored_listed_and_described(client, quad, quadruped_urdf, quadruped_sidecar, code_of):
    assert quad.name == "quad" and quad.id and not quad.builtin and quad.description == "a test quadruped"
    assert len(quad.dofs) == 8 and any("mesh" in w for w in quad.warnings)
    assert upload_character(client, "robot.urdf", quadruped_urdf, quadruped_sidecar).id == quad.id  # the same file once
    listed = {c.name: c for c in client.characters.ListCharacters(pb.ListCharactersRequest(), timeout=30).characters}
    assert listed["quad"].id == quad.id and listed["salamander"].builtin
    for ref in ("quad", quad.id):
        described = client.characters.DescribeCharacter(pb.DescribeCharacterRequest(name=ref), timeout=30)
        assert described.id == quad.id and [d.name for d in described.dofs] == [d.name for d in quad.dofs]
    code, message = code_of(upload_character, client, "other.urdf", quadruped_urdf.replace('lower="-0.6"', 'lower="-0.5"'))
    assert code == grpc.StatusCode.ALREADY_EXISTS and "'quad'" in message


@pytest.mark.parametrize("case", ["xxe", "billion laughs", "dtd", "absolute mesh", "dotdot mesh", "file url",
                                  "collision mesh", "too many links", "negative mass", "nan limit", "fixed joint",
                                  "cycle", "xacro", "huge box", "deep nesting", "wrong root", "garbage", "empty"])
def test_a_bad_character_upload_is_invalid_argument_with_the_importers_message(client, case, hostile_urdfs, code_of):
    text, message = hostile_urdfs[case]
    code, details = code_of(upload_character, client, "robot.urdf", text)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and re.search(message, details), details
    assert details.startswith("robot.urdf: ") and "/tmp" not in details


def test_bad_character_names_sidecars_and_sizes_are_refused(client, hostile_urdfs, quadruped_urdf, code_of):
    code, message = code_of(upload_character, client, "robot.urdf", quadruped_urdf, {"joints": {"nope": {}}})
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "nope" in message
    code, message = code_of(upload_character, client, "../robot.urdf", quadruped_urdf)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "without folders" in message
    code, message = code_of(upload_character, client, "robot.stl", quadruped_urdf)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and ".urdf" in message
    code, message = code_of(upload_character, client, "quad.json", "{}", {"description": "x"})
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "sidecar" in message
    code, message = code_of(upload_character, client, "robot.urdf", quadruped_urdf.replace('name="quad"', 'name="snake"'))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "built-in" in message
    code, message = code_of(upload_character, client, "robot.urdf", hostile_urdfs["huge"][0])
    assert code == grpc.StatusCode.RESOURCE_EXHAUSTED and "up to 2000000 bytes" in message
    code, _ = code_of(client.characters.DescribeCharacter, pb.DescribeCharacterRequest(name="robot"), timeout=30)
    assert code == grpc.StatusCode.NOT_FOUND


# ---------------------------------------------------------------- songs
# ---------------------------------------------------------------- songs


@pytest.fixture(scope="module")
def song(client, songs):
    return upload(client, songs[0])


def test_upload_is_stored_once_and_analysed(client, songs, song):
    assert song.size == songs[0].stat().st_size and song.filename == "song0.wav"
    assert upload(client, songs[0]).id == song.id
    analysis = client.songs.AnalyzeSong(pb.AnalyzeSongRequest(song_id=song.id), timeout=120)
    assert analysis.tempo == pytest.approx(120, abs=3)
    assert len(analysis.eight_counts) >= 4 and len(analysis.beats) > 16
    assert "octave_power" in json.loads(analysis.json)


def test_bad_uploads_are_refused_with_what_to_fix(client, songs, tmp_path, code_of):
    not_audio = tmp_path / "notes.wav"
    not_audio.write_bytes(b"these are not samples" * 100)
    code, message = code_of(upload, client, not_audio)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "not audio" in message

    def short():
        requests = upload_requests(songs[1])
        yield next(requests)
        yield next(requests)  # the header announces the whole file; only the first chunk follows

    code, message = code_of(client.songs.UploadSong, short(), timeout=30)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "ended after" in message

    cut = tmp_path / "cut.wav"
    cut.write_bytes(songs[1].read_bytes()[:20000])  # a wav whose header announces more than it holds
    code, message = code_of(upload, client, cut)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "truncated" in message

    big = tmp_path / "big.wav"
    big.write_bytes(b"\0" * (1024 * 1024 + 1))
    code, message = code_of(upload, client, big)
    assert code == grpc.StatusCode.RESOURCE_EXHAUSTED and "up to" in message

    def lying():  # announces a small file, then sends more than the server's limit
        yield pb.UploadSongRequest(header=pb.UploadHeader(filename="x.wav", size=1000))
        for _ in range(5):
            yield pb.UploadSongRequest(chunk=b"\0" * 300_000)

    code, _ = code_of(client.songs.UploadSong, lying(), timeout=30)
    assert code == grpc.StatusCode.INVALID_ARGUMENT

    text = tmp_path / "song.txt"
    text.write_text("not a song")
    code, message = code_of(upload, client, text)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and ".wav" in message
    code, _ = code_of(client.songs.AnalyzeSong, pb.AnalyzeSongRequest(song_id="nope"), timeout=30)
    assert code == grpc.StatusCode.NOT_FOUND


def test_a_deadline_too_short_for_the_analysis_is_deadline_exceeded(client, songs, code_of):
    fresh = upload(client, songs[1])
    code, _ = code_of(client.songs.AnalyzeSong, pb.AnalyzeSongRequest(song_id=fresh.id), timeout=0.05)
    assert code == grpc.StatusCode.DEADLINE_EXCEEDED


def test_recommend_needs_the_vocabulary_first(client, song, code_of):
    code, message = code_of(client.choreographies.Recommend,
                            pb.RecommendRequest(song_id=song.id, character="salamander"), timeout=30)
    assert code == grpc.StatusCode.FAILED_PRECONDITION and "JOB_KIND_VOCABULARY" in message


# ---------------------------------------------------------------- jobs


@pytest.fixture(scope="module")
def vocabulary(client):
    job = client.jobs.StartJob(pb.StartJobRequest(kind=pb.JOB_KIND_VOCABULARY, character="salamander"), timeout=30)
    seen = list(client.jobs.WatchJob(pb.GetJobRequest(job_id=job.id), timeout=300))
    return job, seen


def test_a_vocabulary_job_streams_its_progress_to_success(client, vocabulary, code_of):
    job, seen = vocabulary
    assert seen[-1].state == pb.JOB_STATE_SUCCEEDED, seen[-1].message
    assert {"babble", "moves"} <= {s.stage for s in seen}
    assert client.jobs.GetJob(pb.GetJobRequest(job_id=job.id), timeout=30).state == pb.JOB_STATE_SUCCEEDED
    assert job.id in [j.id for j in client.jobs.ListJobs(pb.ListJobsRequest(), timeout=30).jobs]
    code, _ = code_of(client.jobs.CancelJob, pb.GetJobRequest(job_id=job.id), timeout=30)
    assert code == grpc.StatusCode.FAILED_PRECONDITION
    code, _ = code_of(client.jobs.GetJob, pb.GetJobRequest(job_id="nope"), timeout=30)
    assert code == grpc.StatusCode.NOT_FOUND
    code, _ = code_of(client.jobs.StartJob, pb.StartJobRequest(character="salamander"), timeout=30)
    assert code == grpc.StatusCode.INVALID_ARGUMENT
    assert client.characters.DescribeCharacter(pb.DescribeCharacterRequest(name="salamander"), timeout=30).vocabulary_ready


# ---------------------------------------------------------------- choreographies


@pytest.fixture(scope="module")
def chor(client, song, vocabulary):
    client.songs.AnalyzeSong(pb.AnalyzeSongRequest(song_id=song.id), timeout=120)
    return client.choreographies.Recommend(pb.RecommendRequest(song_id=song.id, character="salamander"), timeout=60)


def test_recommend_and_get(client, chor, code_of):
    assert chor.version == 1 and len(chor.moves) >= 4 and chor.vocabulary_size == 2
    assert sum(c.score for c in chor.choices) == pytest.approx(chor.total_score)
    got = client.choreographies.GetChoreography(pb.GetChoreographyRequest(choreography_id=chor.id), timeout=30)
    assert list(got.moves) == list(chor.moves) and got.version == 1
    code, _ = code_of(client.choreographies.GetChoreography, pb.GetChoreographyRequest(choreography_id="x"), timeout=30)
    assert code == grpc.StatusCode.NOT_FOUND


def test_recommend_keeps_its_energy_and_refuses_an_unknown_one(client, chor, song, code_of):
    c = client.choreographies
    assert chor.energy == "calm"  # none asked: the character's calm vocabulary
    code, message = code_of(c.Recommend, pb.RecommendRequest(song_id=song.id, character="salamander", energy="wild"),
                            timeout=30)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "choose one of calm, lively, bold" in message
    code, message = code_of(c.Recommend, pb.RecommendRequest(song_id=song.id, character="salamander", energy="bold"),
                            timeout=30)
    assert code == grpc.StatusCode.FAILED_PRECONDITION and "energy 'bold'" in message  # its bold vocabulary is asked for
    calm = c.Recommend(pb.RecommendRequest(song_id=song.id, character="salamander", energy="calm"), timeout=60)
    got = c.GetChoreography(pb.GetChoreographyRequest(choreography_id=calm.id), timeout=30)
    assert calm.energy == got.energy == "calm" and list(calm.moves) == list(chor.moves)
    code, message = code_of(client.jobs.StartJob, pb.StartJobRequest(kind=pb.JOB_KIND_VOCABULARY, character="salamander",
                                                                    energy="wild"), timeout=30)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "wild" in message


def test_edits_locks_alternatives_undo_redo_and_their_errors(client, song, vocabulary, code_of):
    c = client.choreographies
    ch = c.Recommend(pb.RecommendRequest(song_id=song.id, character="salamander", seed=1), timeout=60)
    other = 1 - ch.moves[0]
    ch = c.SetMove(pb.SetMoveRequest(choreography_id=ch.id, version=1, count=0, move=other), timeout=30)
    assert ch.version == 2 and ch.moves[0] == other and ch.can_undo

    code, message = code_of(c.SetMove, pb.SetMoveRequest(choreography_id=ch.id, version=1, count=0, move=0), timeout=30)
    assert code == grpc.StatusCode.ABORTED and "version 2" in message
    code, message = code_of(c.SetMove, pb.SetMoveRequest(choreography_id=ch.id, version=2, count=99, move=0), timeout=30)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "out of range" in message
    code, _ = code_of(c.SetMove, pb.SetMoveRequest(choreography_id=ch.id, version=2, count=0, move=7), timeout=30)
    assert code == grpc.StatusCode.INVALID_ARGUMENT
    code, _ = code_of(c.SetMove, pb.SetMoveRequest(choreography_id="nope", version=2, count=0, move=0), timeout=30)
    assert code == grpc.StatusCode.NOT_FOUND

    ch = c.Lock(pb.LockRequest(choreography_id=ch.id, version=2, count=0), timeout=30)
    assert list(ch.locked) == [0]
    code, message = code_of(c.SetMove, pb.SetMoveRequest(choreography_id=ch.id, version=3, count=0, move=0), timeout=30)
    assert code == grpc.StatusCode.FAILED_PRECONDITION and "unlock" in message
    code, _ = code_of(c.Lock, pb.LockRequest(choreography_id=ch.id, version=3, count=0), timeout=30)
    assert code == grpc.StatusCode.FAILED_PRECONDITION
    ch = c.Rerecommend(pb.EditRequest(choreography_id=ch.id, version=3), timeout=30)
    assert ch.version == 4 and ch.moves[0] == other

    alts = c.Alternatives(pb.AlternativesRequest(choreography_id=ch.id, count=1), timeout=30)
    assert alts.version == 4 and alts.alternatives
    for a in alts.alternatives:
        assert set(a.terms) == {"profile", "repetition", "energy", "variety", "transition"}
        assert sum(a.terms.values()) == pytest.approx(a.score)
    code, _ = code_of(c.Alternatives, pb.AlternativesRequest(choreography_id=ch.id, count=-1), timeout=30)
    assert code == grpc.StatusCode.INVALID_ARGUMENT

    ch = c.Unlock(pb.LockRequest(choreography_id=ch.id, version=4, count=0), timeout=30)
    assert list(ch.locked) == []
    ch = c.Undo(pb.EditRequest(choreography_id=ch.id, version=5), timeout=30)
    assert list(ch.locked) == [0] and ch.can_redo
    ch = c.Redo(pb.EditRequest(choreography_id=ch.id, version=6), timeout=30)
    assert list(ch.locked) == [] and not ch.can_redo
    code, _ = code_of(c.Redo, pb.EditRequest(choreography_id=ch.id, version=7), timeout=30)
    assert code == grpc.StatusCode.FAILED_PRECONDITION


def test_of_edits_racing_on_one_version_exactly_one_is_accepted(server, chor):
    base = Client(server.channel(), retries=0).choreographies.Recommend(
        pb.RecommendRequest(song_id=chor.song_id, character="salamander", seed=3), timeout=60)
    start = threading.Barrier(8)

    def edit(i):
        with server.channel() as channel:
            c = Client(channel, retries=0)
            start.wait()
            try:
                return c.choreographies.SetMove(pb.SetMoveRequest(choreography_id=base.id, version=1, count=i % 4,
                                                                  move=1 - base.moves[i % 4]), timeout=30).version
            except grpc.RpcError as e:
                return e.code()

    with ThreadPoolExecutor(8) as pool:
        results = list(pool.map(edit, range(8)))
    assert results.count(2) == 1 and results.count(grpc.StatusCode.ABORTED) == 7, results
    with server.channel() as channel:
        got = Client(channel).choreographies.GetChoreography(pb.GetChoreographyRequest(choreography_id=base.id),
                                                            timeout=30)
    assert got.version == 2 and sum(a != b for a, b in zip(got.moves, base.moves)) == 1


# ---------------------------------------------------------------- performances


def test_perform_streams_the_usd_clip_and_the_report(client, chor, code_of):
    parts = list(client.performances.Perform(pb.PerformRequest(choreography_id=chor.id, version=chor.version),
                                             timeout=300))
    usda = b"".join(p.usda_chunk for p in parts if p.HasField("usda_chunk"))
    assert len(parts) >= 3 and usda.startswith(b"#usda")
    report = json.loads(parts[-1].report_json)
    assert [c["move"] for c in report["eight_counts"]] == list(chor.moves)
    # progress comes first, as the running seconds danced out of the song's duration
    kinds = [p.WhichOneof("part") for p in parts]
    progress = [p.progress for p in parts if p.HasField("progress")]
    assert progress and kinds.index("usda_chunk") > max(i for i, k in enumerate(kinds) if k == "progress")
    assert all(p.stage == "performance" and p.total > 0 for p in progress)
    done = [p.done for p in progress]
    assert done == sorted(done) and 0 < done[-1] <= progress[-1].total + 1e-6
    again = list(client.performances.Perform(pb.PerformRequest(choreography_id=chor.id, version=chor.version),
                                             timeout=300))
    assert not any(p.HasField("progress") for p in again)  # stored: streamed at once
    assert 0 <= report["beat_alignment_score"] <= 1 and report["version"] == chor.version
    assert report["evaluation"]["beat_alignment"] == report["beat_alignment_score"]
    code, _ = code_of(client.performances.Perform, pb.PerformRequest(choreography_id=chor.id, version=99), timeout=30)
    assert code == grpc.StatusCode.ABORTED
    for bad in (-1, 11):
        code, message = code_of(client.performances.Perform,
                                pb.PerformRequest(choreography_id=chor.id, fall_retries=bad), timeout=30)
        assert code == grpc.StatusCode.INVALID_ARGUMENT and "fall_retries must be 0 to 10" in message


def test_adjust_beats_rebuilds_the_choreography_on_the_new_grid_keeping_locks(client, song, vocabulary, code_of):
    c = client.choreographies
    ch = c.Recommend(pb.RecommendRequest(song_id=song.id, character="salamander", seed=11), timeout=60)
    assert len(ch.beats) > 16 and len(ch.count_starts) == len(ch.moves) and "tracker" in ch.beat_source
    ch = c.Lock(pb.LockRequest(choreography_id=ch.id, version=ch.version, count=0), timeout=30)
    doubled = c.AdjustBeats(pb.AdjustBeatsRequest(choreography_id=ch.id, version=ch.version,
                                                  adjustment=pb.BEAT_ADJUSTMENT_DOUBLE_TEMPO), timeout=120)
    assert doubled.version == ch.version + 1 and not doubled.can_undo
    assert len(doubled.beats) == 2 * len(ch.beats) - 1 and doubled.beat_source.startswith("adjusted: double tempo")
    assert len(doubled.moves) > 1.5 * len(ch.moves)  # about twice the counts on twice the beats
    assert list(doubled.locked) == [0] and doubled.moves[0] == ch.moves[0]  # the first count starts where it did
    fetched = c.GetChoreography(pb.GetChoreographyRequest(choreography_id=ch.id), timeout=30)
    assert list(fetched.beats) == list(doubled.beats) and list(fetched.moves) == list(doubled.moves)

    shifted = c.AdjustBeats(pb.AdjustBeatsRequest(choreography_id=ch.id, version=doubled.version,
                                                  adjustment=pb.BEAT_ADJUSTMENT_SHIFT_HALF_BEAT), timeout=120)
    assert shifted.beats[0] == pytest.approx((doubled.beats[0] + doubled.beats[1]) / 2)
    assert list(shifted.locked) == [0]  # half a beat later is the same count, moved: its lock is kept

    grid = [0.5 + 0.5 * i for i in range(20)]
    replaced = c.AdjustBeats(pb.AdjustBeatsRequest(choreography_id=ch.id, version=shifted.version,
                                                   adjustment=pb.BEAT_ADJUSTMENT_REPLACE, beats=grid), timeout=120)
    assert list(replaced.beats) == grid and replaced.beat_source.startswith("adjusted: replace")
    parts = list(client.performances.Perform(pb.PerformRequest(choreography_id=ch.id, version=replaced.version),
                                             timeout=300))
    report = json.loads(parts[-1].report_json)
    assert report["beats"] == grid and [c["move"] for c in report["eight_counts"]] == list(replaced.moves)

    for request, code in (
        (pb.AdjustBeatsRequest(choreography_id=ch.id, version=replaced.version), grpc.StatusCode.INVALID_ARGUMENT),
        (pb.AdjustBeatsRequest(choreography_id=ch.id, version=replaced.version,
                               adjustment=pb.BEAT_ADJUSTMENT_REPLACE, beats=[1.0, 0.5, 2.0, 3.0, 4.0]),
         grpc.StatusCode.INVALID_ARGUMENT),
        (pb.AdjustBeatsRequest(choreography_id=ch.id, version=replaced.version,
                               adjustment=pb.BEAT_ADJUSTMENT_HALVE_TEMPO, beats=[1.0]),
         grpc.StatusCode.INVALID_ARGUMENT),
        (pb.AdjustBeatsRequest(choreography_id=ch.id, version=1, adjustment=pb.BEAT_ADJUSTMENT_HALVE_TEMPO),
         grpc.StatusCode.ABORTED),
        (pb.AdjustBeatsRequest(choreography_id="nope", version=1, adjustment=pb.BEAT_ADJUSTMENT_HALVE_TEMPO),
         grpc.StatusCode.NOT_FOUND),
    ):
        assert code_of(c.AdjustBeats, request, timeout=60)[0] == code
    assert c.GetChoreography(pb.GetChoreographyRequest(choreography_id=ch.id), timeout=30).version == replaced.version


def test_an_uploaded_character_gets_a_vocabulary_a_choreography_and_a_performance(client, quad, song):
    job = client.jobs.StartJob(pb.StartJobRequest(kind=pb.JOB_KIND_VOCABULARY, character=quad.id), timeout=30)
    assert job.character == "quad"
    last = list(client.jobs.WatchJob(pb.GetJobRequest(job_id=job.id), timeout=300))[-1]
    assert last.state == pb.JOB_STATE_SUCCEEDED, last.message
    client.songs.AnalyzeSong(pb.AnalyzeSongRequest(song_id=song.id), timeout=120)
    ch = client.choreographies.Recommend(pb.RecommendRequest(song_id=song.id, character="quad"), timeout=60)
    assert ch.character == "quad" and ch.vocabulary_size == 2 and len(ch.moves) >= 4
    parts = list(client.performances.Perform(pb.PerformRequest(choreography_id=ch.id), timeout=300))
    report = json.loads(parts[-1].report_json)
    assert report["character"] == "quad" and [c["move"] for c in report["eight_counts"]] == list(ch.moves)
    assert b"fl_shin" in b"".join(p.usda_chunk for p in parts if p.HasField("usda_chunk"))


def test_a_stale_version_is_refused_before_the_stored_session_is_read(client, chor, home, code_of):
    import sqlite3

    fresh = client.choreographies.Recommend(pb.RecommendRequest(song_id=chor.song_id, character="salamander", seed=7),
                                            timeout=60)
    with sqlite3.connect(home / "service" / "coactive.db") as db:  # a session no parser could read
        db.execute("UPDATE choreographies SET session = '{broken' WHERE id = ?", (fresh.id,))
    code, message = code_of(client.performances.Perform, pb.PerformRequest(choreography_id=fresh.id, version=5),
                            timeout=30)
    assert code == grpc.StatusCode.ABORTED and "version 1" in message
    code, message = code_of(client.choreographies.SetMove, pb.SetMoveRequest(choreography_id=fresh.id, version=3,
                                                                             count=0, move=0), timeout=30)
    assert code == grpc.StatusCode.ABORTED and "version 1" in message


@pytest.mark.slow
def test_the_batch_client_turns_a_folder_of_songs_into_clips(server, songs, tmp_path, vocabulary):
    out = tmp_path / "clips"
    cmd = [sys.executable, "-m", "service.cli", "batch", "--server", server.address, str(songs[0].parent), "-o",
           str(out), "-q"]
    first = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr + first.stdout
    assert sorted(p.name for p in out.iterdir()) == ["song0.json", "song0.usda", "song0.wav", "song1.json",
                                                     "song1.usda", "song1.wav"]
    assert json.loads((out / "song1.json").read_text())["character"] == "salamander"
    for name in ("song0", "song1"):  # each clip finds its song beside it, and USD's validators find nothing
        assert validate(out / f"{name}.usda") == []
        assert (out / f"{name}.wav").read_bytes() == (songs[0].parent / f"{name}.wav").read_bytes()
    assert "2 of 2 songs done" in first.stdout
    again = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and again.stdout.count("skipped") == 2


def test_the_batch_client_uploads_a_character_file_first(server, songs, tmp_path, quad, hostile_urdfs, quadruped_urdf, quadruped_sidecar):
    folder = tmp_path / "quad"
    folder.mkdir()
    (folder / "robot.urdf").write_text(quadruped_urdf)
    (folder / "robot.coactive.json").write_text(json.dumps(quadruped_sidecar))
    cmd = [sys.executable, "-m", "service.cli", "batch", "--server", server.address, "-q", str(songs[0]),
           "-o", str(tmp_path / "clips"), "--character"]
    run = subprocess.run(cmd + [str(folder / "robot.urdf")], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr + run.stdout
    assert json.loads((tmp_path / "clips" / "song0.json").read_text())["character"] == "quad"
    (folder / "evil.urdf").write_text(hostile_urdfs["xxe"][0])
    run = subprocess.run(cmd + [str(folder / "evil.urdf")], capture_output=True, text=True, timeout=600)
    assert run.returncode != 0 and "external entity 'xxe'" in run.stderr and len(run.stderr.strip().splitlines()) == 1


def test_batch_retries_then_reports_an_unreachable_server(tmp_path, songs, code_of):
    from client_plugin.batch import connect

    client = connect("127.0.0.1:1", retries=2)
    client.backoff = 0.01
    code, _ = code_of(client.call, client.characters.ListCharacters, pb.ListCharactersRequest(), timeout=5)
    assert code == grpc.StatusCode.UNAVAILABLE


# ---------------------------------------------------------------- deletes


def test_choreographies_and_songs_are_deleted_with_their_files(client, chor, home, write_song, tmp_path, code_of):
    fresh = client.choreographies.Recommend(pb.RecommendRequest(song_id=chor.song_id, character="salamander",
                                                                seed=11), timeout=60)
    list(client.performances.Perform(pb.PerformRequest(choreography_id=fresh.id), timeout=300))
    artifacts = home / "service" / "artifacts"
    assert list(artifacts.glob(f"performances/{fresh.id}-v*"))
    code, message = code_of(client.songs.DeleteSong, pb.DeleteSongRequest(song_id=chor.song_id), timeout=30)
    assert code == grpc.StatusCode.FAILED_PRECONDITION and "DeleteChoreography" in message
    deleted = client.choreographies.DeleteChoreography(pb.GetChoreographyRequest(choreography_id=fresh.id), timeout=30)
    assert deleted.id == fresh.id and deleted.freed_bytes > 0
    assert not list(artifacts.glob(f"performances/{fresh.id}-v*")) and not Store(home / "service").edits(fresh.id)
    code, _ = code_of(client.choreographies.GetChoreography, pb.GetChoreographyRequest(choreography_id=fresh.id),
                      timeout=30)
    assert code == grpc.StatusCode.NOT_FOUND
    alone = upload(client, write_song(tmp_path / "alone.wav", bpm=100, seed=5))
    client.songs.AnalyzeSong(pb.AnalyzeSongRequest(song_id=alone.id), timeout=120)
    assert client.songs.DeleteSong(pb.DeleteSongRequest(song_id=alone.id), timeout=30).freed_bytes == alone.size
    code, _ = code_of(client.songs.AnalyzeSong, pb.AnalyzeSongRequest(song_id=alone.id), timeout=30)
    assert code == grpc.StatusCode.NOT_FOUND
    assert not list(artifacts.glob(f"songs/{alone.id}*")) and not list(artifacts.glob(f"analyses/{alone.id}*"))


# ---------------------------------------------------------------- many clients, then kill -9


def test_many_clients_at_once(server, chor, vocabulary):
    def session(i):
        with server.channel() as channel:
            c = Client(channel, retries=0)
            ch = c.choreographies.Recommend(pb.RecommendRequest(song_id=chor.song_id, character="salamander",
                                                                seed=100 + i), timeout=60)
            for _ in range(5):
                ch = c.choreographies.SetMove(pb.SetMoveRequest(choreography_id=ch.id, version=ch.version, count=1,
                                                                move=1 - ch.moves[1]), timeout=60)
                c.choreographies.Alternatives(pb.AlternativesRequest(choreography_id=ch.id, count=0), timeout=60)
            return ch.version

    with ThreadPoolExecutor(16) as pool:
        assert list(pool.map(session, range(16))) == [6] * 16


def test_kill_9_in_a_burst_of_edits_loses_no_accepted_edit(server, client, chor, home):
    accepted = []
    enough = threading.Event()

    def burst():
        c = Client(server.channel(), retries=0)
        version, moves = chor.version, list(chor.moves)
        try:
            while True:
                count = len(accepted) % len(moves)
                got = c.choreographies.SetMove(pb.SetMoveRequest(choreography_id=chor.id, version=version,
                                                                 count=count, move=1 - moves[count]), timeout=30)
                version, moves = got.version, list(got.moves)
                accepted.append((version, moves))
                if len(accepted) >= 15:
                    enough.set()
        except grpc.RpcError:
            enough.set()

    thread = threading.Thread(target=burst)
    thread.start()
    assert enough.wait(120)
    server.kill()
    thread.join(60)
    assert len(accepted) >= 15
    server.start()
    with server.channel() as channel:
        got = Client(channel).choreographies.GetChoreography(pb.GetChoreographyRequest(choreography_id=chor.id),
                                                            timeout=30)
    last_version, last_moves = accepted[-1]
    assert got.version in (last_version, last_version + 1)  # the last may be committed but unanswered
    if got.version == last_version:
        assert list(got.moves) == last_moves
    history = {e["version"] for e in Store(home / "service").edits(chor.id)}
    assert {v for v, _ in accepted} <= history
