"""Both search orders, left to right and highlights first, keep every locked count for any set of locks
(property tests over random songs, vocabularies and lock sets), and highlights first places its
highlights where the melody peaks."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from service.dance.choreography import ORDERS, choreograph, echo_counts, highlight_counts
from service.motion.move_graph import build_move_graph

PROPERTY = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])


@st.composite
def instances(draw):
    counts = draw(st.integers(1, 20))
    moves = draw(st.integers(2, 12))
    seed = draw(st.integers(0, 2 ** 16))
    locks = draw(st.dictionaries(st.integers(0, counts - 1), st.integers(0, moves - 1), max_size=counts))
    sections = draw(st.lists(st.integers(0, 2), min_size=counts, max_size=counts))
    return counts, moves, seed, locks, np.array(sections)


@pytest.mark.parametrize("order", ORDERS)
@PROPERTY
@given(instance=instances(), beam=st.sampled_from([1, 2, 8]), k=st.integers(1, 4))
def test_locks_are_always_honoured(random_vocabulary, order, instance, beam, k):
    counts, moves, seed, locks, sections = instance
    feats = random_vocabulary(moves, seed=seed)
    graph = build_move_graph(feats, k=min(k, moves - 1))
    melody = np.random.default_rng(seed).random((counts, 8))
    c = choreograph(melody, sections, feats, graph, beam_width=beam, locked=locks, seed=seed, order=order)
    assert len(c.moves) == counts
    assert all(c.moves[count] == move for count, move in locks.items())


def test_highlights_are_the_peaks_of_new_sections(random_vocabulary):
    level = np.array([0.1, 0.9, 0.2, 0.3, 0.8, 0.1, 0.5, 0.4])
    assert highlight_counts(level, np.full(8, -1), spacing=4) == [1, 4]
    echo = echo_counts(np.array([0, 0, 1, 1, 0, 0, 2, 2]))  # counts 4 and 5 repeat 0 and 1
    assert highlight_counts(level, echo, spacing=4) == [1, 6]


def test_highlights_first_puts_the_best_fitting_move_on_a_peak(random_vocabulary):
    feats = random_vocabulary(10, seed=3)
    graph = build_move_graph(feats, k=9)  # every move neighbours every other: nothing constrains the peak
    rng = np.random.default_rng(3)
    melody = rng.random((8, 8))
    melody[2] += 2.0  # the strongest peak of the first eight counts
    c = choreograph(melody, np.arange(8), feats, graph, order="highlights_first")
    assert c.choices[2].terms["profile"] == pytest.approx(max(
        choreograph(melody, np.arange(8), feats, graph, locked={2: m}).choices[2].terms["profile"]
        for m in range(10)))
