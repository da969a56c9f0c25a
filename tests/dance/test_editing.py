"""The editing session on its own: versions, set move, locks, re-recommend, alternatives, undo and redo."""

import numpy as np
import pytest

from service.dance import editing
from service.dance.editing import Context, EditError, LockConflict, NothingToUndo, Session, StaleVersion
from service.motion.move_graph import build_move_graph


@pytest.fixture(scope="module")
def ctx(random_vocabulary):
    rng = np.random.default_rng(0)
    feats = random_vocabulary(12)
    return Context(rng.random((6, 8)), np.array([0, 0, 1, 1, 0, 0]), feats, build_move_graph(feats, k=3))


def test_start_is_version_one_with_a_move_per_count(ctx):
    s = editing.start(ctx)
    assert s.version == 1 and len(s.state.moves) == 6 and s.state.locked == () and not s.undo


def test_set_move_raises_the_version_and_refuses_a_stale_one(ctx):
    s = editing.start(ctx)
    new_move = (s.state.moves[2] + 1) % 12
    t = editing.set_move(s, ctx, 1, 2, new_move)
    assert t.version == 2 and t.state.moves[2] == new_move and t.undo == (s.state,)
    with pytest.raises(StaleVersion, match="version 1 but the choreography is at version 2"):
        editing.set_move(t, ctx, 1, 3, 0)


@pytest.mark.parametrize("count, move", [(6, 0), (-1, 0), (0, 12), (0, -1), (True, 0)])
def test_set_move_checks_ranges(ctx, count, move):
    with pytest.raises(EditError, match="out of range"):
        editing.set_move(editing.start(ctx), ctx, 1, count, move)


def test_locks_keep_their_move_through_rerecommend_and_refuse_edits(ctx):
    s = editing.start(ctx)
    s = editing.set_move(s, ctx, 1, 3, 7)
    s = editing.lock(s, ctx, 2, 3)
    assert s.state.locked == (3,)
    with pytest.raises(LockConflict, match="locked"):
        editing.set_move(s, ctx, 3, 3, 1)
    with pytest.raises(LockConflict, match="already locked"):
        editing.lock(s, ctx, 3, 3)
    s = editing.rerecommend(s, ctx, 3)
    assert s.state.moves[3] == 7 and s.version == 4
    s = editing.unlock(s, ctx, 4, 3)
    with pytest.raises(LockConflict, match="not locked"):
        editing.unlock(s, ctx, 5, 3)


def test_undo_and_redo_walk_the_history_and_are_edits_themselves(ctx):
    s0 = editing.start(ctx)
    with pytest.raises(NothingToUndo):
        editing.undo(s0, 1)
    s1 = editing.set_move(s0, ctx, 1, 0, (s0.state.moves[0] + 1) % 12)
    s2 = editing.undo(s1, 2)
    assert s2.state == s0.state and s2.version == 3
    s3 = editing.redo(s2, 3)
    assert s3.state == s1.state and s3.version == 4
    with pytest.raises(NothingToUndo):
        editing.redo(s3, 4)
    s4 = editing.set_move(editing.undo(s3, 4), ctx, 5, 1, 0)
    assert s4.redo == ()


def test_a_steadied_dance_is_an_edit_that_keeps_the_locks_and_undoes(ctx):
    s = editing.lock(editing.start(ctx), ctx, 1, 2)
    danced = list(s.state.moves)
    danced[4] = (danced[4] + 1) % 12
    t = editing.steadied(s, 2, danced)
    assert t.version == 3 and list(t.state.moves) == danced and t.state.locked == (2,)
    assert editing.undo(t, 3).state == s.state
    with pytest.raises(StaleVersion):
        editing.steadied(t, 2, danced)
    danced[2] = (danced[2] + 1) % 12
    with pytest.raises(RuntimeError, match="locked moves"):
        editing.steadied(t, 3, danced)


def test_alternatives_are_ranked_with_terms_that_sum_to_the_score(ctx):
    s = editing.start(ctx)
    alts = editing.ranked_alternatives(s, ctx, 2, top=4)
    assert 1 <= len(alts) <= 4
    assert [a.score for a in alts] == sorted((a.score for a in alts), reverse=True)
    for a in alts:
        assert sum(a.terms.values()) == pytest.approx(a.score)
        assert a.move != s.state.moves[2]
    with pytest.raises(EditError):
        editing.ranked_alternatives(s, ctx, 99)


def test_session_round_trips_through_a_dict(ctx):
    s = editing.lock(editing.set_move(editing.start(ctx), ctx, 1, 0, 3), ctx, 2, 0)
    assert Session.from_dict(s.to_dict()) == s
    assert editing.scored(s, ctx).moves == list(s.state.moves)


def test_the_cached_score_equals_score_choreography(ctx):
    from service.dance.choreography import score_choreography

    s = editing.set_move(editing.start(ctx), ctx, 1, 0, 5)
    assert editing.scored(s, ctx).to_dict() == score_choreography(list(s.state.moves), ctx.count_melody,
                                                                  ctx.count_segment, ctx.features).to_dict()


def test_locks_survive_a_new_grid_only_where_their_count_still_starts():
    old = np.array([[0.0, 2.0], [2.0, 4.0], [4.0, 6.0]])
    doubled = np.array([[0.0, 1.0], [1.0, 2.0], [2.0, 3.0], [3.0, 4.0], [4.0, 5.0]])
    assert editing.carried_locks(old, doubled, (7, 8, 9), (0, 2)) == {0: 7, 4: 9}
    late = old + 0.9  # every count now starts most of a beat later: nothing is the same count
    assert editing.carried_locks(old, late, (7, 8, 9), (0, 1)) == {}
    assert editing.carried_locks(old, np.zeros((0, 2)), (7, 8, 9), (0,)) == {}


def test_regrid_raises_the_version_and_clears_the_history():
    s = editing.Session(3, editing.State((1, 2), (0,)), undo=(editing.State((0, 2)),))
    new = editing.regrid(s, 3, [5, 6, 7], {2: 7})
    assert new.version == 4 and new.state == editing.State((5, 6, 7), (2,)) and not new.undo and not new.redo
    with pytest.raises(editing.StaleVersion):
        editing.regrid(s, 2, [5], {})
