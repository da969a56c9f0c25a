"""Learning from the animator: preferences from edits, the Bradley-Terry re-fit of the term weights with
the defaults as the prior, the learned transition liking, and a scripted animator whose edits the
recommendations follow."""

import numpy as np
import pytest

from service.dance import editing
from service.dance.animator import Animator, edit_until_satisfied
from service.dance.choreography import DEFAULT_WEIGHTS, TERMS
from service.dance.editing import Context
from service.dance.preferences import (
    LOCK_RIVALS,
    Preference,
    Taste,
    fit_taste,
    fit_user_and_project,
    liking_table,
    preferences_from_edit,
)
from service.motion.move_graph import build_move_graph

HIDDEN = {"profile": 0.3, "repetition": 2.0, "energy": 2.0, "variety": 0.5, "transition": 0.0}


@pytest.fixture(scope="module")
def vocabulary(random_vocabulary):
    feats = random_vocabulary(20)
    return feats, build_move_graph(feats, k=5)


def song(vocabulary, seed, counts=24):
    feats, graph = vocabulary
    rng = np.random.default_rng(100 + seed)
    return Context(rng.random((counts, 8)), np.repeat(rng.integers(0, 3, counts // 4), 4), feats, graph)


def energy_preference(gain=1.0):
    return Preference(1, 2, 0, 3, (0.0, 0.0, gain, 0.0), (0.0, 0.0, 0.0, 0.0))


def test_no_preferences_gives_the_prior():
    assert fit_taste([]).weights == DEFAULT_WEIGHTS
    prior = {**DEFAULT_WEIGHTS, "energy": 3.0}
    assert fit_taste([], prior=prior).weights == prior


def test_few_edits_move_the_weights_a_little_and_many_more():
    moved = [fit_taste([energy_preference()] * n).weights["energy"] - 1.0 for n in (1, 5, 50)]
    assert 0 < moved[0] < 0.2 and moved[0] < moved[1] < moved[2]
    untouched = fit_taste([energy_preference()] * 50).weights
    assert all(untouched[k] == pytest.approx(1.0) for k in ("profile", "repetition", "variety"))


def test_a_project_starts_from_its_users_weights():
    user = [energy_preference()] * 20
    project = [Preference(1, 2, 0, 3, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))] * 20
    mine = fit_taste(user).weights
    both = fit_user_and_project(user, project).weights
    assert both["energy"] == pytest.approx(mine["energy"], abs=1e-6)  # the project said nothing of energy
    assert both["profile"] > mine["profile"] > 0.99


def test_a_replacement_prefers_the_new_move_and_its_undo_the_old(vocabulary):
    ctx = song(vocabulary, 0)
    s = editing.start(ctx)
    new = (s.state.moves[5] + 1) % 20
    edited = editing.set_move(s, ctx, s.version, 5, new)
    [p] = preferences_from_edit("set_move", s, edited, ctx)
    assert (p.chosen, p.other, p.previous, p.following) == (new, s.state.moves[5], s.state.moves[4], s.state.moves[6])
    undone = editing.undo(edited, edited.version)
    [q] = preferences_from_edit("undo", edited, undone, ctx)
    assert (q.chosen, q.other) == (p.other, p.chosen)
    assert q.terms_chosen == pytest.approx(p.terms_other)  # the same dance around the count
    # a replacement then its undo reads as a tie: the weights move so that the two moves score nearer alike
    d = np.subtract(p.terms_chosen, p.terms_other)
    w = fit_taste([p, q]).weights
    assert abs(d @ [w[k] for k in TERMS[:4]]) < abs(d.sum())


def test_a_lock_prefers_the_locked_move_over_the_best_alternatives(vocabulary):
    ctx = song(vocabulary, 1)
    s = editing.start(ctx)
    locked = editing.lock(s, ctx, s.version, 3)
    prefs = preferences_from_edit("lock", s, locked, ctx, 3)
    assert len(prefs) == LOCK_RIVALS and all(p.chosen == s.state.moves[3] for p in prefs)
    assert all(p.strength < 1 for p in prefs) and len({p.other for p in prefs}) == LOCK_RIVALS
    assert preferences_from_edit("unlock", locked, editing.unlock(locked, ctx, locked.version, 3), ctx, 3) == []


def test_the_liking_of_a_transition_is_learned_and_shown_in_the_alternatives(vocabulary):
    ctx = song(vocabulary, 2)
    s = editing.start(ctx)
    prev = s.state.moves[3]
    liked = next(m for m in range(20) if m not in (s.state.moves[4], prev))
    edited = editing.set_move(s, ctx, s.version, 4, liked)
    prefs = preferences_from_edit("set_move", s, edited, ctx) * 3
    liking = liking_table(prefs)
    assert liking[("", prev, liked)] > 0 and liking[("", prev, s.state.moves[4])] < 0
    taste = fit_taste(prefs)
    alts = editing.ranked_alternatives(s, ctx, 4, top=20, weights=taste.weights, liking=taste.liking_matrix(20))
    by_move = {a.move: a for a in alts}
    assert by_move[liked].terms["transition"] > 0
    assert all(sum(a.terms.values()) == pytest.approx(a.score) for a in alts)
    assert set(alts[0].terms) == set(TERMS)


def hidden_score(ctx, moves):
    from service.dance.choreography import score_with_tables, weighted

    return score_with_tables(weighted(ctx.tables, HIDDEN), list(moves)).total_score


def test_recommendations_move_in_the_direction_of_a_scripted_animators_edits(vocabulary):
    animator = Animator(HIDDEN, tolerance=0.05)
    prefs, taste = [], Taste()
    for i in range(5):
        edited = edit_until_satisfied(animator, song(vocabulary, i), taste)
        prefs += edited.preferences
        taste = fit_taste(prefs)
    w = taste.weights
    assert w["energy"] > 1.0 and w["repetition"] > 1.0 and w["profile"] < 1.0 and w["variety"] < 1.0
    held_out = [song(vocabulary, 50 + i) for i in range(4)]
    before = [hidden_score(c, editing.start(c).state.moves) for c in held_out]
    after = [hidden_score(c, editing.start(c, w, taste.liking_matrix(20)).state.moves) for c in held_out]
    assert sum(after) > sum(before)
    untaught = sum(edit_until_satisfied(animator, c, Taste()).edits for c in held_out)
    taught = sum(edit_until_satisfied(animator, c, taste).edits for c in held_out)
    assert taught < untaught
