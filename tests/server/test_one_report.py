"""One dance job: `coactive dance` and the service (through the batch client) write the same report."""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from client_plugin.batch import Client, dance_song, ensure_vocabulary
from service.api import coactive_pb2 as pb
from service.body.character import load
from service.dance.beat_marks import MARK_TEMPOS, save_marks
from service.dance.tempos import TEMPO_CHECKS, save_validity
from service.dance.vocabulary import Vocabulary
from service.motion.moves import MOVE_SPACES, space_limits
from service.music.analysis import analyze
from service.pipeline import DanceReport, perform_dance

# what differs by design: how long each stage took, the files each wrote, and the service's ids for the
# choreography it stored (the CLI stores none)
PER_RUN = ("timings", "outputs", "choreography_id", "version")


@pytest.fixture(scope="module")
def built_home(tmp_path_factory, local_server, small_server_args):
    """A $COACTIVE_HOME whose server built the salamander's vocabulary, once for the module's tests to copy."""
    home = tmp_path_factory.mktemp("built") / "home"
    home.mkdir()
    server = local_server(home, *small_server_args)
    try:
        client = Client(server.channel(), retries=0)
        ensure_vocabulary(client, "salamander")
        client.channel.close()
    finally:
        server.stop()
    return home


def _folders(tmp_path, built_home):
    """(home, clips, local): the server's and the CLI's $COACTIVE_HOME (a copy of `built_home`), the batch
    client's clips, the CLI's."""
    home, clips, local = (tmp_path / name for name in ("home", "clips", "cli"))
    shutil.copytree(built_home, home)
    clips.mkdir()
    local.mkdir()
    return home, clips, local


def _cli_dance(home, song, out, *extra) -> tuple[dict, str]:
    """`coactive dance` with the server's small budgets on the server's artifact cache: (its report, what it said)."""
    run = subprocess.run([sys.executable, "-m", "service.cli", "dance", str(song), "--character", "salamander",
                          "--babble-episodes", "6", "--moves", "2", "--workers", "1", "-q", "-o", str(out), *extra],
                         capture_output=True, text=True, timeout=600, env=dict(os.environ, COACTIVE_HOME=str(home)))
    assert run.returncode == 0, run.stderr
    return json.loads(out.with_suffix(".json").read_text()), run.stdout


@pytest.mark.slow
def test_the_cli_and_the_service_report_the_same_dance(tmp_path, built_home, local_server, small_server_args,
                                                       write_song):
    home, clips, local = _folders(tmp_path, built_home)
    song = write_song(tmp_path / "song.wav")
    server = local_server(home, *small_server_args)
    try:
        client = Client(server.channel(), retries=0)
        dance_song(client, song, "salamander", clips)
        client.channel.close()
    finally:
        server.stop()
    made, _ = _cli_dance(home, song, local / "song.usda")
    served = json.loads((clips / "song.json").read_text())
    assert set(served) == set(made) == set(DanceReport.__dataclass_fields__)
    assert served["choreography_id"] and served["version"] == 1 and made["choreography_id"] is None
    assert served["timings"] and made["timings"]
    for key in PER_RUN:
        served.pop(key), made.pop(key)
    assert served == made
    assert made["song"] == "song.wav" and len(made["eight_counts"]) >= 4 and made["artifacts_cached"] is True


