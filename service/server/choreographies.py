"""Choreographies: recommending one, and editing it version by version.

Edits read the session parsed once and kept per choreography (`ChoreographyBook`), and
write it back guarded by its version, so two edits of one version cannot both be accepted.
"""

from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np

from service import store
from service.api import coactive_pb2 as pb
from service.api import coactive_pb2_grpc as rpc
from service.dance import editing
from service.dance.choreography import DEFAULT_WEIGHTS
from service.dance.energy import check_energy
from service.dance.preferences import Preference, Taste, fit_user_and_project, preferences_from_edit
from service.music.analysis import adjust_beats
from service.server import worker
from service.server.engine import Engine
from service.server.errors import NotFound, handled
from service.server.names import check_name, shown

SESSIONS = 4096  # parsed sessions kept in memory, the least recently used dropped first
TASTES = 1024  # fitted tastes kept in memory, the least recently used dropped first
ORDERS = {pb.SEARCH_ORDER_UNSPECIFIED: "left_to_right", pb.SEARCH_ORDER_LEFT_TO_RIGHT: "left_to_right",
          pb.SEARCH_ORDER_HIGHLIGHTS_FIRST: "highlights_first"}
LEARNING_OPS = ("set_move", "lock", "undo", "redo")  # the edits that say which move the animator prefers
ADJUSTMENTS = {pb.BEAT_ADJUSTMENT_SHIFT_HALF_BEAT: "shift_half_beat", pb.BEAT_ADJUSTMENT_DOUBLE_TEMPO: "double_tempo",
               pb.BEAT_ADJUSTMENT_HALVE_TEMPO: "halve_tempo", pb.BEAT_ADJUSTMENT_REPLACE: "replace"}


def check_seed(seed: int) -> None:
    """A seed is 0 or more: numpy's generators take no negative one."""
    if seed < 0:
        raise ValueError(f"seed must be 0 or more, got {seed}")


class ChoreographyBook:
    """The stored choreographies, and the latest parsed session of each, kept for the next call."""

    def __init__(self, engine: Engine):
        self.engine = engine
        self._sessions: OrderedDict[str, editing.Session] = OrderedDict()
        self._lock = threading.Lock()

    def load(self, chor_id: str, session: bool = True) -> dict:
        """The stored choreography (session=False leaves its session out); NotFound for an unknown id."""
        chor = self.engine.db.choreography(chor_id, session) if chor_id else None
        if chor is None:
            raise NotFound(f"no choreography {shown(chor_id)}; make one with Choreographies.Recommend")
        return chor

    def session(self, chor_id: str, version: int) -> editing.Session:
        """The session at `version` from the cache, or parsed from the store (then of whatever version it holds)."""
        with self._lock:
            cached = self._sessions.get(chor_id)
            if cached is not None and cached.version == version:
                self._sessions.move_to_end(chor_id)
                return cached
        session = editing.Session.from_dict(self.load(chor_id)["session"])
        self.remember(chor_id, session)
        return session

    def forget(self, chor_id: str) -> None:
        """Drop the cached session of a deleted choreography."""
        with self._lock:
            self._sessions.pop(chor_id, None)

    def remember(self, chor_id: str, session: editing.Session) -> None:
        """Keep `session` as the choreography's latest, unless a later version is kept already."""
        with self._lock:
            cached = self._sessions.get(chor_id)
            if cached is None or cached.version <= session.version:
                self._sessions[chor_id] = session
                self._sessions.move_to_end(chor_id)
            while len(self._sessions) > SESSIONS:
                self._sessions.popitem(last=False)


