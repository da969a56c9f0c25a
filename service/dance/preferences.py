"""Learning the animator's taste from their edits: preferences, and the score's weights re-fitted to them.

An edit that puts one move in the place of another at a count says the animator prefers
the new move there, in that dance: a `Preference` holds both moves' unit-weight score
terms at that count (`choreography.count_terms`), and the moves around it. `fit_taste`
fits the term weights to the preferences by a pairwise logistic (Bradley-Terry) model,
P(chosen over other) = sigmoid(w . (terms_chosen - terms_other)), with a Gaussian prior
centred on the prior weights (the defaults, or the user's own for a project), so a few
edits move the weights a little and many move them more. The transition term's liking of
one move after another is learned from the same preferences (`liking_table`).
Nothing here knows about the store or gRPC (docs/design/dance.md, "Learning from the animator").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from service.dance.choreography import DEFAULT_WEIGHTS, TERMS, _Tables, count_terms
from service.dance.editing import Context, Session, State, ranked_alternatives

SEED_TERMS = tuple(k for k in TERMS if k != "transition")  # the terms a preference records; transition is learned
PRIOR_STRENGTH = 4.0  # the Gaussian prior's precision on each weight: the pull back towards the prior weights
LIKING_PRIOR = 2.0  # pseudo-edits of no opinion in each liking: one edit moves a liking to a third
LOCK_RIVALS = 3  # a lock prefers the locked move over this many of the best alternatives
LOCK_STRENGTH = 0.5  # a lock counts for half an edit per rival: keeping is a weaker signal than choosing
NEWTON_STEPS = 25


@dataclass(frozen=True)
class Preference:
    """The animator preferred `chosen` over `other` at one count, with the moves before and after it.

    terms_chosen and terms_other are the unit-weight seed terms (SEED_TERMS) each move
    earns in that dance; previous and following are -1 at the song's ends.
    """

    chosen: int
    other: int
    previous: int
    following: int
    terms_chosen: tuple[float, ...]
    terms_other: tuple[float, ...]
    strength: float = 1.0
    vocabulary: str = ""  # whose moves the indices name: a liking holds within one vocabulary only

    def to_dict(self) -> dict:
        return {"chosen": self.chosen, "other": self.other, "previous": self.previous, "following": self.following,
                "terms_chosen": list(self.terms_chosen), "terms_other": list(self.terms_other),
                "strength": self.strength}

    @classmethod
    def from_dict(cls, d: dict, vocabulary: str = "") -> "Preference":
        return cls(int(d["chosen"]), int(d["other"]), int(d["previous"]), int(d["following"]),
                   tuple(float(x) for x in d["terms_chosen"]), tuple(float(x) for x in d["terms_other"]),
                   float(d.get("strength", 1.0)), vocabulary)


@dataclass(frozen=True)
class Taste:
    """What the recommender has learned of one animator: the term weights and the liking of move pairs."""

    weights: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_WEIGHTS))
    liking: dict[tuple[str, int, int], float] = field(default_factory=dict)  # (vocabulary, prev, move) -> (-1, 1)
    preferences: int = 0  # how many preferences it was fitted to

    def liked(self, vocabulary: str = "") -> list[tuple[int, int, float]]:
        """(prev, move, liking) of one vocabulary's liked or disliked pairs."""
        return [(a, b, v) for (voc, a, b), v in self.liking.items() if voc == vocabulary]

    def liking_matrix(self, q: int, vocabulary: str = "") -> np.ndarray:
        """(q, q) one vocabulary's liking as the score's transition table takes it; pairs outside it left out."""
        out = np.zeros((q, q))
        for a, b, v in self.liked(vocabulary):
            if 0 <= a < q and 0 <= b < q:
                out[a, b] = v
        return out


def _pairs(state: State, count: int, rivals, strength: float, tables: _Tables) -> list[Preference]:
    moves = list(state.moves)
    cand = np.array([moves[count], *rivals], dtype=int)
    terms = count_terms(tables, moves, count, cand)[: len(SEED_TERMS)]
    previous = moves[count - 1] if count > 0 else -1
    following = moves[count + 1] if count + 1 < len(moves) else -1
    return [Preference(int(cand[0]), int(r), previous, following, tuple(map(float, terms[:, 0])),
                       tuple(map(float, terms[:, i + 1])), strength)
            for i, r in enumerate(cand[1:]) if r != cand[0]]


