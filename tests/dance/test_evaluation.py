"""The one evaluation of a choreography and its performance: distinct moves, longest repeat, section
consistency, the Beat Alignment Score of the motion and its speed's correlation with the melody."""

import numpy as np
import pytest

from service.dance.evaluation import evaluate, longest_repeat, section_consistency


def test_counts_of_a_choreography():
    assert longest_repeat([1, 1, 2, 2, 2, 1]) == 3 and longest_repeat([]) == 0
    assert section_consistency([1, 2, 1, 3], [0, 0, 0, 0]) is None  # one run: no section repeats
    assert section_consistency([1, 2, 5, 1, 3], [0, 0, 1, 0, 0]) == 0.5  # 3 repeats 0 (kept), 4 repeats 1 (not)
    e = evaluate([1, 2, 5, 1, 3], [0, 0, 1, 0, 0])
    assert (e.distinct_moves, e.longest_repeat, e.beat_alignment) == (4, 1, None)


def test_a_body_that_slows_on_every_beat_and_speeds_with_the_melody():
    spans = np.array([[0.0, 2.0], [2.0, 4.0]])  # two counts of four 0.5 s beats
    beats = np.arange(0.5, 3.51, 0.5)  # the beats inside the motion (its ends are no minima)
    t = np.linspace(0, 4, 4001)
    melody = np.tile(np.linspace(0.1, 1.0, 8), (2, 1))
    loudness = np.interp(t, np.arange(16) * 0.25 + 0.125, melody.ravel())
    speed = loudness * (1.0 - np.cos(2 * np.pi * t / 0.5))  # slowest on each beat, fastest where the melody rises
    e = evaluate([0, 1], [0, 1], melody, spans, beats, t, speed)
    assert e.beat_alignment == pytest.approx(1.0, abs=0.02)
    assert e.velocity_melody_correlation > 0.9
    reversed_body = evaluate([0, 1], [0, 1], melody[:, ::-1], spans, beats, t, speed)
    assert reversed_body.velocity_melody_correlation < 0