class Tastes:
    """What the recommender learned of each user (and project), fitted from the stored preferences on first use.

    The preferences live in the store, so a restarted server fits the same taste again;
    a new preference or a reset drops the user's fitted tastes.
    """

    def __init__(self, engine: Engine):
        self.engine = engine
        self._tastes: OrderedDict[tuple[str, str], Taste] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, user: str, project: str) -> Taste:
        """The taste of `user` in `project` ("" project: over all their projects); the defaults for no user."""
        if not user:
            return Taste()
        with self._lock:
            cached = self._tastes.get((user, project))
            if cached is not None:
                self._tastes.move_to_end((user, project))
                return cached
        db = self.engine.db
        mine = [Preference.from_dict(d, character) for character, d in db.preferences(user)]
        here = [Preference.from_dict(d, character) for character, d in db.preferences(user, project)] if project else []
        taste = fit_user_and_project(mine, here)
        with self._lock:
            self._tastes[(user, project)] = taste
            while len(self._tastes) > TASTES:
                self._tastes.popitem(last=False)
        return taste

    def forget(self, user: str) -> None:
        with self._lock:
            for key in [k for k in self._tastes if k[0] == user]:
                del self._tastes[key]


def check_user(user: str, project: str) -> None:
    """A user and project are names by the one name rule; a project needs a user, whose edits it learns from."""
    if user:
        check_name(user, "user", "name the user as in the add-on's preferences")
    if project:
        if not user:
            raise ValueError("a project needs a user: preferences are learned per user and per project")
        check_name(project, "project", "name the project as in the add-on's preferences")


def search_spec(engine: Engine, tastes: Tastes, chor: dict, beam: int, seed: int,
                locked: dict[int, int] | None = None) -> tuple:
    """What `worker.recommend_moves` searches for this choreography: its song's analysis, its vocabulary, the
    beam, seed and order, the locked counts, and the weights and liked transitions of its user."""
    options = chor.get("options", {})
    taste = tastes.get(options.get("user", ""), options.get("project", ""))
    return (options.get("analysis") or engine.db.analysis_path(chor["song_id"]),
            str(worker.vocabulary_folder(engine.character(chor["character"]), engine.options,
                                         options.get("energy", "calm"))), beam, seed,
            locked or {}, taste.weights, taste.liked(chor["character"]), options.get("order", "left_to_right"))


