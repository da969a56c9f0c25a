"""Which moves mark the beat at a song's tempo: each move's Beat Alignment Score in practice, per checked tempo.

A move is danced with its own measured lag (`Vocabulary.lags`), but that lag is one figure
measured at two tempos, and a body's slowest moments need not follow it elsewhere: played
from rest with its own lead, the same move can mark the beat closely at one tempo and
between the beats at another (docs/design/dance.md, *Moves that mark the beat*). A dance scores
what its moves score, so a song should dance the moves that mark the beat at its tempo.

`beat_marks` plays each move's practice score (`energy.practice_score`: a count to set the
body dancing, then a judged count) under the open-loop clock, led by the move's own lag, at
each checked tempo, and keeps the judged count's Beat Alignment Score (a fall scores 0) in
the vocabulary's folder (`beat_marks.json`), as `tempos` keeps its checks. `on_the_beat`
says which moves a song may dance: those whose mark at the song's tempo (interpolated
between the checked tempos either side) is at least `MARK_MIN`, or, where fewer than
`MARK_KEEP` of the candidates reach it, that share of them with the best marks, so that the
choreography keeps a vocabulary to choose from. Moves only the trained policy holds were
judged on the beat by it (`energy.HOLD_MIN_BEAT`) and are kept as judged.

A count chosen anew because the body fell in it (`steadying`) may take any move the tempo
checks leave (`after_a_fall`): a fall loses the rest of the song, a move off the beat one
count, so there staying up comes first and the marks give way.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from service.body.character import Character
from service.dance.energy import practice_score
from service.dance.performance import beat_alignment_score, kinematic_beats, perform
from service.dance.tempos import TEMPO_CHECKS, bracket
from service.executor import fork_shares
from service.music.analysis import BEATS_PER_COUNT
from service.store import write_json

MARKS_FILE = "beat_marks.json"
MARK_TEMPOS = TEMPO_CHECKS  # BPM: the tempo checks' grid, so that a song needs marks at the tempos it is checked at
MARK_MIN = 0.8  # a move whose practice marks the beat at least this well is kept (the Beat Alignment Score issue 28 asks of a dance)
MARK_KEEP = 0.5  # the share of the candidate moves kept at the least, the best-marking first


def move_mark(character: Character, move: np.ndarray, lead: float, tempo: float) -> float:
    """The Beat Alignment Score of the move's judged practice count at `tempo`, led by `lead` s; 0 if it falls."""
    score = practice_score(move, tempo)
    perf = perform(character, score, lead=lead, until_fall=True)
    if perf.fell:
        return 0.0
    judged = score.beats[BEATS_PER_COUNT:2 * BEATS_PER_COUNT + 1]
    return beat_alignment_score(judged, kinematic_beats(perf.speed_times, perf.body_speed))


def _marks(job) -> list[float]:
    """fork_shares' fn: the marks of a share of moves at one tempo."""
    character, moves, leads, tempo = job
    return [move_mark(character, m, float(lead), tempo) for m, lead in zip(moves, leads)]


def _digest(moves: np.ndarray, lags: np.ndarray) -> str:
    h = hashlib.sha256(np.ascontiguousarray(moves, dtype=float).tobytes())
    h.update(np.ascontiguousarray(lags, dtype=float).tobytes())
    return h.hexdigest()[:16]


def stored_marks(folder: str | Path | None, moves: np.ndarray, lags: np.ndarray) -> dict[float, np.ndarray]:
    """The marks a vocabulary's folder holds for these moves and lags (tempo -> (n,) float), nothing computed."""
    path = Path(folder) / MARKS_FILE if folder is not None else None
    if path is None or not path.is_file():
        return {}
    try:
        saved = json.loads(path.read_text())
        if saved.get("moves") != _digest(np.asarray(moves, dtype=float), np.asarray(lags, dtype=float)):
            return {}
        return {float(k): np.array(v, dtype=float) for k, v in saved.get("tempos", {}).items() if len(v) == len(moves)}
    except (OSError, ValueError, AttributeError, TypeError):
        return {}  # an unreadable record is measured again