@pytest.mark.slow
def test_the_cli_and_the_service_choose_a_fallen_count_anew_the_same_way(tmp_path, built_home, local_server,
                                                                           small_server_args, write_song):
    """A vocabulary whose second move topples the salamander and is the only one on the beat: the CLI
    (`--fall-retries`) and the service (PerformRequest.fall_retries, through the batch client) choose the counts
    it falls in anew alike, from every move that stands (the one left out for marking the beat poorly
    included), and the service keeps the dance it danced as the choreography's next version. Five retries:
    the search offers the toppling move again at the later counts."""
    home, clips, local = _folders(tmp_path, built_home)
    song = write_song(tmp_path / "song.wav")
    (stored,) = home.rglob("moves.npy")
    moves = np.load(stored)
    ch = load("salamander")
    moves[1, :, 0], moves[1, :, 1] = space_limits(ch, MOVE_SPACES["bold"]), 0.5  # every joint to its limit, half time
    np.save(stored, moves)
    # its checks passed both moves at every tempo, as they pass a move that topples the body only after another
    # one, and its marks put only the toppling one on the beat, so the dance as searched dances nothing else
    save_validity(stored.parent, moves, {t: np.ones(len(moves), dtype=bool) for t in TEMPO_CHECKS})
    save_marks(stored.parent, moves, Vocabulary.load(stored.parent).own_lags,
               {t: np.array([0.0, 1.0]) for t in MARK_TEMPOS})

    made, said = _cli_dance(home, song, local / "song.usda", "--fall-retries", "5")
    assert made["tempo_left_out"] == [] and made["beat_left_out"] == [0]
    assert made["rechosen"] and {r["move"] for r in made["rechosen"]} == {1} and not made["fell"]
    danced = [c["move"] for c in made["eight_counts"]]
    assert all(danced[r["count"]] == 0 for r in made["rechosen"])  # the move off the beat, where the body fell
    assert f"eight-count {made['rechosen'][0]['count']} chosen anew (it danced move 1; the body fell at" in said
    server = local_server(home, *small_server_args)
    try:
        client = Client(server.channel(), retries=0)
        dance_song(client, song, "salamander", clips, fall_retries=5)
        served = json.loads((clips / "song.json").read_text())
        chor = client.choreographies.GetChoreography(pb.GetChoreographyRequest(choreography_id=served["choreography_id"]),
                                                     timeout=30)
        client.channel.close()
    finally:
        server.stop()
    assert served["version"] == chor.version == 2 and chor.can_undo  # the dance danced, kept as an edit
    assert list(chor.moves) == [c["move"] for c in served["eight_counts"]]
    for key in PER_RUN:
        served.pop(key), made.pop(key)
    assert served == made


def test_a_dance_that_falls_whatever_is_chosen_anew_is_searched_again_without_the_marks(tmp_path, built_home,
                                                                                       write_song):
    """`pipeline.perform_dance`'s fallback, in real physics: where every count chosen anew under the marks' cut
    still falls, the dance searched without the cut is danced and steadied, and the one that stayed up longer is
    delivered; a search without the cut that falls sooner leaves the first dance as it was."""
    home = tmp_path / "home"
    shutil.copytree(built_home, home)
    (stored,) = home.rglob("moves.npy")
    moves = np.load(stored)
    moves[1, :, 0], moves[1, :, 1] = space_limits(load("salamander"), MOVE_SPACES["bold"]), 0.5  # topples the body
    np.save(stored, moves)
    vocab = Vocabulary.load(stored.parent)
    song = write_song(tmp_path / "song.wav")
    analysis = analyze(song).to_dict()
    counts = len(analysis["eight_counts"])

    def always(move):  # a search that fills every count it may choose with `move`
        return lambda locked, allowed: [locked.get(i, move) for i in range(counts)]

    middle = counts // 2
    toppled_midway = [1 if i == middle else 0 for i in range(counts)]

    def dance(unmarked):  # searched with the cut, every count chosen anew puts the toppling move in the middle
        def rechoose(locked, allowed):
            return [locked.get(i, m) for i, m in enumerate(toppled_midway)]

        report, _ = perform_dance(load("salamander"), vocab, stored.parent.name, analysis, [1] * counts, song,
                                  tmp_path / "dance.usda", "clock", retries=2, unmarked=unmarked, rechoose=rechoose)
        return report

    stood = dance(always(0))
    assert stood.searched_without_marks and not stood.fell
    assert [c["move"] for c in stood.eight_counts] == [0] * counts and stood.rechosen == []
    kept = dance(always(1))  # without the cut the body falls sooner, in the first count
    assert not kept.searched_without_marks and kept.fell
    assert [c["move"] for c in kept.eight_counts] == toppled_midway and kept.rechosen[0]["count"] == 0
    assert kept.fall_time > analysis["eight_counts"][middle][0] - 1.0  # it fell where the toppling move came
