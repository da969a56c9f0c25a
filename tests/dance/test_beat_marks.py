"""Beat marks: a move that marks the beat in practice at a song's tempo is danced there, one that does not is left out."""

import json
from dataclasses import replace

import numpy as np
import pytest
import soundfile as sf

from service.body.character import load
from service.dance.energy import play
from service.dance.vocabulary import vocabulary_of
from service.music.songgen import SongSpec, synthesize
from service.pipeline import dance
from service.dance import beat_marks as bm
from service.dance.beat_marks import MARK_MIN, MARKS_FILE, after_a_fall, beat_marks, mark_at, on_the_beat, stored_marks

# two moves of the cheetah's default calm vocabulary (its 7th and 21st), DOF -> amplitude, each at the base
# frequency, with the lag each is danced with: the first leaves the body's slowest moments between the beats at
# every checked tempo, the second puts them on the beat
OFF_THE_BEAT = ({12: 0.0934, 16: 0.24, 20: -0.1237, 25: 0.0197, 28: 0.0996, 32: 0.12, 35: 0.2294, 37: 0.08,
                 43: -0.3577, 48: -0.12, 51: 0.0249, 52: -0.0358, 58: -0.32}, 0.0083)
ON_THE_BEAT = ({4: 0.068, 5: -0.2607, 6: 0.0115, 11: -0.3828, 12: 0.012, 18: 0.0685, 20: -0.135, 26: -0.0224,
                33: -0.0804, 35: -0.2496, 40: -0.1169, 52: 0.2098, 53: -0.0009, 55: -0.041, 56: 0.0244}, 0.0685)


@pytest.fixture(scope="module")
def cheetah_moves():
    cheetah = load("cheetah")
    moves, lags = [], []
    for amplitudes, lag in (OFF_THE_BEAT, ON_THE_BEAT):
        move = np.zeros((cheetah.dof_count, 2))
        for dof, amp in amplitudes.items():
            move[dof] = (amp, 1.0)
        moves.append(move)
        lags.append(lag)
    return cheetah, np.stack(moves), np.array(lags)


def test_the_move_that_marks_the_beat_is_told_from_the_one_that_does_not_and_the_marks_are_kept(
        cheetah_moves, tmp_path, monkeypatch):
    cheetah, moves, lags = cheetah_moves
    marks = beat_marks(cheetah, moves, lags, (120.0,), tmp_path, workers=2)
    off, on = marks[120.0]
    assert off < 0.5 <= MARK_MIN <= on <= 1.0
    assert on_the_beat(marks, 120.0).tolist() == [False, True]
    # kept in the folder: asked again, nothing is played
    saved = json.loads((tmp_path / MARKS_FILE).read_text())
    assert saved["tempos"]["120"] == pytest.approx(marks[120.0].tolist(), abs=1e-6)
    monkeypatch.setattr(bm, "_marks", lambda job: pytest.fail("played a tempo already kept"))
    assert beat_marks(cheetah, moves, lags, (120.0,), tmp_path)[120.0] == pytest.approx(marks[120.0], abs=1e-6)
    # a record of other leads is not theirs: the same moves led otherwise mark the beat otherwise
    assert stored_marks(tmp_path, moves, lags + 0.05) == {}
    # one worker or two, the same marks
    monkeypatch.undo()
    assert beat_marks(cheetah, moves, lags, (120.0,), None, workers=1)[120.0] == pytest.approx(marks[120.0])


def test_a_mark_between_two_checked_tempos_is_read_off_the_line_between_them():
    marks = {100.0: np.array([0.2, 0.9]), 120.0: np.array([0.6, 0.5])}
    assert mark_at(marks, 105.0) == pytest.approx([0.3, 0.8])
    assert mark_at(marks, 120.0) == pytest.approx([0.6, 0.5])
    assert mark_at(marks, 170.0) == pytest.approx([0.6, 0.5])  # past the last measured tempo: its marks
    assert mark_at({}, 110.0) is None


def test_the_best_marking_half_is_kept_where_too_few_reach_the_mark():
    marks = {120.0: np.array([0.1, 0.85, 0.3, 0.5, 0.2, 0.4])}
    # one of six reaches 0.8: the best three are kept, in any order of the vocabulary
    assert on_the_beat(marks, 120.0).tolist() == [False, True, False, True, False, True]
    # the share is of the candidates: two playable moves keep one, the others are the caller's to cut
    among = np.array([True, False, True, False, False, False])
    assert on_the_beat(marks, 120.0, among=among).tolist() == [False, True, True, True, True, True]
    # a move the policy holds was judged on the beat by it: kept, and not a candidate
    holders = ["policy", "clock", "clock", "clock", "clock", "clock"]
    assert on_the_beat(marks, 120.0, holders=holders).tolist() == [True, True, False, True, False, True]
    # every move reaching the mark: all kept
    assert on_the_beat({120.0: np.full(4, 0.9)}, 120.0).all()
    # nothing measured: nothing known against any move
    assert on_the_beat({}, 120.0, among=np.ones(3, dtype=bool)).all()


def test_a_count_chosen_anew_after_a_fall_may_take_any_move_that_stands():
    standing, marking = np.array([True, True, False, True]), np.array([False, True, False, False])
    cut = after_a_fall(standing, marking, 4, 2)
    assert cut.shape == (4, 4)
    assert cut[2].tolist() == standing.tolist()  # the count fallen in: every move the tempo checks leave
    assert all(cut[i].tolist() == marking.tolist() for i in (0, 1, 3))  # the others keep to the marks
    assert (after_a_fall(standing, marking, 4, 4) == marking).all()  # no such count: the marks everywhere


def test_a_dance_leaves_out_the_move_that_misses_the_beat_and_says_so(cheetah_moves, tmp_path):
    """Through `pipeline.dance`, as `coactive dance --vocabulary FOLDER` runs it: of a two-move vocabulary, the move
    whose practice misses the beat is left out, the report lists it, and every count dances the other."""
    cheetah, moves, lags = cheetah_moves
    runs = [play(cheetah, m, 120.0) for m in moves]
    vocab = replace(vocabulary_of(cheetah, list(moves), runs, attempts=2, lags=False), lag=float(lags.min()), lags=lags)
    vocab.save(tmp_path / "vocabulary")
    song = synthesize(SongSpec(bpm=120, duration=12), seed=0)
    sf.write(tmp_path / "song.wav", song.y, song.sr)
    report = dance(tmp_path / "song.wav", "cheetah", tmp_path / "dance.usda", vocabulary=tmp_path / "vocabulary",
                   controller="clock")
    assert report.beat_left_out == [0] and report.tempo_left_out == []
    assert {c["move"] for c in report.eight_counts} == {1}
    assert json.loads((tmp_path / "dance.json").read_text())["beat_left_out"] == [0]