class Choreographies(rpc.ChoreographiesServicer):
    def __init__(self, engine: Engine, book: ChoreographyBook):
        self.engine, self.book = engine, book
        self.tastes = Tastes(engine)

    def _ctx(self, chor: dict) -> editing.Context:
        o = chor["options"]
        return self.engine.context(chor["song_id"], chor["character"], o["beam_width"], o["seed"], o.get("analysis"),
                                   o.get("energy", "calm"))

    def _taste(self, chor: dict) -> Taste:
        o = chor["options"]
        return self.tastes.get(o.get("user", ""), o.get("project", ""))

    def _message(self, chor: dict, ctx: editing.Context, session: editing.Session) -> pb.Choreography:
        taste = self._taste(chor)
        scored = editing.scored(session, ctx, taste.weights, taste.liking_matrix(len(ctx.features), chor["character"]))
        analysis = self.engine.analysis(chor["song_id"], chor["options"].get("analysis"))
        message = pb.Choreography(
            id=chor["id"], song_id=chor["song_id"], character=chor["character"], version=session.version,
            moves=session.state.moves, locked=session.state.locked,
            total_score=scored.total_score, vocabulary_size=len(ctx.features),
            can_undo=bool(session.undo), can_redo=bool(session.redo), beats=analysis["beats"],
            count_starts=[a for a, _ in analysis["eight_counts"]], beat_source=analysis.get("beat_source", ""),
            user=chor["options"].get("user", ""), project=chor["options"].get("project", ""),
            energy=chor["options"].get("energy", "calm"))
        for c in scored.choices:  # add() and item writes rather than Choice(terms=...): the faster way to build it
            terms = message.choices.add(move=c.move, score=c.score).terms
            for k, v in c.terms.items():
                terms[k] = v
        return message

    def _edit(self, request, op: str, args: dict, change):
        book = self.book
        chor = book.load(request.choreography_id, session=False)
        editing.require_version(chor["version"], request.version)  # cheap refusal; the transaction checks again
        ctx = self._ctx(chor)
        old = book.session(chor["id"], chor["version"])
        new = change(old, ctx)
        user, project = chor["options"].get("user", ""), chor["options"].get("project", "")
        learned = None
        if user and op in LEARNING_OPS:
            prefs = preferences_from_edit(op, old, new, ctx, args.get("count"))
            learned = (user, project, chor["character"], [p.to_dict() for p in prefs]) if prefs else None
        if not self.engine.db.commit_edit(chor["id"], op, {"version": request.version, **args}, request.version,
                                          new.to_dict(), learned):  # another edit of this version was committed first
            editing.require_version(book.load(chor["id"], session=False)["version"], request.version)
            raise editing.StaleVersion(f"another edit of version {request.version} was accepted first; fetch the "
                                       "choreography again and reapply the edit")
        book.remember(chor["id"], new)
        if learned:
            self.tastes.forget(user)
        return self._message(chor, ctx, new)

    def _search(self, context, chor: dict, beam: int, seed: int, locked: dict[int, int] | None = None) -> list[int]:
        """The beam search on one of the executor's long-lived processes, so it holds their GIL, not the server's;
        waited for no longer than the call's deadline, and cancelled when its client goes away."""
        search = search_spec(self.engine, self.tastes, chor, beam, seed, locked)
        return self.engine.search(context, "the search", worker.recommend_moves, search)

    @handled
    def Recommend(self, request, context):
        engine = self.engine
        song = engine.song(request.song_id)
        name, _ = engine.resolve(request.character)
        beam = request.beam_width or engine.options.beam_width
        if beam < 1 or beam > 256:
            raise ValueError(f"beam_width must be 1 to 256 (0 for the server's {engine.options.beam_width}), got {beam}")
        check_seed(request.seed)
        check_user(request.user, request.project)
        order = ORDERS.get(request.order)
        if order is None:
            raise ValueError("order must be LEFT_TO_RIGHT or HIGHLIGHTS_FIRST (or unspecified for left to right)")
        energy = check_energy(request.energy or "calm")
        ctx = engine.context(song["id"], name, beam, request.seed, energy=energy)
        options = {"beam_width": beam, "seed": request.seed, "user": request.user, "project": request.project,
                   "order": order, "energy": energy}
        moves = self._search(context, {"song_id": song["id"], "character": name, "options": options}, beam,
                             request.seed)
        session = editing.Session(1, editing.State(tuple(moves)))
        chor = engine.db.add_choreography(song["id"], name, options, session.to_dict())
        self.book.remember(chor["id"], session)
        return self._message(chor, ctx, session)

    @handled
    def GetChoreography(self, request, context):
        chor = self.book.load(request.choreography_id, session=False)
        return self._message(chor, self._ctx(chor), self.book.session(chor["id"], chor["version"]))

    @handled
    def SetMove(self, request, context):
        return self._edit(request, "set_move", {"count": request.count, "move": request.move},
                          lambda s, ctx: editing.set_move(s, ctx, request.version, request.count, request.move))

    @handled
    def Lock(self, request, context):
        return self._edit(request, "lock", {"count": request.count},
                          lambda s, ctx: editing.lock(s, ctx, request.version, request.count))

    @handled
    def Unlock(self, request, context):
        return self._edit(request, "unlock", {"count": request.count},
                          lambda s, ctx: editing.unlock(s, ctx, request.version, request.count))

    @handled
    def Rerecommend(self, request, context):
        def change(session, ctx):
            chor = self.book.load(request.choreography_id, session=False)
            return editing.rerecommend(session, ctx, request.version,
                                       lambda locked: self._search(context, chor, ctx.beam_width, ctx.seed, locked))

        return self._edit(request, "rerecommend", {}, change)

    @handled
    def Undo(self, request, context):
        return self._edit(request, "undo", {}, lambda s, ctx: editing.undo(s, request.version))

    @handled
    def Redo(self, request, context):
        return self._edit(request, "redo", {}, lambda s, ctx: editing.redo(s, request.version))

    @handled
    def AdjustBeats(self, request, context):
        engine, book = self.engine, self.book
        chor = book.load(request.choreography_id, session=False)
        editing.require_version(chor["version"], request.version)
        adjustment = ADJUSTMENTS.get(request.adjustment)
        if adjustment is None:
            raise ValueError("adjustment must be SHIFT_HALF_BEAT, DOUBLE_TEMPO, HALVE_TEMPO or REPLACE (with beats)")
        if adjustment != "replace" and len(request.beats):
            raise ValueError(f"beats are given only with REPLACE, not with {adjustment.upper()}")
        old = engine.analysis(chor["song_id"], chor["options"].get("analysis"))
        song = engine.song(chor["song_id"])
        beats = adjust_beats(old["beats"], adjustment, list(request.beats), old["duration"])
        first_bar = old["eight_counts"][0][0] if old["eight_counts"] and adjustment != "replace" else None
        if first_bar is not None and adjustment == "shift_half_beat":  # the bar lines move with the beats
            first_bar = float(beats[int(np.argmin(np.abs(np.asarray(beats) - first_bar)))])
        fresh = engine.run(context, "the analysis", worker.analyze_song, song["path"], [float(b) for b in beats],
                           first_bar)
        fresh["beat_source"] = f"adjusted: {adjustment.replace('_', ' ')} of {old.get('beat_source', 'the tracker')}"
        path = engine.db.artifact("analyses", f"{chor['id']}-v{chor['version'] + 1}.json")
        store.write_json(path, fresh)
        session = book.session(chor["id"], chor["version"])
        locked = editing.carried_locks(old["eight_counts"], fresh["eight_counts"], session.state.moves,
                                       session.state.locked)
        new_chor = {**chor, "options": {**chor["options"], "analysis": str(path)}}
        moves = self._search(context, new_chor, chor["options"]["beam_width"], chor["options"]["seed"], locked)
        new = editing.regrid(session, request.version, moves, locked)
        if not engine.db.commit_grid(chor["id"], request.version, new.to_dict(), str(path)):
            raise editing.StaleVersion(f"another edit of version {request.version} was accepted first; fetch the "
                                       "choreography again and adjust its beats again")
        book.remember(chor["id"], new)
        return self._message(new_chor, self._ctx(new_chor), new)

    @handled
    def Alternatives(self, request, context):
        chor = self.book.load(request.choreography_id, session=False)
        session = self.book.session(chor["id"], chor["version"])
        ctx, taste = self._ctx(chor), self._taste(chor)
        alts = editing.ranked_alternatives(session, ctx, request.count, request.top or 5, taste.weights,
                                           taste.liking_matrix(len(ctx.features), chor["character"]))
        return pb.AlternativesResponse(version=session.version, alternatives=[
            pb.Choice(move=a.move, score=a.score, terms=a.terms) for a in alts])

    @handled
    def DeleteChoreography(self, request, context):
        chor = self.book.load(request.choreography_id, session=False)
        freed = self.engine.db.delete_choreography(chor["id"])
        if freed is None:
            raise NotFound(f"choreography {chor['id']} was deleted by another call")
        self.book.forget(chor["id"])
        return pb.Deleted(id=chor["id"], freed_bytes=freed)

    def _learned(self, user: str, project: str) -> pb.LearnedWeights:
        taste = self.tastes.get(user, project)
        return pb.LearnedWeights(user=user, project=project, weights=taste.weights, default_weights=DEFAULT_WEIGHTS,
                                 preferences=taste.preferences, liked_transitions=len(taste.liking))

    @handled
    def GetLearnedWeights(self, request, context):
        if not request.user:
            raise ValueError("name the user whose learned weights to show")
        check_user(request.user, request.project)
        return self._learned(request.user, request.project)

    @handled
    def ResetLearnedWeights(self, request, context):
        if not request.user:
            raise ValueError("name the user whose learned weights to reset")
        check_user(request.user, request.project)
        self.engine.db.reset_preferences(request.user, request.project or None)
        self.tastes.forget(request.user)
        return self._learned(request.user, request.project)
