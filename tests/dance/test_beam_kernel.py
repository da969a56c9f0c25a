"""The compiled beam search finds exactly the dance that the beam written with the score's own terms
finds: the same moves and the same total, to the last bit, for any song, vocabulary, lock set, learned
liking, width and seed (property test). The reference below is the plain NumPy beam that the compiled
kernel replaced; it builds every step from `_terms`, so a kernel that drifts from the score fails here."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from service.dance import choreography as ch
from service.motion.move_graph import build_move_graph

PROPERTY = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])


def reference_beam(t, adjacency, locks, beam_width, seed, allowed=None):
    p, q = t.counts, t.moves
    reach, jump = ch._lock_plan(adjacency, locks, p, allowed)
    rank = np.empty(q, dtype=int)
    rank[np.random.default_rng(seed).permutation(q)] = np.arange(q)
    cand = np.arange(q)[None, :]
    paths, total = np.zeros((1, p), dtype=int), np.zeros(1)
    for count in range(p):
        history = np.full((len(total), ch.VARIETY_WINDOW), -1)
        recent = paths[:, max(0, count - ch.VARIETY_WINDOW):count]
        history[:, ch.VARIETY_WINDOW - recent.shape[1]:] = recent
        echo = paths[:, t.echo[count], None] if t.echo[count] >= 0 else np.full((len(total), 1), -1)
        scores = total[:, None] + sum(ch._terms(t, count, history[:, None, :], echo, cand))
        allowed = reach[count] if count == 0 or jump[count] else adjacency[history[:, -1]] & reach[count]
        scores = np.where(allowed, scores, -np.inf).ravel()
        n_keep = min(beam_width, int(np.isfinite(scores).sum()))
        flat = np.arange(scores.size)
        keep = np.lexsort((rank[flat % q], flat // q, -scores))[:n_keep]
        paths = paths[keep // q]
        paths[:, count] = keep % q
        total = scores[keep]
    return paths[0]


@st.composite
def instances(draw):
    counts = draw(st.integers(1, 24))
    moves = draw(st.integers(2, 16))
    seed = draw(st.integers(0, 2 ** 16))
    locks = draw(st.dictionaries(st.integers(0, counts - 1), st.integers(0, moves - 1), max_size=4))
    sections = draw(st.lists(st.integers(0, 2), min_size=counts, max_size=counts))
    return counts, moves, seed, locks, np.array(sections)


@PROPERTY
@given(instance=instances(), beam=st.sampled_from([1, 3, 8, 24]), k=st.integers(1, 4), liked=st.booleans(),
       order=st.sampled_from(ch.ORDERS), masked=st.booleans())
def test_compiled_beam_equals_the_reference(random_vocabulary, instance, beam, k, liked, order, masked):
    counts, moves, seed, locks, sections = instance
    feats = random_vocabulary(moves, seed=seed)
    graph = build_move_graph(feats, k=min(k, moves - 1))
    rng = np.random.default_rng(seed)
    melody = rng.random((counts, 8))
    liking = rng.uniform(-1, 1, (moves, moves)) if liked else None
    allowed = rng.random(moves) < 0.7 if masked else None  # a tempo's playable moves
    kwargs = {"beam_width": beam, "locked": locks, "seed": seed, "liking": liking, "order": order, "allowed": allowed}
    found = ch.choreograph(melody, sections, feats, graph, **kwargs)
    compiled = ch._beam
    try:
        ch._beam = reference_beam
        expected = ch.choreograph(melody, sections, feats, graph, **kwargs)
    finally:
        ch._beam = compiled
    assert found.moves == expected.moves
    assert found.total_score == expected.total_score
    checked = ch._check_allowed(allowed, moves, graph.adjacency(), locks, counts)
    if checked is not None:  # the mask held: every unlocked count dances an allowed move
        assert all(checked[m] or locks.get(i) == m for i, m in enumerate(found.moves))
