"""The choreography as the animator edits it: one row per eight-count, and the edits that keep it true.

Every edit names the version it applies to. When someone else edited first, the server
answers ABORTED; the session then fetches the choreography again and raises StaleVersion,
so the client shows the new state instead of overwriting it.
"""

from __future__ import annotations

from dataclasses import dataclass

from .api import coactive_pb2 as pb
from .connection import (
    DEADLINE,
    HEAVY_DEADLINE,
    CoactiveError,
    Connection,
    StaleVersion,
)
from .song import SongAnalysis
from .tasks import Work


ENERGIES = ("calm", "lively", "bold")  # the server's energies (service.dance.energy.ENERGIES)


@dataclass(frozen=True)
class Row:
    """One eight-count of the choreography as the list shows it."""

    index: int
    start: float  # seconds
    section: str  # "A1", "B2", ...; empty when the counts no longer match the analysis (beats adjusted)
    move: int
    locked: bool
    score: float
    terms: dict[str, float]


@dataclass(frozen=True)
class Choice:
    """A ranked alternative move for one eight-count and why: its score terms."""

    move: int
    score: float
    terms: dict[str, float]


@dataclass(frozen=True)
class Choreography:
    """A version of a choreography as plain data."""

    id: str
    song_id: str
    character: str
    version: int
    moves: tuple[int, ...]
    locked: frozenset[int]
    count_starts: tuple[float, ...]
    scores: tuple[float, ...]
    terms: tuple[dict[str, float], ...]
    total_score: float
    vocabulary_size: int
    can_undo: bool
    can_redo: bool
    beat_source: str
    energy: str = "calm"  # the tiers of moves it may use: calm, lively or bold

    def rows(self, analysis: SongAnalysis | None = None) -> list[Row]:
        """One Row per eight-count; sections from `analysis` when its counts are this choreography's."""
        same = analysis is not None and len(analysis.count_starts) == len(self.moves) and all(
            abs(a - b) < 1e-3 for a, b in zip(analysis.count_starts, self.count_starts))
        return [Row(i, self.count_starts[i] if i < len(self.count_starts) else 0.0,
                    analysis.count_sections[i] if same else "", m, i in self.locked, self.scores[i], self.terms[i])
                for i, m in enumerate(self.moves)]


def choreography_of(m: pb.Choreography) -> Choreography:
    return Choreography(m.id, m.song_id, m.character, m.version, tuple(m.moves), frozenset(m.locked),
                        tuple(m.count_starts), tuple(c.score for c in m.choices),
                        tuple(dict(c.terms) for c in m.choices), m.total_score, m.vocabulary_size, m.can_undo,
                        m.can_redo, m.beat_source, m.energy or "calm")


ORDERS = {"left_to_right": pb.SEARCH_ORDER_LEFT_TO_RIGHT, "highlights_first": pb.SEARCH_ORDER_HIGHLIGHTS_FIRST}


@dataclass(frozen=True)
class Learned:
    """The score-term weights the server learned from a user's edits (in a project), beside the defaults."""

    user: str
    project: str
    weights: dict[str, float]
    default_weights: dict[str, float]
    preferences: int
    liked_transitions: int


def recommend(conn: Connection, song_id: str, character: str, seed: int = 0, beam_width: int = 0,
              work: Work | None = None, user: str = "", project: str = "",
              order: str = "left_to_right", energy: str = "calm") -> Choreography:
    """A new choreography of the song for the character (the beam search over its move graph), scored
    with what the server learned from `user`'s edits in `project` ("" user: the default weights), using
    moves of `energy` and calmer ones (lively and bold: the character's bold vocabulary)."""
    if order not in ORDERS:
        raise CoactiveError(f"search order must be one of {', '.join(ORDERS)}, got {order!r}", "INVALID_ARGUMENT")
    if energy not in ENERGIES:
        raise CoactiveError(f"energy must be one of {', '.join(ENERGIES)}, got {energy!r}", "INVALID_ARGUMENT")
    request = pb.RecommendRequest(song_id=song_id, character=character, seed=seed, beam_width=beam_width,
                                  user=user, project=project, order=ORDERS[order], energy=energy)
    return choreography_of(conn.call(conn.choreographies.Recommend, request, "recommending a choreography",
                                     timeout=HEAVY_DEADLINE, work=work))


def fetch(conn: Connection, choreography_id: str) -> Choreography:
    request = pb.GetChoreographyRequest(choreography_id=choreography_id)
    return choreography_of(conn.call(conn.choreographies.GetChoreography, request, "fetching the choreography"))


def _edit(conn: Connection, chor: Choreography, method, request, what: str, timeout: float = DEADLINE,
          work: Work | None = None) -> Choreography:
    try:
        return choreography_of(conn.call(method, request, what, timeout=timeout, work=work))
    except CoactiveError as e:
        if e.code != "ABORTED":
            raise
        latest = fetch(conn, chor.id)
        raise StaleVersion(f"{what}: the choreography was edited elsewhere (now version {latest.version}, "
                           f"yours was {chor.version}); the list shows the latest, nothing was overwritten",
                           "ABORTED") from None


def set_move(conn: Connection, chor: Choreography, count: int, move: int) -> Choreography:
    request = pb.SetMoveRequest(choreography_id=chor.id, version=chor.version, count=count, move=move)
    return _edit(conn, chor, conn.choreographies.SetMove, request, f"setting the move of count {count + 1}")


def lock(conn: Connection, chor: Choreography, count: int, locked: bool = True) -> Choreography:
    request = pb.LockRequest(choreography_id=chor.id, version=chor.version, count=count)
    method = conn.choreographies.Lock if locked else conn.choreographies.Unlock
    return _edit(conn, chor, method, request, f"{'locking' if locked else 'unlocking'} count {count + 1}")


def rerecommend(conn: Connection, chor: Choreography, work: Work | None = None) -> Choreography:
    """The search again for the unlocked counts; locked counts keep their moves."""
    request = pb.EditRequest(choreography_id=chor.id, version=chor.version)
    return _edit(conn, chor, conn.choreographies.Rerecommend, request, "re-recommending the unlocked counts",
                 timeout=HEAVY_DEADLINE, work=work)


def undo(conn: Connection, chor: Choreography) -> Choreography:
    request = pb.EditRequest(choreography_id=chor.id, version=chor.version)
    return _edit(conn, chor, conn.choreographies.Undo, request, "undoing the last edit")


def redo(conn: Connection, chor: Choreography) -> Choreography:
    request = pb.EditRequest(choreography_id=chor.id, version=chor.version)
    return _edit(conn, chor, conn.choreographies.Redo, request, "redoing the edit")


def alternatives(conn: Connection, chor: Choreography, count: int, top: int = 5) -> list[Choice]:
    """The best moves for one eight-count, ranked, with the score terms that rank them."""
    request = pb.AlternativesRequest(choreography_id=chor.id, count=count, top=top)
    answer = conn.call(conn.choreographies.Alternatives, request, f"ranking moves for count {count + 1}")
    return [Choice(c.move, c.score, dict(c.terms)) for c in answer.alternatives]


def learned(conn: Connection, user: str, project: str = "", reset: bool = False) -> Learned:
    """The weights learned from the user's edits; with `reset`, forgotten first (back to the defaults)."""
    request = pb.LearnedWeightsRequest(user=user, project=project)
    method = conn.choreographies.ResetLearnedWeights if reset else conn.choreographies.GetLearnedWeights
    m = conn.call(method, request, "resetting the learned weights" if reset else "reading the learned weights")
    return Learned(m.user, m.project, dict(m.weights), dict(m.default_weights), m.preferences, m.liked_transitions)
