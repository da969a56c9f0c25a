"""The recommender learning from an animator through the service: edits of a user's choreography become
preferences in the store, GetLearnedWeights shows the re-fitted weights, they survive a server restart,
ResetLearnedWeights forgets them, and bad users or orders are refused with INVALID_ARGUMENT."""

import grpc
import pytest

from client_plugin.batch import Client, upload_requests
from service.api import coactive_pb2 as pb

pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore::DeprecationWarning")]


@pytest.fixture(scope="module")
def home(tmp_path_factory):
    return tmp_path_factory.mktemp("recommender-home")


@pytest.fixture(scope="module")
def song_id(home, small_server_args, local_server, write_song, tmp_path_factory):
    s = local_server(home, *small_server_args)
    client = Client(s.channel(), retries=0)
    song = client.songs.UploadSong(upload_requests(write_song(tmp_path_factory.mktemp("song") / "a.wav")), timeout=60)
    client.songs.AnalyzeSong(pb.AnalyzeSongRequest(song_id=song.id), timeout=120)
    job = client.jobs.StartJob(pb.StartJobRequest(kind=pb.JOB_KIND_VOCABULARY, character="salamander"), timeout=30)
    assert list(client.jobs.WatchJob(pb.GetJobRequest(job_id=job.id), timeout=300))[-1].state == pb.JOB_STATE_SUCCEEDED
    client.channel.close()
    s.stop()
    return song.id


def learned(c, user, project=""):
    return c.GetLearnedWeights(pb.LearnedWeightsRequest(user=user, project=project), timeout=30)


def test_edits_teach_weights_that_survive_a_restart_and_reset(home, song_id, small_server_args, local_server, code_of):
    s = local_server(home, *small_server_args)
    c = Client(s.channel(), retries=0).choreographies
    ch = c.Recommend(pb.RecommendRequest(song_id=song_id, character="salamander", user="ana", project="film"),
                     timeout=60)
    assert (ch.user, ch.project) == ("ana", "film")
    assert dict(learned(c, "ana", "film").weights) == dict(learned(c, "ana", "film").default_weights)
    for count in range(len(ch.moves)):  # the animator replaces every count's move with the other one
        ch = c.SetMove(pb.SetMoveRequest(choreography_id=ch.id, version=ch.version, count=count,
                                         move=1 - ch.moves[count]), timeout=30)
    ch = c.Lock(pb.LockRequest(choreography_id=ch.id, version=ch.version, count=0), timeout=30)
    taught = learned(c, "ana", "film")
    assert taught.preferences == len(ch.moves) + 1 and taught.liked_transitions > 0
    assert dict(taught.weights) != dict(taught.default_weights)
    assert learned(c, "ana").preferences == taught.preferences  # the user's over all projects
    assert learned(c, "bob").preferences == 0
    alts = c.Alternatives(pb.AlternativesRequest(choreography_id=ch.id, count=1), timeout=30).alternatives
    assert "transition" in alts[0].terms and sum(alts[0].terms.values()) == pytest.approx(alts[0].score)
    s.stop()

    s = local_server(home, *small_server_args)  # a restarted server fits the same weights from the store
    c = Client(s.channel(), retries=0).choreographies
    again = learned(c, "ana", "film")
    assert dict(again.weights) == pytest.approx(dict(taught.weights)) and again.preferences == taught.preferences
    fresh = c.Recommend(pb.RecommendRequest(song_id=song_id, character="salamander", user="ana", project="film",
                                            order=pb.SEARCH_ORDER_HIGHLIGHTS_FIRST), timeout=60)
    assert len(fresh.moves) == len(ch.moves)
    reset = c.ResetLearnedWeights(pb.LearnedWeightsRequest(user="ana", project="film"), timeout=30)
    assert reset.preferences == 0 and dict(reset.weights) == dict(reset.default_weights)

    for request in (pb.LearnedWeightsRequest(), pb.LearnedWeightsRequest(project="film"),
                    pb.LearnedWeightsRequest(user="0123456789abcdef")):
        code, details = code_of(c.GetLearnedWeights, request, timeout=30)
        assert code == grpc.StatusCode.INVALID_ARGUMENT and "/" not in details
    code, _ = code_of(c.Recommend, pb.RecommendRequest(song_id=song_id, character="salamander", order=9), timeout=60)
    assert code == grpc.StatusCode.INVALID_ARGUMENT
    code, _ = code_of(c.Recommend, pb.RecommendRequest(song_id=song_id, character="salamander", project="x"),
                      timeout=60)
    assert code == grpc.StatusCode.INVALID_ARGUMENT
    s.stop()
