"""The animator's editing session of one choreography, as plain data and functions.

A session is the dance (one move per eight-count), the locked counts, a version and the
undo and redo stacks. Every edit names the version it applies to: an edit of an older
version raises StaleVersion and changes nothing, so two animators never silently
overwrite each other. Each edit returns a new Session with the version raised by one;
undo and redo are edits too, so versions only grow. Nothing here knows about gRPC or
the store: the server persists `Session.to_dict()` after each accepted edit.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from service.dance.choreography import (
    DEFAULT_BEAM_WIDTH,
    Choreography,
    CountChoice,
    alternatives,
    choreograph,
    score_tables,
    score_with_tables,
    weighted,
)
from service.motion.move_graph import MoveFeatures, MoveGraph

HISTORY = 100  # undo steps kept


class EditError(ValueError):
    """An edit that cannot be applied as given (e.g. an index out of range); the message says what to fix."""


class StaleVersion(EditError):
    """The edit names a version other than the current one."""


class LockConflict(EditError):
    """The edit touches a locked count, or locks a locked one (or unlocks an unlocked one)."""


class NothingToUndo(EditError):
    """Undo with an empty undo stack, or redo with an empty redo stack."""


@dataclass(frozen=True)
class Context:
    """What the edits need and never change: the song's counts and the character's vocabulary."""

    count_melody: np.ndarray  # (P, 8)
    count_segment: np.ndarray  # (P,)
    features: list[MoveFeatures]
    graph: MoveGraph
    beam_width: int = DEFAULT_BEAM_WIDTH
    seed: int = 0
    order: str = "left_to_right"  # the search order, as `choreograph` takes it
    allowed: np.ndarray | None = None  # (Q,) the moves the song's tempo allows (`tempos.playable`); None: all

    @property
    def counts(self) -> int:
        return len(self.count_segment)

    @cached_property
    def tables(self):
        """The choreographer's unit-weight score tables for this song and vocabulary, built once: every edit
        rescores, and every animator's weights only scale them (`choreography.weighted`)."""
        return score_tables(self.count_melody, self.count_segment, self.features)

    def search(self, locked: dict[int, int] | None = None, weights: dict[str, float] | None = None,
               liking=None) -> list[int]:
        """The beam search of this song and vocabulary with its cached tables, the locked counts kept."""
        return choreograph(self.count_melody, self.count_segment, self.features, self.graph,
                           beam_width=self.beam_width, locked=locked, seed=self.seed, weights=weights,
                           liking=liking, order=self.order, tables=self.tables, allowed=self.allowed).moves


@dataclass(frozen=True)
class State:
    moves: tuple[int, ...]
    locked: tuple[int, ...] = ()  # sorted count indices whose move stays put


@dataclass(frozen=True)
class Session:
    version: int
    state: State
    undo: tuple[State, ...] = field(default=())
    redo: tuple[State, ...] = field(default=())
    # the undo and redo stacks as `to_dict` writes them, carried from edit to edit so that
    # an edit computes one difference instead of the whole history
    diffs: tuple[tuple[dict, ...], tuple[dict, ...]] | None = field(default=None, compare=False, repr=False)

    def chains(self) -> tuple[tuple[dict, ...], tuple[dict, ...]]:
        if self.diffs is not None:
            return self.diffs
        return tuple(_chain(self.undo, self.state)), tuple(_chain(self.redo, self.state))

    def to_dict(self) -> dict:
        """JSON-ready; each undo and redo step is stored as the counts it changes, so edits stay cheap."""
        undo, redo = self.chains()
        return {"version": self.version, "state": {"moves": list(self.state.moves), "locked": list(self.state.locked)},
                "undo": list(undo), "redo": list(redo)}

    @classmethod
    def from_dict(cls, d: dict) -> "Session":
        state = State(tuple(d["state"]["moves"]), tuple(d["state"]["locked"]))
        return cls(int(d["version"]), state, _unchain(d["undo"], state), _unchain(d["redo"], state),
                   (tuple(d["undo"]), tuple(d["redo"])))


