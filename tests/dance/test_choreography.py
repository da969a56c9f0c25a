import itertools
import json
from dataclasses import replace

import numpy as np
import pytest

from service.dance.choreography import (
    VARIETY_WINDOW,
    Choreography,
    alternatives,
    choreograph,
    choreograph_song,
    count_profiles,
    echo_counts,
    score_choreography,
    tier_push,
)
from service.motion.move_graph import MoveFeatures, MoveGraph, build_move_graph


def random_song(p=24, seed=0, labels=(0, 0, 0, 1, 1, 2, 2, 0, 0, 0, 1, 1)):
    rng = np.random.default_rng(seed)
    melody = np.clip(0.5 + 0.3 * np.sin(np.arange(p * 8) / 15.0).reshape(p, 8) + 0.1 * rng.standard_normal((p, 8)), 0, 1)
    segment = np.resize(np.repeat(labels, 2), p)
    return melody, segment


def chain_graph(q):
    """Moves 0 - 1 - ... - q-1, each joined to the next."""
    return MoveGraph(q, [np.array(sorted({max(i - 1, 0), i, min(i + 1, q - 1)})) for i in range(q)])


def ladder_vocabulary(q, d=12):
    """Moves alike but for energy and space, which grow with the index."""
    flat = np.ones(32)
    return [MoveFeatures(flat * (1 + i), 1.0 + i, 0.1 * (1 + i), 0.0, "still", np.ones(d, bool)) for i in range(q)]


def test_energy_follows_a_melody_that_rises_then_falls():
    feats = ladder_vocabulary(40)
    graph = build_move_graph(feats, k=3)
    levels = np.r_[np.linspace(0.1, 0.9, 6), np.linspace(0.75, 0.1, 5)]
    melody = np.repeat(levels[:, None], 8, axis=1)
    c = choreograph(melody, np.arange(len(levels)), feats, graph)
    energy = np.array([feats[m].energy for m in c.moves])
    assert np.all(np.diff(energy[:6]) > 0)
    assert np.all(np.diff(energy[5:]) < 0)
    assert energy[5] == energy.max()


def test_level_melody_keeps_a_similar_move():
    feats = ladder_vocabulary(20)
    graph = build_move_graph(feats)
    c = choreograph(np.full((6, 8), 0.5), np.arange(6), feats, graph, weights={"variety": 0.0})
    assert len(set(c.moves)) == 1
    assert abs(feats[c.moves[0]].energy / 20 - 0.5) <= 0.05  # the first count matches energy to the melody's level


def test_variety_moves_on_from_a_move_no_repeated_section_asks_for(random_vocabulary):
    feats = random_vocabulary(30)
    graph = build_move_graph(feats)
    melody = np.full((8, 8), 0.5)
    held = choreograph(melody, np.arange(8), feats, graph, weights={"variety": 0.0})
    varied = choreograph(melody, np.arange(8), feats, graph)
    assert len(set(held.moves)) == 1
    assert all(a != b for a, b in zip(varied.moves, varied.moves[1:]))
    adjacency = graph.adjacency()
    assert all(adjacency[a, b] for a, b in zip(varied.moves, varied.moves[1:]))
    assert all(ch.terms["variety"] == 0.0 for ch in varied.choices)


def test_variety_does_not_swing_between_two_alike_moves():
    """A cost on the previous move alone let the search alternate A B A B; a move danced within the window costs too."""
    d = 12
    flat = np.ones(32)
    feats = [MoveFeatures(flat, 5.0 + 0.02 * i, 0.1, 0.0, "still", np.ones(d, bool)) for i in range(8)]
    full = MoveGraph(8, [np.arange(8)] * 8)
    melody = np.full((12, 8), 0.5)
    c = choreograph(melody, np.arange(12), feats, full)
    for k in range(len(c.moves) - VARIETY_WINDOW + 1):
        assert len(set(c.moves[k:k + VARIETY_WINDOW])) == VARIETY_WINDOW, c.moves
    assert all(ch.terms["variety"] == 0.0 for ch in c.choices)
    swing = [0, 1] * 6
    assert score_choreography(swing, melody, np.arange(12), feats).choices[2].terms["variety"] < 0


