"""Steadying: a dance that falls is danced again with the eight-count it fell in chosen anew.

Every move of a vocabulary was judged from rest (`moves.simulate_move`, `energy.judge_move`)
and at the song's tempo (`tempos`), but a dance enters each move from wherever the move
before left the body, so a move that stands alone can still topple it after another one.
Physics is the only judge of that, so the dance is played and, where the body falls, the
choreography is searched again with the counts before the fall locked (the dance up to the
count plays as it did) and the move it fell in forbidden at that count. A fall belongs to
the move that sounds when it comes, and a move sounds from the beat before its count, where
it fades in (`performance.SWITCH_BEATS`): a body that falls there falls into the coming
move. Where the same count is blamed twice running, the move before it, which led the body
in, is chosen anew instead. After `retries` such re-choices the dance that stayed up longest
is kept; a search that cannot choose anything else at the count (every move forbidden there,
or none reachable through the move graph), or a fall in a count the animator locked, ends
the retries.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np

from service.dance.performance import SWITCH_BEATS, Performance, Score

RETRIES = 6  # re-choices of a falling dance's count before the dance that stayed up longest is kept


@dataclass
class Rechoice:
    """One count chosen anew: `move` was danced at `count`, the count blamed for the fall at `fall_time` (s):
    the one the body fell in, or the one before it that led the body in."""

    count: int
    move: int
    fall_time: float
    fall_reason: str

    def to_dict(self) -> dict:
        """JSON-ready plain data."""
        return asdict(self)


def sounding_starts(score: Score, lead: float = 0.0) -> np.ndarray:
    """(P,) song seconds from which each count's move sounds: `SWITCH_BEATS` before its count's first beat, where
    it fades in, less the clock's `lead` (the clock plays that far ahead of the song); the first count's is -inf."""
    beats = np.asarray(score.beats, dtype=float)
    fade_in = np.asarray(score.count_beats, dtype=float)[:, 0] - SWITCH_BEATS
    starts = np.interp(fade_in, np.arange(len(beats)), beats) - lead
    starts[0] = -np.inf
    return starts


def blamed_count(starts: np.ndarray, time: float) -> int:
    """The count whose move sounded when the body fell at `time` (s): the last one begun by then (`starts`, from
    `sounding_starts`), the first one for a fall before any."""
    return int(np.clip(np.searchsorted(np.asarray(starts, dtype=float), time, side="right") - 1, 0, len(starts) - 1))


def steady(moves, play: Callable[[list[int], bool], Performance], starts: np.ndarray,
           rechoose: Callable[[dict[int, int], np.ndarray], list[int]] | None, move_count: int,
           retries: int = RETRIES, fixed=()) -> tuple[list[int], Performance, list[Rechoice]]:
    """Dance `moves`, and while the body falls and retries remain, choose the count it fell in again.

    Parameters
    ----------
    moves : sequence of int
        One move per eight-count: the choreography as searched.
    play : callable
        play(moves, until_fall) performs them in physics; with `until_fall` it may stop at the
        first fall (only the fall's time and reason are read from such a performance).
    starts : (P,) array
        The song second from which each count's move sounds (`sounding_starts`).
    rechoose : callable or None
        rechoose(locked, allowed) searches the choreography again: `locked` maps each count
        before the fall to its move, `allowed` (P, Q) bool the moves each count may take. None
        (or `retries` 0) dances `moves` as they are.
    move_count : int
        Q, the moves of the vocabulary.
    retries : int
        The most counts chosen anew.
    fixed : collection of int
        Counts whose move is never chosen anew (the animator's locks): a fall blamed on one
        ends the retries. `rechoose` is expected to keep them.

    Returns
    -------
    moves, Performance, list of Rechoice
        The dance that stayed up longest (the first when none fell later than it), its whole
        performance, and each count chosen anew in order (empty when the first dance held).
    """
    if retries < 0:
        raise ValueError(f"retries must be 0 or more, got {retries}")
    current = [int(m) for m in moves]
    if rechoose is None or retries == 0:
        return current, play(current, False), []
    allowed = np.ones((len(current), move_count), dtype=bool)
    tried: list[tuple[list[int], Performance, list[Rechoice]]] = []
    rechoices: list[Rechoice] = []
    while True:
        perf = play(current, True)
        tried.append((current, perf, list(rechoices)))
        if not perf.fell or len(rechoices) == retries:
            break
        count = blamed_count(starts, perf.fall_time)
        if rechoices and rechoices[-1].count == count and count > 0:
            count -= 1  # choosing this count again did not keep the body up: the move before led it in
        if count in fixed:
            break
        rechoices.append(Rechoice(count, current[count], float(perf.fall_time), perf.fall_reason))
        allowed[count, current[count]] = False
        if not allowed[count].any():
            break
        chosen = [int(m) for m in rechoose({i: current[i] for i in range(count)}, allowed.copy())]
        if chosen[count] == current[count]:
            break  # the search could not choose otherwise here
        current = chosen
    best, perf, made = max(tried, key=lambda t: np.inf if not t[1].fell else t[1].fall_time)
    if perf.fell:
        perf = play(best, False)  # the whole song, fallen body and all, for the clip
    return best, perf, made