def _diff(state: State, above: State) -> dict:
    """The entry that turns `above` into `state`."""
    return {"moves": [[i, m] for i, (m, n) in enumerate(zip(state.moves, above.moves)) if m != n],
            "locked": list(state.locked)}


def _chain(stack: tuple[State, ...], top: State) -> list[dict]:
    """A stack of states as differences: each entry turns the state above it (the last: `top`) into it."""
    out, above = [], top
    for state in reversed(stack):
        out.append(_diff(state, above))
        above = state
    return out[::-1]


def _unchain(diffs: list[dict], top: State) -> tuple[State, ...]:
    out, above = [], top
    for d in reversed(diffs):
        moves = list(above.moves)
        for i, m in d["moves"]:
            moves[i] = m
        above = State(tuple(moves), tuple(d["locked"]))
        out.append(above)
    return tuple(out[::-1])


def carried_locks(old_spans: np.ndarray, new_spans: np.ndarray, moves, locked) -> dict[int, int]:
    """Locked counts that still exist on a new beat grid, as {new count: move}.

    A locked count survives where a new count starts within a quarter of its length of
    where it started (the same bar, found again); the others are released.
    """
    old_spans, new_spans = np.asarray(old_spans, float), np.asarray(new_spans, float)
    out: dict[int, int] = {}
    if len(new_spans) == 0:
        return out
    for k in locked:
        start, end = old_spans[k]
        j = int(np.argmin(np.abs(new_spans[:, 0] - start)))
        if abs(new_spans[j, 0] - start) <= 0.25 * (end - start) and j not in out:
            out[j] = int(moves[k])
    return out


def regrid(session: Session, version: int, moves, locked: dict[int, int]) -> Session:
    """The session on a new beat grid: its moves and carried locks, one version up, history cleared.

    Undo steps are differences between states of one grid, so they cannot cross a change of grid.
    """
    check_version(session, version)
    return Session(session.version + 1, State(tuple(int(m) for m in moves), tuple(sorted(locked))))


def start(ctx: Context, weights: dict[str, float] | None = None, liking=None) -> Session:
    """Version 1: the recommended dance (with the animator's learned `weights` and `liking`), nothing locked."""
    return Session(1, State(tuple(ctx.search(weights=weights, liking=liking))))


def check_version(session: Session, version: int) -> None:
    require_version(session.version, version)


def require_version(current: int, version: int) -> None:
    """StaleVersion unless `version` is `current`; needs only the stored version number, not the session."""
    if version != current:
        raise StaleVersion(f"the edit applies to version {version} but the choreography is at version "
                           f"{current}; fetch it again and reapply the edit")


def _check_count(ctx: Context, count: int) -> int:
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or not 0 <= count < ctx.counts:
        raise EditError(f"eight-count {count!r} is out of range: the song has {ctx.counts} eight-counts (0 to {ctx.counts - 1})")
    return int(count)


def _commit(session: Session, new: State) -> Session:
    """Push the current state on the undo stack (its entry: the one new difference) and clear redo."""
    undo = session.chains()[0] + (_diff(session.state, new),)
    return Session(session.version + 1, new, (session.undo + (session.state,))[-HISTORY:], (),
                   (undo[-HISTORY:], ()))


def set_move(session: Session, ctx: Context, version: int, count: int, move: int) -> Session:
    check_version(session, version)
    count = _check_count(ctx, count)
    q = len(ctx.features)
    if isinstance(move, bool) or not isinstance(move, (int, np.integer)) or not 0 <= move < q:
        raise EditError(f"move {move!r} is out of range: the vocabulary has {q} moves (0 to {q - 1})")
    if count in session.state.locked:
        raise LockConflict(f"eight-count {count} is locked to move {session.state.moves[count]}; unlock it first")
    moves = list(session.state.moves)
    moves[count] = int(move)
    return _commit(session, replace(session.state, moves=tuple(moves)))