def test_a_moves_profile_is_its_second_half_as_danced():
    """The first half of a validation run is the start-up from rest; only the move as danced is matched to the melody."""
    steady = 1 + np.abs(np.sin(np.linspace(0, 4 * np.pi, 16)))
    starts = [np.linspace(0, 1, 16), np.linspace(1, 0, 16), np.zeros(16)]
    feats = [MoveFeatures(np.r_[s, steady], 1.0, 0.1, 0.0, "still", np.ones(4, bool)) for s in starts]
    other = MoveFeatures(np.r_[starts[0], steady[::-1] ** 2], 1.0, 0.1, 0.0, "still", np.ones(4, bool))
    rows = count_profiles(feats + [other], 8)
    assert np.allclose(rows[0], rows[1]) and np.allclose(rows[0], rows[2])
    assert not np.allclose(rows[0], rows[3])


def test_profile_term_prefers_a_move_that_rises_with_the_melody():
    rising, falling = np.linspace(1, 2, 32), np.linspace(2, 1, 32)
    feats = [MoveFeatures(p, 1.5, 0.1, 0.0, "still", np.ones(4, bool)) for p in (falling, rising)]
    full = MoveGraph(2, [np.array([0, 1])] * 2)
    melody = np.tile(np.linspace(0.2, 0.8, 8), (5, 1))
    c = choreograph(melody, np.arange(5), feats, full)
    assert c.moves == [1] * 5
    assert all(ch.terms["profile"] == pytest.approx(1.0) for ch in c.choices)
    c = choreograph(melody[:, ::-1], np.arange(5), feats, full)
    assert c.moves == [0] * 5


def test_echo_counts_map_repeated_sections_place_by_place():
    np.testing.assert_array_equal(echo_counts([0, 0, 0, 1, 1, 0, 0, 0, 0, 1]),
                                  [-1, -1, -1, -1, -1, 0, 1, 2, 0, 3])


def test_repeated_sections_repeat_their_moves(random_vocabulary):
    feats = random_vocabulary(30)
    graph = build_move_graph(feats)
    melody, _ = random_song(12, seed=3)
    melody[6:9] = melody[0:3]  # the chorus comes back
    segment = np.array([0, 0, 0, 1, 1, 1, 0, 0, 0, 2, 2, 2])
    c = choreograph(melody, segment, feats, graph)
    assert c.moves[6:9] == c.moves[0:3]
    assert all(ch.terms["repetition"] == 1.0 for ch in c.choices[6:9])
    assert all(ch.terms["repetition"] == 0.0 for ch in c.choices[:6] + c.choices[9:])
    unrewarded = choreograph(melody, segment, feats, graph, weights={"repetition": 0.0})
    assert all(ch.terms["repetition"] == 0.0 for ch in unrewarded.choices)


def test_locks_are_honoured_and_transitions_stay_in_the_graph(random_vocabulary):
    feats = random_vocabulary(40)
    graph = build_move_graph(feats, k=2)
    adjacency = graph.adjacency()
    melody, segment = random_song()
    free = choreograph(melody, segment, feats, graph)
    locked = {3: (free.moves[3] + 7) % 40, 10: (free.moves[10] + 13) % 40, 23: 0}
    c = choreograph(melody, segment, feats, graph, locked=locked)
    assert all(c.moves[i] == m for i, m in locked.items())
    assert all(adjacency[a, b] for a, b in zip(c.moves, c.moves[1:]))


def test_re_asking_changes_only_the_unlocked_count(random_vocabulary):
    feats = random_vocabulary(40)
    graph = build_move_graph(feats)
    melody, segment = random_song()
    first = choreograph(melody, segment, feats, graph)
    keep = {i: m for i, m in enumerate(first.moves) if i != 7}
    keep[6] = int(graph.neighbours[first.moves[5]][-1])  # the animator changed count 6
    again = choreograph(melody, segment, feats, graph, locked=keep)
    assert all(again.moves[i] == m for i, m in keep.items())
    best = alternatives(7, again, melody, segment, feats, graph, include_current=True)[0]
    assert again.moves[7] == best.move


def test_a_lock_out_of_reach_forces_one_jump():
    feats = ladder_vocabulary(10)
    graph = chain_graph(10)
    melody = np.full((6, 8), 0.5)
    c = choreograph(melody, np.arange(6), feats, graph, locked={0: 0, 5: 9})
    assert c.moves[0] == 0 and c.moves[5] == 9
    steps = np.abs(np.diff(c.moves))
    assert (steps > 1).sum() == 1
    c = choreograph(melody, np.arange(6), feats, graph, locked={2: 0, 3: 9})  # adjacent locks, not neighbours
    assert c.moves[2:4] == [0, 9]
    assert (np.abs(np.diff(c.moves)) > 1).sum() == 1


def test_a_lock_within_reach_is_approached_through_the_graph():
    feats = ladder_vocabulary(10)
    c = choreograph(np.full((12, 8), 0.1), np.arange(12), feats, chain_graph(10), locked={11: 9})
    assert c.moves[11] == 9
    assert np.all(np.abs(np.diff(c.moves)) <= 1)


