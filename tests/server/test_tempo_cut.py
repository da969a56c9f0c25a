"""An energy's cut of the bold vocabulary reads the tempo checks and beat marks of the vocabulary it was cut from."""

from pathlib import Path

import numpy as np

from service import store
from service.dance import beat_marks, tempos
from service.dance.vocabulary import Vocabulary
from service.motion.move_graph import build_move_graph
from service.server import worker
from service.server.config import Config
from service.server.db import Store
from service.server.engine import Engine


def _vocabulary(features, moves):
    return Vocabulary(moves=moves, features=features, graph=build_move_graph(features), lag=0.0, attempts=len(moves))


def test_a_cut_sees_checks_its_whole_vocabulary_gets_after_the_cut(random_vocabulary, tmp_path):
    feats = random_vocabulary(6)
    moves = np.random.default_rng(0).uniform(-0.5, 0.5, (6, 12, 2))
    whole, folder = tmp_path / "bold", tmp_path / "bold" / "energy-lively"
    _vocabulary(feats, moves).save(whole)
    index = np.array([0, 2, 3, 5])
    cut = _vocabulary([feats[i] for i in index], moves[index])
    cut.save(folder)
    store.write_json(folder / "complete", {"energy": "lively", "of": "bold", "index": index.tolist()})
    assert worker.playable_moves(folder, cut, 90.0).all()  # nothing checked yet: every move passes
    # the job finishes its checks after the cut was made: move 3 of the whole falls at 80 BPM
    checks = tempos.stored_validity(whole, moves)
    checks[80.0] = np.array([True, True, True, False, True, True])
    checks[100.0] = np.ones(6, dtype=bool)
    tempos.save_validity(whole, moves, checks)
    assert worker.playable_moves(folder, cut, 90.0).tolist() == [True, True, False, True]
    assert worker.playable_moves(folder, cut, 120.0).all()
    assert worker.playable_moves(folder, cut, None) is None
    # a vocabulary of its own (the calm one) reads its own checks
    tempos.save_validity(folder, cut.moves, {80.0: np.array([False, True, True, True])})
    (folder / "complete").unlink()
    assert worker.playable_moves(folder, cut, 80.0).tolist() == [False, True, True, True]


def test_a_cut_reads_the_beat_marks_of_its_whole_vocabulary(random_vocabulary, tmp_path):
    feats = random_vocabulary(6)
    moves = np.random.default_rng(0).uniform(-0.5, 0.5, (6, 12, 2))
    whole, folder = tmp_path / "bold", tmp_path / "bold" / "energy-lively"
    bold = _vocabulary(feats, moves)
    bold.save(whole)
    index = np.array([0, 2, 3, 5])
    cut = _vocabulary([feats[i] for i in index], moves[index])
    cut.save(folder)
    store.write_json(folder / "complete", {"energy": "lively", "of": "bold", "index": index.tolist()})
    before = worker.checks_stamp(folder)
    # the job measures the marks after the cut: whole moves 2 and 5 (the cut's 1 and 3) miss the beat at 80-100 BPM
    marks = np.array([0.9, 0.9, 0.1, 0.9, 0.9, 0.2])
    beat_marks.save_marks(whole, moves, bold.own_lags, {80.0: marks, 100.0: marks})
    assert worker.checks_stamp(folder) != before  # the searches that cached the song read them
    # two of the cut's four reach the mark: the best half, as it is
    assert worker.playable_moves(folder, cut, 90.0).tolist() == [True, False, True, False]
    # and with the tempo toppling the cut's move 2, the best half of the three it leaves
    checks = tempos.stored_validity(whole, moves)
    checks[80.0] = np.array([True, True, True, False, True, True])
    tempos.save_validity(whole, moves, checks)
    assert worker.playable_moves(folder, cut, 90.0).tolist() == [True, False, False, True]


def _song_search(random_vocabulary, tmp_path) -> tuple[tuple, Path, Vocabulary]:
    """A six-move calm vocabulary in tmp_path/calm and a song's search over it at 90 BPM (`worker.recommend_moves`'s
    tuple): (search, folder, vocabulary)."""
    vocab = _vocabulary(random_vocabulary(6, seed=1), np.random.default_rng(1).uniform(-0.5, 0.5, (6, 12, 2)))
    folder = tmp_path / "calm"
    vocab.save(folder)
    rng = np.random.default_rng(2)
    analysis = tmp_path / "analysis.json"
    store.write_json(analysis, {"count_melody": rng.random((8, 16)).tolist(), "count_segments": [0] * 4 + [1] * 4,
                                "tempo": 90.0})
    return (str(analysis), str(folder), 8, 0, {}, None, [], "left_to_right"), folder, vocab


