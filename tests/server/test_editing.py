"""The server's edit path on its own: the undo and redo history carried from edit to edit is the
history recomputed from the stacks, through random edits, a full undo stack and store round trips."""

import json

import numpy as np
import pytest

from service.dance import editing
from service.dance.editing import HISTORY, Context, EditError, Session
from service.motion.move_graph import build_move_graph


@pytest.fixture(scope="module")
def ctx(random_vocabulary):
    rng = np.random.default_rng(1)
    feats = random_vocabulary(10)
    return Context(rng.random((12, 8)), np.arange(12) % 3, feats, build_move_graph(feats, k=3))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_carried_history_is_the_recomputed_history(ctx, seed):
    rng = np.random.default_rng(seed)
    s, longest = editing.start(ctx), 0
    for step in range(6 * HISTORY):
        op = rng.choice(["set"] * 6 + ["lock", "unlock", "undo", "undo", "redo"])
        count = int(rng.integers(ctx.counts))
        try:
            if op == "set":
                s = editing.set_move(s, ctx, s.version, count, int(rng.integers(len(ctx.features))))
            elif op == "lock":
                s = editing.lock(s, ctx, s.version, count)
            elif op == "unlock":
                s = editing.unlock(s, ctx, s.version, count)
            elif op == "undo":
                s = editing.undo(s, s.version)
            else:
                s = editing.redo(s, s.version)
        except EditError:
            continue
        fresh = Session(s.version, s.state, s.undo, s.redo)  # no carried history: computed from the stacks
        assert s.to_dict() == fresh.to_dict()
        if step % 25 == 0:  # a trip through the store, as the server makes on a cache miss
            s = Session.from_dict(json.loads(json.dumps(s.to_dict())))
            assert (s.state, s.undo, s.redo) == (fresh.state, fresh.undo, fresh.redo)
        longest = max(longest, len(s.undo))
    assert longest == HISTORY  # the oldest step was dropped from the carried history too