def test_scores_add_up(random_vocabulary):
    feats = random_vocabulary(25)
    melody, segment = random_song()
    c = choreograph(melody, segment, feats, build_move_graph(feats))
    for ch in c.choices:
        assert ch.score == pytest.approx(sum(ch.terms.values()))
        assert set(ch.terms) == {"profile", "repetition", "energy", "variety", "transition"}
    assert c.total_score == pytest.approx(sum(ch.score for ch in c.choices))
    rescored = score_choreography(c.moves, melody, segment, feats)
    assert rescored.total_score == pytest.approx(c.total_score)
    d = json.loads(json.dumps(c.to_dict()))
    assert d["moves"] == c.moves and len(d["choices"]) == len(c.moves)


def test_weights_scale_the_terms(random_vocabulary):
    feats = random_vocabulary(25)
    melody, segment = random_song()
    moves = choreograph(melody, segment, feats, build_move_graph(feats)).moves
    plain = score_choreography(moves, melody, segment, feats)
    heavy = score_choreography(moves, melody, segment, feats, weights={"profile": 2.0, "repetition": 0.0})
    for a, b in zip(plain.choices, heavy.choices):
        assert b.terms["profile"] == pytest.approx(2 * a.terms["profile"])
        assert b.terms["repetition"] == 0.0
        assert b.terms["energy"] == pytest.approx(a.terms["energy"])
    with pytest.raises(ValueError, match="weights"):
        score_choreography(moves, melody, segment, feats, weights={"speed": 1.0})


def test_alternatives_are_ranked_and_predict_the_new_total(random_vocabulary):
    feats = random_vocabulary(40)
    graph = build_move_graph(feats)
    adjacency = graph.adjacency()
    melody, segment = random_song()
    c = choreograph(melody, segment, feats, graph)
    for count in (0, 4, 12, len(c.moves) - 1):
        alts = alternatives(count, c, melody, segment, feats, graph, top=5)
        assert 0 < len(alts) <= 5
        scores = [a.score for a in alts]
        assert scores == sorted(scores, reverse=True)
        assert c.moves[count] not in [a.move for a in alts]
        current = alternatives(count, c, melody, segment, feats, graph, top=100, include_current=True)
        now = next(a for a in current if a.move == c.moves[count])
        for a in alts:
            assert a.score == pytest.approx(sum(a.terms.values()))
            if count > 0:
                assert adjacency[c.moves[count - 1], a.move]
            swapped = list(c.moves)
            swapped[count] = a.move
            total = score_choreography(swapped, melody, segment, feats).total_score
            assert total == pytest.approx(c.total_score + a.score - now.score)


def greedy(melody, segment, feats, graph):
    moves = []
    for count in range(len(melody)):
        pool = range(len(feats)) if count == 0 else graph.neighbours[moves[-1]]
        scored = [(score_choreography(moves + [int(m)], melody[: count + 1], segment[: count + 1], feats).total_score, int(m))
                  for m in pool]
        moves.append(max(scored, key=lambda s: s[0])[1])
    return moves


def test_beam_width_one_is_greedy(random_vocabulary):
    feats = random_vocabulary(30)
    graph = build_move_graph(feats)
    melody, segment = random_song(16)
    assert choreograph(melody, segment, feats, graph, beam_width=1).moves == greedy(melody, segment, feats, graph)


def test_a_beam_as_wide_as_every_path_finds_the_best_dance(random_vocabulary):
    feats = random_vocabulary(4, seed=5)
    graph = MoveGraph(4, [np.array([0, 1, 2]), np.array([0, 1, 3]), np.array([0, 2]), np.array([1, 3])])
    melody, _ = random_song(5, seed=5)
    segment = np.array([0, 1, 0, 1, 2])
    adjacency = graph.adjacency()
    best = max((score_choreography(list(path), melody, segment, feats).total_score, list(path))
               for path in itertools.product(range(4), repeat=5)
               if all(adjacency[a, b] for a, b in zip(path, path[1:])))
    c = choreograph(melody, segment, feats, graph, beam_width=4 ** 5)
    assert c.total_score == pytest.approx(best[0])
    assert c.moves == best[1]
    assert choreograph(melody, segment, feats, graph, beam_width=8).total_score <= best[0] + 1e-9


