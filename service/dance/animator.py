"""A simulated animator with hidden preferences, for the tests and the benchmark of learning from edits.

The animator judges a dance by the score under their own hidden weights. Given a
recommended dance, they look at every count's alternatives (ranked by their own
weights) and replace the move where the best one beats it by more than `tolerance`,
one edit at a time, until no count is worth changing or `max_edits` is reached. Every
replacement is logged as a preference, as the service logs the animator's edits.
"""

from __future__ import annotations

from dataclasses import dataclass

from service.dance import editing
from service.dance.choreography import count_terms, weighted
from service.dance.editing import Context, Session
from service.dance.preferences import Preference, Taste, preferences_from_edit


@dataclass(frozen=True)
class Animator:
    """Hidden term weights (keyed by `choreography.TERMS`), and how much better a move must be to be worth an edit."""

    weights: dict[str, float]
    tolerance: float = 0.05
    max_edits: int = 60


@dataclass
class EditedSong:
    session: Session
    edits: int
    preferences: list[Preference]


def best_edit(animator: Animator, session: Session, ctx: Context) -> tuple[int, int, float] | None:
    """(count, move, gain) of the replacement the animator wants most, or None when no count is worth an edit."""
    tables = weighted(ctx.tables, animator.weights)
    best = None
    for count in range(ctx.counts):
        if count in session.state.locked:
            continue
        top = editing.ranked_alternatives(session, ctx, count, top=1, weights=animator.weights)
        current = float(count_terms(tables, session.state.moves, count, [session.state.moves[count]]).sum())
        if top and top[0].score - current > animator.tolerance and (best is None or top[0].score - current > best[2]):
            best = (count, top[0].move, top[0].score - current)
    return best


def edit_until_satisfied(animator: Animator, ctx: Context, taste: Taste) -> EditedSong:
    """Recommend with `taste`, then let the animator edit until satisfied; the edits and their preferences."""
    q = len(ctx.features)
    session = editing.start(ctx, taste.weights, taste.liking_matrix(q))
    prefs: list[Preference] = []
    edits = 0
    while edits < animator.max_edits:
        edit = best_edit(animator, session, ctx)
        if edit is None:
            break
        count, move, _ = edit
        after = editing.set_move(session, ctx, session.version, count, move)
        prefs += preferences_from_edit("set_move", session, after, ctx)
        session, edits = after, edits + 1
    return EditedSong(session, edits, prefs)
