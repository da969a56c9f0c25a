"""Evaluation of a choreography and, when it was danced, its performance: one function for every reader.

`evaluate` measures what the seed claims of a dance: the Beat Alignment Score of the
performed motion, the correlation of the body's per-half-beat speed with the melody line
(the seed's Figure 4.4 claim, measured on the performance), how consistently sections
that segmentation calls alike repeat their moves, the number of distinct moves and the
longest run of one move.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from service.dance.choreography import echo_counts
from service.dance.performance import beat_alignment_score, kinematic_beats


@dataclass(frozen=True)
class Evaluation:
    distinct_moves: int
    longest_repeat: int  # the most consecutive counts danced with one move
    section_consistency: float | None  # share of counts in a repeated section danced as where it first played
    beat_alignment: float | None = None  # of the performed motion; None without a performance
    velocity_melody_correlation: float | None = None  # body speed per half-beat against the melody line

    def to_dict(self) -> dict:
        return asdict(self)


def longest_repeat(moves) -> int:
    """The most consecutive counts that dance the same move (0 for no counts)."""
    best = run = 0
    for i, m in enumerate(moves):
        run = run + 1 if i and m == moves[i - 1] else 1
        best = max(best, run)
    return best


def section_consistency(moves, count_segment) -> float | None:
    """Of the counts that repeat an earlier section (`echo_counts`), the share that dance the echoed count's move.

    None when no section repeats: there is nothing to be consistent with.
    """
    echo = echo_counts(np.asarray(count_segment))
    repeated = np.flatnonzero(echo >= 0)
    if repeated.size == 0:
        return None
    moves = np.asarray(moves)
    return float(np.mean(moves[repeated] == moves[echo[repeated]]))


def velocity_melody_correlation(count_melody, eight_counts, speed_times, body_speed) -> float | None:
    """Pearson correlation of the body's mean speed in each half-beat with the melody line there.

    Each count's span is cut into as many equal half-beats as the melody has samples per
    count; half-beats with no speed sample are left out. None when fewer than three
    half-beats remain or either side is constant.
    """
    melody = np.asarray(count_melody, dtype=float)
    spans = np.asarray(eight_counts, dtype=float)
    times, speed = np.asarray(speed_times, dtype=float), np.asarray(body_speed, dtype=float)
    k = melody.shape[1]
    edges = np.concatenate([np.linspace(a, b, k + 1)[:-1] for a, b in spans[: len(melody)]] + [spans[len(melody) - 1, 1:]])
    which = np.searchsorted(edges, times, side="right") - 1
    inside = (which >= 0) & (which < len(edges) - 1)
    sums = np.bincount(which[inside], weights=speed[inside], minlength=len(edges) - 1)
    seen = np.bincount(which[inside], minlength=len(edges) - 1)
    has = seen > 0
    if has.sum() < 3:
        return None
    v, m = sums[has] / seen[has], melody.ravel()[: len(edges) - 1][has]
    if v.std() < 1e-12 or m.std() < 1e-12:
        return None
    return float(np.corrcoef(v, m)[0, 1])


def evaluate(moves, count_segment, count_melody=None, eight_counts=None, beats=None, speed_times=None,
             body_speed=None, sigma: float = 0.05) -> Evaluation:
    """The choreography's measures, and the performance's where its motion (speed_times, body_speed) is given.

    Parameters
    ----------
    moves, count_segment : one move and one section label per eight-count.
    count_melody : (P, K) the melody line at each count's half-beats (for the velocity correlation).
    eight_counts : (P, 2) each count's start and end in seconds.
    beats : the music's beats in seconds; the Beat Alignment Score judges those within the danced counts.
    speed_times, body_speed : the performance's body speed over time.
    sigma : the Beat Alignment Score's tolerance in seconds.
    """
    moves = [int(m) for m in moves]
    out = Evaluation(len(set(moves)), longest_repeat(moves), section_consistency(moves, count_segment))
    if speed_times is None or body_speed is None or eight_counts is None:
        return out
    spans = np.asarray(eight_counts, dtype=float)
    bas = None
    if beats is not None:
        beats = np.asarray(beats, dtype=float)
        danced = beats[(beats >= spans[0, 0]) & (beats <= spans[-1, 1])]
        bas = beat_alignment_score(danced, kinematic_beats(np.asarray(speed_times), np.asarray(body_speed)), sigma)
    corr = None if count_melody is None else velocity_melody_correlation(count_melody, spans, speed_times, body_speed)
    return Evaluation(out.distinct_moves, out.longest_repeat, out.section_consistency, bas, corr)