def test_deterministic_and_the_seed_only_breaks_ties(random_vocabulary):
    feats = random_vocabulary(30)
    graph = build_move_graph(feats)
    melody, segment = random_song()
    a = choreograph(melody, segment, feats, graph, seed=3)
    b = choreograph(melody, segment, feats, graph, seed=3)
    assert a.to_dict() == b.to_dict()
    assert choreograph(melody, segment, feats, graph, seed=4).moves == a.moves  # no ties here
    twins = [feats[0]] * 6
    full = MoveGraph(6, [np.arange(6)] * 6)
    picks = {tuple(choreograph(melody, segment, twins, full, seed=s).moves) for s in range(10)}
    assert len(picks) > 1
    assert choreograph(melody, segment, twins, full, seed=2).moves == choreograph(melody, segment, twins, full, seed=2).moves


def test_convenience_takes_a_music_analysis(random_vocabulary):
    feats = random_vocabulary(10)
    graph = build_move_graph(feats)
    melody, segment = random_song()

    class Music:
        def count_melody(self):
            return melody

        def count_segment(self):
            return segment

    assert choreograph_song(Music(), feats, graph).moves == choreograph(melody, segment, feats, graph).moves


def test_single_count_and_single_move(random_vocabulary):
    feats = random_vocabulary(1)
    graph = build_move_graph(feats)
    c = choreograph(np.full((1, 8), 0.3), [0], feats, graph)
    assert isinstance(c, Choreography) and c.moves == [0]
    assert alternatives(0, c, np.full((1, 8), 0.3), [0], feats, graph) == []


def test_bad_inputs_are_rejected_with_clear_messages(random_vocabulary):
    feats = random_vocabulary(10)
    graph = build_move_graph(feats)
    melody, segment = random_song(6)
    with pytest.raises(ValueError, match="vocabulary is empty"):
        choreograph(melody, segment, [], graph)
    with pytest.raises(ValueError, match="count_segment must be \\(6,\\)"):
        choreograph(melody, segment[:-1], feats, graph)
    with pytest.raises(ValueError, match="count_melody must be \\(P, 8\\)"):
        choreograph(melody.ravel(), segment, feats, graph)
    with pytest.raises(ValueError, match="count_melody must be"):
        choreograph(np.zeros((0, 8)), [], feats, graph)
    with pytest.raises(ValueError, match="non-finite"):
        choreograph(np.where(melody > 0.5, np.nan, melody), segment, feats, graph)
    with pytest.raises(ValueError, match="integer section labels"):
        choreograph(melody, segment + 0.5, feats, graph)
    with pytest.raises(ValueError, match="graph has 9 moves but the vocabulary has 10"):
        choreograph(melody, segment, feats, build_move_graph(feats[:9]))
    with pytest.raises(ValueError, match="locked count 6 is out of range: the song has 6"):
        choreograph(melody, segment, feats, graph, locked={6: 0})
    with pytest.raises(ValueError, match="locked count -1 is out of range"):
        choreograph(melody, segment, feats, graph, locked={-1: 0})
    with pytest.raises(ValueError, match="locked move 10 at count 2 is out of range: the vocabulary has 10"):
        choreograph(melody, segment, feats, graph, locked={2: 10})
    broken = feats[:9] + [MoveFeatures(np.full(32, np.nan), 1.0, 0.1, 0.0, "still", feats[0].active_dofs)]
    with pytest.raises(ValueError, match="move 9 has empty or non-finite features"):
        choreograph(melody, segment, broken, graph)
    with pytest.raises(ValueError, match="beam_width"):
        choreograph(melody, segment, feats, graph, beam_width=0)
    c = choreograph(melody, segment, feats, graph)
    with pytest.raises(ValueError, match="count_index 6 is out of range"):
        alternatives(6, c, melody, segment, feats, graph)
    with pytest.raises(ValueError, match="6 moves for 5 eight-counts|5 moves|has 6 counts but the melody has 5"):
        alternatives(0, c, melody[:5], segment[:5], feats, graph)
    with pytest.raises(ValueError, match="outside the vocabulary"):
        score_choreography([0, 1, 2, 3, 4, 99], melody, segment, feats)