def beat_marks(character: Character, moves: np.ndarray, lags: np.ndarray, tempos: tuple[float, ...],
               folder: str | Path | None = None, workers: int = 1) -> dict[float, np.ndarray]:
    """Per tempo, (n,) each move's mark: how well its practice marks the beat there (see the module docstring).

    Parameters
    ----------
    character : Character
    moves : (n, d, 2) array
        The vocabulary's moves.
    lags : (n,) array
        Each move's lead in seconds (`Vocabulary.lags`, or its one `lag` for each).
    tempos : tuple of float
        BPM to measure at.
    folder : path, optional
        The vocabulary's folder: marks measured before are read from its `beat_marks.json`,
        and the new ones added (where the folder is writable).
    workers : int
        Processes the moves are played on; the marks are the same on any number.

    Returns
    -------
    dict
        Tempo -> (n,) float in [0, 1], for every tempo asked (and those measured before).
    """
    moves, lags = np.asarray(moves, dtype=float), np.asarray(lags, dtype=float)
    known = stored_marks(folder, moves, lags)
    missing = [float(t) for t in tempos if float(t) not in known]
    for tempo in missing:
        known[tempo] = np.array(fork_shares(_marks, len(moves), lambda s: (character, moves[s], lags[s], tempo), workers),
                                dtype=float)
    if missing and folder is not None:
        save_marks(folder, moves, lags, known)
    return known


def save_marks(folder: str | Path, moves: np.ndarray, lags: np.ndarray, marks: dict[float, np.ndarray]) -> None:
    """Keep marks of these moves and lags in the folder's `beat_marks.json` (not at all where it is read-only:
    they are measured again when next needed)."""
    record = {"moves": _digest(np.asarray(moves, dtype=float), np.asarray(lags, dtype=float)),
              "tempos": {f"{t:g}": [round(float(x), 6) for x in v] for t, v in sorted(marks.items())}}
    try:
        write_json(Path(folder) / MARKS_FILE, record)
    except OSError:
        pass


def mark_at(marks: dict[float, np.ndarray], tempo: float) -> np.ndarray | None:
    """(n,) the marks at `tempo`, linear between the measured tempos either side (`tempos.bracket`); None when
    neither is measured."""
    if not marks:
        return None
    near = bracket(float(tempo), tuple(sorted(marks)))
    if len(near) == 1:
        return np.asarray(marks[near[0]], dtype=float)
    lo, hi = near
    w = (float(tempo) - lo) / (hi - lo)
    return (1 - w) * np.asarray(marks[lo], dtype=float) + w * np.asarray(marks[hi], dtype=float)


def on_the_beat(marks: dict[float, np.ndarray], tempo: float, holders: list[str] | None = None,
                among: np.ndarray | None = None) -> np.ndarray:
    """(n,) bool: the moves a song at `tempo` BPM may dance for marking the beat (see the module docstring).

    `among` (n,) bool are the candidates (the moves the tempo checks leave, `tempos.playable`);
    the others are returned True, for the caller's own cut to decide. A move whose holder is
    the policy is kept, as judged. With no mark measured near the tempo every move is kept
    (an empty array when `among` is not given either: the count of moves is unknown).
    """
    at = mark_at(marks, tempo)
    if at is None:
        return np.ones(0 if among is None else len(among), dtype=bool)
    n = len(at)
    clock = np.array([h == "clock" for h in holders], dtype=bool) if holders is not None else np.ones(n, dtype=bool)
    cand = clock & (np.ones(n, dtype=bool) if among is None else np.asarray(among, dtype=bool))
    keep = ~cand | (at >= MARK_MIN)
    least = int(np.ceil(MARK_KEEP * cand.sum()))
    if (keep & cand).sum() < least:
        ranked = np.flatnonzero(cand)[np.argsort(-at[cand], kind="stable")]
        keep[ranked[:least]] = True
    return keep


def after_a_fall(standing: np.ndarray, marking: np.ndarray, counts: int, count: int) -> np.ndarray:
    """(counts, n) bool: the moves each count may take when `count` is chosen anew because the body fell in it.

    Parameters
    ----------
    standing : (n,) bool
        The moves the tempo checks leave at the song's tempo (`tempos.playable`).
    marking : (n,) bool
        Those of them a song may dance for marking the beat (`standing & on_the_beat(...)`).
    counts : int
        The song's eight-counts.
    count : int
        The count chosen anew: it may take any standing move, the others only the marking ones
        (see the module docstring).

    Returns
    -------
    (counts, n) bool array
    """
    cut = np.repeat(np.asarray(marking, dtype=bool)[None], counts, axis=0)
    if 0 <= count < counts:
        cut[count] = np.asarray(standing, dtype=bool)
    return cut
