"""Which moves a song's tempo allows: each move checked by the physics oracle at the tempos songs are danced at.

Exploration validates a move at one tempo (`ValidityConfig.period`, 1 s: 120 BPM). Played
slower, a move swings its joints for longer, so a move that stands at 120 BPM may topple
the body at a slow song's tempo (docs/design/dance.md, "The song's tempo", has the case
that showed it). `playable` says which moves a song may dance: those the same oracle
(`moves.simulate_move`, from rest, for the validation's periods) keeps up at each checked
tempo next to the song's. Each tempo is checked once per vocabulary, when a song first
needs it, and kept in the vocabulary's folder (`tempos.json`); 120 BPM is exploration's
own, which every move passed to enter. Moves only the trained policy holds were judged by
it at their own tempos (`energy.HOLD_TEMPOS`) and are not checked again. The choreography
leaves the others out (`choreography.choreograph(allowed=...)`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from service.body.character import Character
from service.body.physics import World
from service.executor import fork_shares
from service.motion.moves import ValidityConfig, simulate_move
from service.store import write_json

TEMPO_CHECKS = (80.0, 100.0, 120.0, 140.0, 160.0)  # BPM: the practice range, every 20
REFERENCE_BPM = 120.0  # the tempo of ValidityConfig's 1 s period: a move's two beat poses a second
TEMPOS_FILE = "tempos.json"


def bracket(tempo: float, checks: tuple[float, ...] = TEMPO_CHECKS) -> tuple[float, ...]:
    """The checked tempos next to a song's: the two either side of it, the one it falls on, or the nearest end."""
    checks = tuple(sorted(checks))
    if tempo <= checks[0]:
        return checks[:1]
    if tempo >= checks[-1]:
        return checks[-1:]
    lower = max(c for c in checks if c <= tempo)
    upper = min(c for c in checks if c >= tempo)
    return (lower,) if lower == upper else (lower, upper)


def _oracle(validity: ValidityConfig, tempo: float) -> ValidityConfig:
    """The validation at `tempo`: the same number of periods, each as long as two beats there."""
    return replace(validity, period=validity.period * REFERENCE_BPM / tempo)


def _check_moves(job) -> list[bool]:
    """fork_shares' fn: whether the oracle keeps the body up for each move of a chunk, in one world."""
    character, moves, config = job
    with World(character) as world:
        return [bool(simulate_move(world, m, config).valid) for m in moves]


def _digest(moves: np.ndarray, validity: ValidityConfig) -> str:
    h = hashlib.sha256(np.ascontiguousarray(moves, dtype=float).tobytes())
    h.update(json.dumps(asdict(validity), sort_keys=True).encode())
    return h.hexdigest()[:16]


def stored_validity(folder: str | Path | None, moves: np.ndarray,
                    validity: ValidityConfig = ValidityConfig()) -> dict[float, np.ndarray]:
    """The tempo checks a vocabulary's folder holds for these moves (tempo -> (n,) bool), nothing computed.

    The reference tempo is always there: every move passed exploration's oracle at it.
    """
    moves = np.asarray(moves, dtype=float)
    known: dict[str, list[bool]] = {}
    path = Path(folder) / TEMPOS_FILE if folder is not None else None
    if path is not None and path.is_file():
        try:
            saved = json.loads(path.read_text())
            if saved.get("moves") == _digest(moves, validity):
                known = {k: v for k, v in saved.get("tempos", {}).items() if len(v) == len(moves)}
        except (OSError, ValueError, AttributeError):
            known = {}  # an unreadable record is checked again
    if validity.period == ValidityConfig().period:  # exploration's own tempo: every move passed it to enter
        known.setdefault(f"{REFERENCE_BPM:g}", [True] * len(moves))
    return {float(k): np.array(v, dtype=bool) for k, v in known.items()}


def tempo_validity(character: Character, moves: np.ndarray, tempos: tuple[float, ...],
                   folder: str | Path | None = None, validity: ValidityConfig = ValidityConfig(),
                   workers: int = 1) -> dict[float, np.ndarray]:
    """Per tempo, (n,) bool: does the oracle keep the body up playing each move at that tempo?

    Parameters
    ----------
    character : Character
    moves : (n, d, 2) array
        The vocabulary's moves.
    tempos : tuple of float
        BPM to check.
    folder : path, optional
        The vocabulary's folder: tempos checked before are read from its `tempos.json`, and
        the new ones added (where the folder is writable).
    validity : ValidityConfig
        The oracle's settings at 120 BPM; each tempo scales its period.
    workers : int
        Processes the moves are checked on; the results are the same on any number.

    Returns
    -------
    dict
        Tempo -> (n,) bool, for every tempo asked (and those checked before).
    """
    moves = np.asarray(moves, dtype=float)
    known = stored_validity(folder, moves, validity)
    missing = [float(t) for t in tempos if float(t) not in known]
    for tempo in missing:
        config = _oracle(validity, tempo)
        known[tempo] = np.array(fork_shares(_check_moves, len(moves), lambda s: (character, moves[s], config), workers),
                                dtype=bool)
    if missing and folder is not None:
        save_validity(folder, moves, known, validity)
    return known


def save_validity(folder: str | Path, moves: np.ndarray, checks: dict[float, np.ndarray],
                  validity: ValidityConfig = ValidityConfig()) -> None:
    """Keep tempo checks of these moves in the folder's `tempos.json` (not at all where it is read-only:
    they are checked again when next needed)."""
    try:
        write_json(Path(folder) / TEMPOS_FILE, {"moves": _digest(np.asarray(moves, dtype=float), validity),
                                                "validity": asdict(validity),
                                                "tempos": {f"{t:g}": [bool(x) for x in v]
                                                           for t, v in sorted(checks.items())}})
    except OSError:
        pass


def playable(checks: dict[float, np.ndarray], tempo: float, holders: list[str] | None = None) -> np.ndarray:
    """(n,) bool: the moves a song at `tempo` BPM may dance (see the module docstring).

    A move is playable when the oracle kept the body up at every checked tempo next to the
    song's (`bracket`); a tempo `checks` lacks counts as passed (nothing is known against
    the move). A move whose holder is the policy is playable as judged.
    """
    n = len(next(iter(checks.values())))
    ok = np.ones(n, dtype=bool)
    for t in bracket(float(tempo)):
        if t in checks:
            ok &= checks[t]
    if holders is not None:
        ok |= np.array([h != "clock" for h in holders], dtype=bool)
    return ok