def preferences_from_edit(op: str, before: Session, after: Session, ctx: Context, count: int | None = None) -> list[Preference]:
    """The preferences one accepted edit expresses.

    - set_move, undo, redo: at each count whose move the edit changed, the new move over
      the one it replaced, in the dance after the edit (an undone replacement is a
      preference for the move it had replaced, which cancels the replacement's own);
    - lock: the locked move over the LOCK_RIVALS best alternatives at that count, each at
      LOCK_STRENGTH (accepting a recommendation says less than choosing a move);
    - others (unlock, rerecommend, recommend): none, they are the recommender's choice or
      no judgement of a move.
    """
    tables = ctx.tables
    if op in ("set_move", "undo", "redo"):
        out = []
        for c, (old, new) in enumerate(zip(before.state.moves, after.state.moves)):
            if old != new:
                out += _pairs(after.state, c, [old], 1.0, tables)
        return out
    if op == "lock" and count is not None:
        rivals = [a.move for a in ranked_alternatives(after, ctx, count, LOCK_RIVALS)]
        return _pairs(after.state, count, rivals, LOCK_STRENGTH, tables)
    return []


def liking_table(preferences: list[Preference]) -> dict[tuple[str, int, int], float]:
    """(vocabulary, prev, move) -> liking: (times chosen - times replaced) / (times seen + LIKING_PRIOR), in (-1, 1).

    A chosen move is liked after the move before it and the move after it is liked after
    it; the replaced move is disliked in both places. LIKING_PRIOR keeps one edit from
    deciding a pair.
    """
    net: dict[tuple[str, int, int], float] = {}
    seen: dict[tuple[str, int, int], float] = {}
    for p in preferences:
        for move, sign in ((p.chosen, 1.0), (p.other, -1.0)):
            for pair in ((p.vocabulary, p.previous, move), (p.vocabulary, move, p.following)):
                if min(pair[1:]) >= 0:
                    net[pair] = net.get(pair, 0.0) + sign * p.strength
                    seen[pair] = seen.get(pair, 0.0) + p.strength
    return {pair: net[pair] / (seen[pair] + LIKING_PRIOR) for pair in net if net[pair] != 0.0}


def _differences(preferences: list[Preference], liking: dict[tuple[str, int, int], float]) -> np.ndarray:
    """(N, len(TERMS)) unit-weight term differences chosen - other, the transition term's from `liking`."""
    def liked(voc, prev, move, nxt):
        return liking.get((voc, prev, move), 0.0) + liking.get((voc, move, nxt), 0.0)

    rows = [[*(np.subtract(p.terms_chosen, p.terms_other)),
             liked(p.vocabulary, p.previous, p.chosen, p.following)
             - liked(p.vocabulary, p.previous, p.other, p.following)] for p in preferences]
    return np.array(rows, dtype=float).reshape(len(preferences), len(TERMS))


def fit_taste(preferences: list[Preference], prior: dict[str, float] | None = None,
              strength: float = PRIOR_STRENGTH) -> Taste:
    """The term weights that best explain `preferences` under a Bradley-Terry model, and the pairs' liking.

    Maximises sum_i s_i log sigmoid(w . d_i) - strength / 2 |w - prior|^2 by Newton's
    method (the objective is concave, so it converges to the one optimum), d_i the term
    differences of preference i and s_i its strength. With no preferences the weights are
    the prior; each preference moves them by at most about |d_i| / strength, so a few edits
    move them a little and many move them as far as the edits agree.
    """
    w0 = np.array([(prior or DEFAULT_WEIGHTS)[k] for k in TERMS], dtype=float)
    liking = liking_table(preferences)
    if not preferences:
        return Taste(dict(zip(TERMS, map(float, w0))), liking, 0)
    d = _differences(preferences, liking)
    s = np.array([p.strength for p in preferences])
    w = w0.copy()
    for _ in range(NEWTON_STEPS):
        z = d @ w
        sig = 0.5 * (1.0 + np.tanh(0.5 * z))  # sigmoid without overflow
        grad = d.T @ (s * (1.0 - sig)) - strength * (w - w0)
        hess = -(d.T * (s * sig * (1.0 - sig))) @ d - strength * np.eye(len(w))
        step = np.linalg.solve(hess, grad)
        w -= step
        if np.abs(step).max() < 1e-9:
            break
    return Taste(dict(zip(TERMS, map(float, w))), liking, len(preferences))


def fit_user_and_project(user_preferences: list[Preference], project_preferences: list[Preference]) -> Taste:
    """A project's taste: fitted to its own preferences with the user's taste (fitted to all theirs) as the prior.

    So a new project starts from what the user has taught elsewhere, and a project's edits
    adjust it for that project alone. The liking table is the project's where it has one.
    """
    user = fit_taste(user_preferences)
    if not project_preferences:
        return user
    project = fit_taste(project_preferences, prior=user.weights)
    return Taste(project.weights, {**user.liking, **project.liking}, project.preferences)