def test_a_search_that_loaded_the_song_before_the_checks_reads_them_once_kept(random_vocabulary, tmp_path):
    """The executor's processes cache a song's search; checks the vocabulary job keeps later reach it."""
    search, folder, vocab = _song_search(random_vocabulary, tmp_path)
    moves = vocab.moves
    before = worker.recommend_moves(search)
    assert worker.recommend_moves(search) == before  # cached, and the same
    toppled = max(set(before), key=before.count)  # the job now finds that the song's tempo topples this move
    checks = tempos.stored_validity(folder, moves)
    for bpm in (80.0, 100.0):
        checks[bpm] = np.arange(6) != toppled
    tempos.save_validity(folder, moves, checks)
    after = worker.recommend_moves(search)
    assert toppled not in after and len(after) == len(before)


def test_an_edit_context_made_before_the_checks_reads_them_once_kept(random_vocabulary, tmp_path, monkeypatch):
    feats = random_vocabulary(6, seed=1)
    moves = np.random.default_rng(1).uniform(-0.5, 0.5, (6, 12, 2))
    folder = tmp_path / "calm"
    vocab = _vocabulary(feats, moves)
    vocab.save(folder)
    engine = Engine(Config(), Store(tmp_path / "store"), executor=None)
    analysis = {"count_melody": np.zeros((4, 8)).tolist(), "count_segments": [0, 0, 1, 1], "tempo": 90.0}
    engine.analysis = lambda song_id, path=None: analysis
    engine.vocabulary = lambda name, energy="calm": vocab
    monkeypatch.setattr(worker, "vocabulary_folder", lambda character, options, energy="calm": folder)
    assert engine.context("song", "salamander", 8, 0).allowed.all()  # nothing checked yet
    checks = tempos.stored_validity(folder, moves)
    for bpm in (80.0, 100.0):
        checks[bpm] = np.arange(6) != 2
    tempos.save_validity(folder, moves, checks)
    assert engine.context("song", "salamander", 8, 0).allowed.tolist() == [True, True, False, True, True, True]


def test_a_bold_vocabulary_job_checks_the_calm_vocabulary_it_prepared_on_the_way(random_vocabulary, tmp_path,
                                                                                  monkeypatch):
    """Both vocabularies' searches read checks, so the job keeps them for both (real oracle, one small move)."""
    from service.dance.preparation import Artifacts

    moves = np.zeros((1, worker.characters.load("snake").dof_count, 2))
    moves[0, :, 0], moves[0, :, 1] = 0.05, 1.0  # a small sway, one cycle a beat
    folders = {"calm": tmp_path / "calm", "bold": tmp_path / "bold"}
    for f in folders.values():
        _vocabulary(random_vocabulary(1, d=moves.shape[1]), moves).save(f)
    monkeypatch.setattr(worker, "artifact_folder", lambda ch, dance: folders[dance.exploration.space])
    monkeypatch.setattr(worker, "prepare", lambda ch, dance, progress, checkpoints=None: Artifacts(
        None, None, Vocabulary.load(folders[dance.exploration.space]), False, folders[dance.exploration.space]))
    worker.build_vocabulary("snake", worker.ServiceOptions(), energy="bold")
    for f in folders.values():
        assert set(tempos.stored_validity(f, moves)) == set(tempos.TEMPO_CHECKS)
        assert set(beat_marks.stored_marks(f, moves, np.zeros(1))) == set(beat_marks.MARK_TEMPOS)


def test_the_search_after_a_fall_takes_moves_the_marks_left_out_where_it_may(random_vocabulary, tmp_path):
    """`search_moves`, as a performance's steadying calls it: the count chosen anew may take a move the marks
    left out, the others may not; searched without the marks (the fallback), any count may."""
    search, folder, vocab = _song_search(random_vocabulary, tmp_path)
    moves = vocab.moves
    free = worker.recommend_moves(search)
    liked = max(set(free), key=free.count)  # the move the song's search likes best, now marked off the beat
    marks = np.where(np.arange(6) == liked, 0.1, 0.9)
    beat_marks.save_marks(folder, moves, vocab.own_lags, {80.0: marks, 100.0: marks})
    per_count = np.ones((len(free), 6), dtype=bool)
    assert liked not in worker.recommend_moves(search)
    assert liked not in worker.search_moves(search, per_count, rechosen=None)
    first = free.index(liked)
    rechosen = worker.search_moves(search, per_count, rechosen=first)
    assert rechosen[first] == liked and all(m != liked for i, m in enumerate(rechosen) if i != first)
    assert worker.search_moves(search, per_count, marks=False) == free
