"""An energy's cut of the bold vocabulary reads the tempo checks of the vocabulary it was cut from."""

import numpy as np

from service import store
from service.dance import tempos
from service.dance.vocabulary import Vocabulary
from service.motion.move_graph import build_move_graph
from service.server import worker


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
    tempos._save_validity(whole, moves, checks)
    assert worker.playable_moves(folder, cut, 90.0).tolist() == [True, True, False, True]
    assert worker.playable_moves(folder, cut, 120.0).all()
    assert worker.playable_moves(folder, cut, None) is None
    # a vocabulary of its own (the calm one) reads its own checks
    tempos._save_validity(folder, cut.moves, {80.0: np.array([False, True, True, True])})
    (folder / "complete").unlink()
    assert worker.playable_moves(folder, cut, 80.0).tolist() == [False, True, True, True]
