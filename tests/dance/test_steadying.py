"""Steadying: a dance that falls is danced again with the count it fell in chosen anew (real pybullet, the real
beam search)."""

import json
from dataclasses import replace

import numpy as np
import pytest
import soundfile as sf

from service.cli import main
from service.commands.dance import summary
from service.dance.choreography import choreograph
from service.dance.performance import Score
from service.dance.steadying import blamed_count, sounding_starts, steady
from service.dance.vocabulary import Vocabulary
from service.motion.move_graph import MoveFeatures, build_move_graph
from service.motion.moves import MOVE_SPACES, space_limits
from service.pipeline import perform_dance


def test_a_fall_belongs_to_the_move_that_sounds_from_the_beat_before_its_count():
    beats = 0.5 * np.arange(1, 14)
    score = Score(beats=beats, count_beats=np.array([[0, 4], [4, 8], [8, 12]]), moves=[np.zeros((2, 2))] * 3,
                  duration=7.0)
    starts = sounding_starts(score, lead=0.1)
    assert starts[0] == -np.inf and starts[1:] == pytest.approx([2.0 - 0.1, 4.0 - 0.1])  # beats 3 and 7, led
    assert [blamed_count(starts, t) for t in (0.2, 1.8, 1.95, 3.0, 3.85, 6.5)] == [0, 0, 1, 1, 1, 2]


def test_choreograph_keeps_each_count_to_its_own_allowed_moves():
    q, p = 3, 6
    features = [MoveFeatures(np.full(8, 1.0 + i), 1.0 + i, 0.1 * (1 + i), 0.0, "still", np.ones(4, bool))
                for i in range(q)]
    rng = np.random.default_rng(0)
    melody, segment = rng.random((p, 8)), np.zeros(p, dtype=int)
    graph = build_move_graph(features)
    first = choreograph(melody, segment, features, graph).moves
    allowed = np.ones((p, q), dtype=bool)
    allowed[2, first[2]] = False
    again = choreograph(melody, segment, features, graph, locked={0: first[0], 1: first[1]}, allowed=allowed).moves
    assert again[:2] == first[:2] and again[2] != first[2]
    with pytest.raises(ValueError, match="one flag per move"):
        choreograph(melody, segment, features, graph, allowed=np.ones((p + 1, q), dtype=bool))


def _two_moves(salamander) -> Vocabulary:
    """Move 0 sways gently; move 1 swings every joint to the bold space's limits at half time and topples the
    salamander."""
    d = salamander.dof_count
    moves = np.zeros((2, d, 2))
    moves[0, 0] = (0.15, 1.0)
    moves[1, :, 0] = space_limits(salamander, MOVE_SPACES["bold"])
    moves[1, :, 1] = 0.5
    features = [MoveFeatures(np.full(8, 1.0 + i), 1.0 + i, 0.1 * (1 + i), 0.0, "still", np.ones(d, bool))
                for i in range(2)]
    return Vocabulary(moves=moves, features=features, graph=build_move_graph(features), lag=0.05, attempts=2,
                      lags=np.full(2, 0.05))


def _song(counts: int) -> dict:
    beats = 0.5 * np.arange(1, 4 * counts + 3)
    spans = [[float(beats[4 * i]), float(beats[4 * i + 4])] for i in range(counts)]
    return {"beats": beats.tolist(), "eight_counts": spans, "count_beats": [[4 * i, 4 * i + 4] for i in range(counts)],
            "duration": float(beats[-1] + 0.5), "count_melody": [[0.5] * 8] * counts, "count_segments": [0] * counts,
            "tempo": 120.0}


def _audio(folder, song: dict) -> str:
    """A quiet wav as long as the song, for the clip to reference."""
    path = folder / "song.wav"
    sf.write(path, np.zeros(int(22050 * song["duration"]), dtype=np.float32), 22050)
    return str(path)


def test_a_dance_that_falls_is_danced_again_with_the_fallen_count_chosen_anew(salamander, tmp_path):
    vocab, song = _two_moves(salamander), _song(4)
    audio = _audio(tmp_path, song)
    features, graph = vocab.features, vocab.graph
    searched = []

    def rechoose(locked, allowed):
        searched.append((dict(locked), allowed.copy()))
        return choreograph(song["count_melody"], song["count_segments"], features, graph, locked=locked,
                           allowed=allowed).moves

    fallen, _ = perform_dance(salamander, vocab, "key", song, [0, 1, 0, 0], audio, tmp_path / "a.usda",
                              controller="clock")
    assert fallen.fell and fallen.rechosen == []
    report, perf = perform_dance(salamander, vocab, "key", song, [0, 1, 0, 0], audio, tmp_path / "b.usda",
                                 controller="clock", rechoose=rechoose, retries=3)
    assert not report.fell and not perf.fell
    assert [c["move"] for c in report.eight_counts][:2] == [0, 0]
    first = report.rechosen[0]  # it fell as move 1 faded in, over the last beat of count 0
    assert (first["count"], first["move"]) == (1, 1) and first["fall_time"] == fallen.fall_time
    assert song["eight_counts"][1][0] - 0.5 - vocab.lag <= first["fall_time"] < song["eight_counts"][1][0]
    assert first["fall_reason"] == fallen.fall_reason
    assert all(r["move"] == 1 for r in report.rechosen)  # only the toppling move was ever chosen out
    locked, allowed = searched[0]
    assert locked == {0: 0} and not allowed[1, 1] and allowed[[0, 2, 3]].all()
    assert perf.frame_times[-1] == pytest.approx(fallen.duration, abs=0.05)  # the whole song, for the clip
    assert json.loads(json.dumps(report.to_dict()))["rechosen"] == report.rechosen
    said = summary(replace(report, outputs={}, timings={}))
    assert "eight-count 1 chosen anew (it danced move 1; the body fell at 2.30 s: the body flipped over)" in said
    assert "stayed on its feet for the whole song" in said
    searched.clear()
    locked, _ = perform_dance(salamander, vocab, "key", song, [0, 1, 0, 0], audio, tmp_path / "c.usda",
                              controller="clock", rechoose=rechoose, retries=3, fixed={1})
    assert locked.fell and locked.rechosen == [] and searched == []  # the animator's lock is never chosen anew


def test_with_every_move_forbidden_at_a_count_the_longest_standing_dance_is_kept(salamander, tmp_path):
    vocab, song = _two_moves(salamander), _song(3)
    audio = _audio(tmp_path, song)
    wild = vocab.moves[1]
    only_wild = Vocabulary(moves=np.array([wild]), features=vocab.features[1:], graph=build_move_graph(vocab.features[1:]),
                           lag=0.05, attempts=1, lags=np.full(1, 0.05))
    calls = []

    def rechoose(locked, allowed):
        calls.append(locked)
        return [0] * 3

    report, perf = perform_dance(salamander, only_wild, "key", song, [0, 0, 0], audio, tmp_path / "c.usda",
                                 controller="clock", rechoose=rechoose, retries=3)
    assert report.fell and perf.fell and calls == []  # one move, forbidden where it fell: nothing to choose
    assert report.rechosen == []  # the dance delivered is the first one, chosen anew nowhere
    with pytest.raises(ValueError, match="retries"):
        steady([0], lambda moves, until: perf, np.array([-np.inf]), rechoose, 1, retries=-1)


def test_dance_refuses_a_negative_retry_count_by_name(capsys):
    with pytest.raises(SystemExit) as e:
        main(["dance", "song.wav", "--fall-retries", "-1"])
    assert e.value.code == 2 and "fall retries, 0 or more, got '-1'" in capsys.readouterr().err