def lock(session: Session, ctx: Context, version: int, count: int) -> Session:
    check_version(session, version)
    count = _check_count(ctx, count)
    if count in session.state.locked:
        raise LockConflict(f"eight-count {count} is already locked")
    return _commit(session, replace(session.state, locked=tuple(sorted(session.state.locked + (count,)))))


def unlock(session: Session, ctx: Context, version: int, count: int) -> Session:
    check_version(session, version)
    count = _check_count(ctx, count)
    if count not in session.state.locked:
        raise LockConflict(f"eight-count {count} is not locked")
    return _commit(session, replace(session.state, locked=tuple(c for c in session.state.locked if c != count)))


def rerecommend(session: Session, ctx: Context, version: int, search=None, weights: dict[str, float] | None = None,
                liking=None) -> Session:
    """Search again for the unlocked counts; the locked ones keep their moves.

    `search(locked)` (count -> move) returns one move per count; by default the beam search
    runs here with `weights` and `liking`, the server hands it to a worker process instead.
    """
    check_version(session, version)
    locked = {c: session.state.moves[c] for c in session.state.locked}
    if search is None:
        moves = ctx.search(locked, weights, liking)
    else:
        moves = search(locked)
        if any(moves[c] != m for c, m in locked.items()):
            raise RuntimeError("the search moved a locked eight-count")
    return _commit(session, replace(session.state, moves=tuple(int(m) for m in moves)))


def steadied(session: Session, version: int, moves) -> Session:
    """The dance a performance danced after choosing the counts it fell in anew (`steadying`), as an edit of
    `version`: undo gives the animator's dance back. The locked counts must keep their moves."""
    check_version(session, version)
    moves = tuple(int(m) for m in moves)
    if len(moves) != len(session.state.moves) or any(moves[c] != session.state.moves[c] for c in session.state.locked):
        raise RuntimeError("a steadied dance must keep the choreography's counts and its locked moves")
    return _commit(session, replace(session.state, moves=moves))


def undo(session: Session, version: int) -> Session:
    check_version(session, version)
    if not session.undo:
        raise NothingToUndo("nothing to undo: the choreography is as recommended")
    undo, redo = session.chains()
    return Session(session.version + 1, session.undo[-1], session.undo[:-1], session.redo + (session.state,),
                   (undo[:-1], redo + (_diff(session.state, session.undo[-1]),)))


def redo(session: Session, version: int) -> Session:
    check_version(session, version)
    if not session.redo:
        raise NothingToUndo("nothing to redo: no edit was undone since the last edit")
    undo, redo = session.chains()
    return Session(session.version + 1, session.redo[-1], session.undo + (session.state,), session.redo[:-1],
                   (undo + (_diff(session.state, session.redo[-1]),), redo[:-1]))


def scored(session: Session, ctx: Context, weights: dict[str, float] | None = None, liking=None) -> Choreography:
    """The current dance with each count's score broken into its terms, under the animator's weights and liking."""
    tables = ctx.tables if weights is None and liking is None else weighted(ctx.tables, weights, liking)
    return score_with_tables(tables, list(session.state.moves))


def ranked_alternatives(session: Session, ctx: Context, count: int, top: int = 5,
                        weights: dict[str, float] | None = None, liking=None) -> list[CountChoice]:
    """Moves that could replace the one at `count`, best first, each score with its terms."""
    count = _check_count(ctx, count)
    if top < 1:
        raise EditError(f"top must be at least 1, got {top}")
    return alternatives(count, Choreography(list(session.state.moves), [], 0.0), ctx.count_melody,
                        ctx.count_segment, ctx.features, ctx.graph, top=top, weights=weights, liking=liking,
                        tables=ctx.tables, allowed=ctx.allowed)