def quiet_then_loud(p=16, seed=3):
    """A melody whose first half is quiet and second half loud, with a little noise within each count."""
    rng = np.random.default_rng(seed)
    level = np.where(np.arange(p) < p // 2, 0.15, 0.85)
    return np.clip(level[:, None] + 0.05 * rng.standard_normal((p, 8)), 0, 1), np.repeat([0, 1], p // 2)


def test_the_bold_tier_goes_to_the_loud_counts(random_vocabulary):
    calm = random_vocabulary(24, seed=4)
    tiers = ["bold" if i % 4 == 0 else "lively" if i % 4 == 1 else "calm" for i in range(24)]
    tiered = [replace(f, tier=t) for f, t in zip(calm, tiers)]
    graph = build_move_graph(calm)
    melody, segment = quiet_then_loud()
    moves = choreograph(melody, segment, tiered, graph).moves
    rank = np.array([("calm", "lively", "bold").index(tiers[m]) for m in moves])
    assert rank[8:].mean() > rank[:8].mean() + 0.5  # the loud half dances bolder
    assert sum(tiers[m] == "bold" for m in moves[:8]) == 0  # and no bold move where it is quiet
    # without the tiers (or with every move calm) the same moves dance as before the tier term existed
    untiered = choreograph(melody, segment, calm, graph)
    assert untiered.moves != moves
    assert untiered.choices[0].terms == choreograph(melody, segment, [replace(f, tier="calm") for f in tiered],
                                                   graph).choices[0].terms


def test_tier_push_rewards_the_matching_tier_and_is_zero_for_calm_moves(random_vocabulary):
    feats = [replace(f, tier=t) for f, t in zip(random_vocabulary(3), ("calm", "lively", "bold"))]
    push = tier_push(np.array([0.0, 0.5, 1.0]), feats)
    assert np.all(push[:, 0] == 0)  # calm moves gain nothing anywhere
    assert push[0, 2] < push[0, 1] < 0  # the quietest count pushes bold moves away, the boldest most
    assert push[2, 2] > push[2, 1] > 0  # the loudest count asks for them, the boldest most
    assert np.argmax(push[1]) == 1  # a middling count prefers the middling tier
    assert np.all(tier_push(np.array([0.2, 0.9]), random_vocabulary(3)) == 0)


def test_a_features_tier_is_kept_through_save_and_a_calm_one_adds_nothing(random_vocabulary):
    calm = random_vocabulary(1)[0]
    assert "tier" not in calm.to_dict()
    bold = replace(calm, tier="bold")
    assert MoveFeatures.from_dict(json.loads(json.dumps(bold.to_dict()))).tier == "bold"
    with pytest.raises(ValueError, match="tier must be one of"):
        replace(calm, tier="wild")


def test_allowed_moves_limit_the_search_and_its_alternatives_but_not_a_lock(random_vocabulary):
    """A tempo leaves some moves out (`tempos.playable`): the beam never dances them unasked, the path
    stays in the graph through allowed moves, and the animator's lock on one still holds."""
    feats = random_vocabulary(40)
    graph = build_move_graph(feats, k=3)
    adjacency = graph.adjacency()
    melody, segment = random_song()
    free = choreograph(melody, segment, feats, graph)
    allowed = np.ones(40, dtype=bool)
    allowed[list(set(free.moves))[:5]] = False  # moves the free dance chose
    c = choreograph(melody, segment, feats, graph, allowed=allowed)
    assert all(allowed[m] for m in c.moves) and c.moves != free.moves
    assert all(adjacency[a, b] for a, b in zip(c.moves, c.moves[1:]))
    banned = int(np.flatnonzero(~allowed)[0])
    locked = choreograph(melody, segment, feats, graph, allowed=allowed, locked={5: banned})
    assert locked.moves[5] == banned and all(allowed[m] for i, m in enumerate(locked.moves) if i != 5)
    for order in ("left_to_right", "highlights_first"):
        assert all(allowed[m] for m in choreograph(melody, segment, feats, graph, allowed=allowed, order=order).moves)
    alts = alternatives(7, c, melody, segment, feats, graph, top=40, allowed=allowed)
    assert alts and all(allowed[a.move] for a in alts)
    # nothing allowed cannot fill the song: the search goes on as if every move were allowed
    none = choreograph(melody, segment, feats, graph, allowed=np.zeros(40, dtype=bool))
    assert none.moves == free.moves
    with pytest.raises(ValueError, match="one flag per move"):
        choreograph(melody, segment, feats, graph, allowed=np.ones(3, dtype=bool))


def test_allowed_moves_that_dead_end_in_the_graph_are_not_taken():
    """On a chain 0-1-...-9 with move 5 left out, moves 6-9 cannot reach 0-4 and back: a dance that
    starts among them must stay there, and the beam never walks into the gap."""
    feats = ladder_vocabulary(10)
    graph = chain_graph(10)
    allowed = np.ones(10, dtype=bool)
    allowed[5] = False
    for melody in (np.full((8, 8), 0.9), np.full((8, 8), 0.1), np.linspace(0, 1, 64).reshape(8, 8)):
        c = choreograph(melody, np.arange(8), feats, graph, allowed=allowed)
        assert 5 not in c.moves
        assert np.all(np.abs(np.diff(c.moves)) <= 1)
