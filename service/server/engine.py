"""What the servicers share: the store, the executor, the options, and the contexts cached per server.

Heavy work goes to the executor through `submit` and is waited for with `wait`, no longer
than the call's deadline and no longer than its client stays.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from concurrent import futures
from pathlib import Path

import numpy as np

from service import store
from service.body.character import builtin_names
from service.body.character import load as load_character
from service.dance import editing
from service.dance.vocabulary import Vocabulary
from service.executor import Cancelled, Executor, WorkerDied
from service.server import worker
from service.server.config import Config
from service.server.db import Store
from service.server.errors import Deadline, NotFound, Precondition
from service.server.names import shown

# Entries kept per cache, the least recently used dropped first: their keys are the clients' choice
# (songs, characters, beam widths, seeds), so without a bound they would grow with every new one.
CHARACTERS = 256
VOCABULARIES = 64
CONTEXTS = 256
ANALYSES = 256


class Lru:
    """A mapping of at most `size` entries that drops the least recently used one first (not thread-safe:
    the Engine's lock guards it)."""

    def __init__(self, size: int):
        self.size = size
        self._items: OrderedDict = OrderedDict()

    def __len__(self) -> int:
        return len(self._items)

    def get(self, key):
        """The entry of `key` (now the most recently used), or None."""
        if key not in self._items:
            return None
        self._items.move_to_end(key)
        return self._items[key]

    def setdefault(self, key, value):
        """The entry of `key`, or `value` stored as it; beyond `size` entries the oldest goes."""
        if key in self._items:
            return self.get(key)
        self._items[key] = value
        while len(self._items) > self.size:
            self._items.popitem(last=False)
        return value

    def drop(self, match) -> None:
        """Drop every entry whose key `match(key)` is true."""
        for key in [k for k in self._items if match(k)]:
            del self._items[key]


class Engine:
    """The store, the executor, the options and the characters, vocabularies and contexts loaded once."""

    def __init__(self, cfg: Config, db: Store, executor: Executor):
        self.cfg, self.db, self.executor = cfg, db, executor
        self.options = cfg.options
        self._lock = threading.Lock()
        self.vocabularies = Lru(VOCABULARIES)
        self.characters = Lru(CHARACTERS)
        self.contexts = Lru(CONTEXTS)
        self.analyses = Lru(ANALYSES)
        self._shared: dict[tuple, list] = {}  # key -> [task, callers waiting on it]
        # the searches' calls of executor.map, so a request thread waits for one no longer than its deadline
        self._searches = futures.ThreadPoolExecutor(cfg.max_heavy_calls, thread_name_prefix="coactive-search")
        self.tasks: dict[str, object] = {}  # job id -> running Task
        self._warming: futures.Future | None = None  # `warm_searches`, started once

    def resolve(self, ref: str) -> tuple[str, str]:
        """(name, source) of a built-in's name or an uploaded character's name or id.

        `source` is what `character.load` takes in a worker: the built-in's name or the stored file.
        """
        if ref in builtin_names():
            return ref, ref
        row = self.db.character(ref) if ref else None
        if row is None:
            raise NotFound(f"unknown character {shown(ref)}; the built-ins are {', '.join(builtin_names())}, "
                           "or upload your own with Characters.UploadCharacter and use its name or id")
        return row["name"], row["path"]

    def forget_character(self, name: str) -> None:
        """Drop what is cached of a deleted character."""
        with self._lock:
            self.characters.drop(lambda k: k == name)
            self.vocabularies.drop(lambda k: k[0] == name)
            self.contexts.drop(lambda k: k[1] == name)

    def character(self, ref: str):
        """The validated character, loaded once per server (uploaded names never change their file)."""
        name, source = self.resolve(ref)
        with self._lock:
            cached = self.characters.get(name)
        if cached is not None:
            return cached
        ch = load_character(source)
        with self._lock:
            return self.characters.setdefault(name, ch)

    def song(self, song_id: str) -> dict:
        song = self.db.song(song_id) if song_id else None
        if song is None:
            raise NotFound(f"no song {shown(song_id)}; upload it with Songs.UploadSong and use the id it returns")
        return song

    def vocabulary_ready(self, ch, energy: str = "calm") -> bool:
        return worker.vocabulary_ready(ch, self.options, energy)

    def vocabulary(self, name: str, energy: str = "calm") -> Vocabulary:
        ch = self.character(name)
        with self._lock:
            cached = self.vocabularies.get((name, energy))
        if cached is not None:
            return cached
        if not self.vocabulary_ready(ch, energy):
            if energy != "calm":
                raise Precondition(f"{name} has no {energy} vocabulary yet; start a JOB_KIND_VOCABULARY job for it "
                                   f"with energy {energy!r} (Jobs.StartJob) and wait for it to succeed")
            raise Precondition(f"{name} has no move vocabulary yet; start a JOB_KIND_VOCABULARY job for it "
                               "(Jobs.StartJob) and wait for it to succeed")
        vocab = Vocabulary.load(worker.vocabulary_folder(ch, self.options, energy))
        with self._lock:
            return self.vocabularies.setdefault((name, energy), vocab)

    def analysis(self, song_id: str, path: str | None = None) -> dict:
        """The song's stored analysis, or the one at `path` (a choreography's adjusted beats), read once."""
        path = path or self.db.analysis_path(song_id)
        if path is None:
            self.song(song_id)
            raise Precondition(f"song {song_id} is not analysed yet; call Songs.AnalyzeSong first")
        with self._lock:
            cached = self.analyses.get(path)
        if cached is not None:
            return cached
        analysis = store.read_json(path)
        with self._lock:
            return self.analyses.setdefault(path, analysis)

    def context(self, song_id: str, name: str, beam_width: int, seed: int,
                analysis_path: str | None = None, energy: str = "calm") -> editing.Context:
        folder = worker.vocabulary_folder(self.character(name), self.options, energy)
        k = (song_id, name, beam_width, seed, analysis_path, energy, worker.checks_stamp(folder))
        with self._lock:
            cached = self.contexts.get(k)
        if cached is not None:
            return cached
        analysis = self.analysis(song_id, analysis_path)
        vocab = self.vocabulary(name, energy)
        allowed = worker.playable_moves(folder, vocab, analysis.get("tempo"))
        ctx = editing.Context(np.asarray(analysis["count_melody"]), np.asarray(analysis["count_segments"]),
                              vocab.features, vocab.graph, beam_width=beam_width, seed=seed, allowed=allowed)
        with self._lock:
            return self.contexts.setdefault(k, ctx)

    def policy_path(self, ch) -> Path:
        """Where the server keeps the character's trained dance policy (a file that may not exist yet)."""
        return worker.policy_path(self.db.artifact(), ch, self.options)

    def wait(self, task, context, what: str):
        """The task's result, cancelling it when the call's deadline passes or the client goes away.

        The call's end (`context.add_callback`) cancels the task at once, so queued work whose
        client has gone never starts; a finished task ignores the cancel.
        """
        context.add_callback(task.cancel)
        try:
            while True:
                finished, result = self._poll(task, context, what)
                if finished:
                    return result
        except (Deadline, Cancelled):
            task.cancel()
            raise

    def shared(self, key: tuple, context, what: str, fn, *args):
        """`run`, but calls with the same `key` while one runs wait on the same task.

        Identical heavy work asked for at once (twenty clients analysing one new song) is done
        once instead of filling the queue; the task is cancelled only when every caller waiting
        on it has gone.
        """
        with self._lock:
            entry = self._shared.get(key)
            if entry is None or entry[0].cancelled:
                entry = [self.submit(context, fn, *args), 0]
                self._shared[key] = entry
            entry[1] += 1
        task = entry[0]
        try:
            while True:
                finished, result = self._poll(task, context, what)
                if finished:
                    return result
        finally:
            with self._lock:
                entry[1] -= 1
                if entry[1] == 0:
                    if self._shared.get(key) is entry:
                        del self._shared[key]
                    if not task.done():
                        task.cancel()

    def _poll(self, task, context, what: str, seconds: float = 0.25) -> tuple[bool, object]:
        """Wait up to `seconds` for the task: (True, its result), or (False, None) while it runs; raises
        Deadline or Cancelled when the call's deadline passes or its client goes away (the caller cancels)."""
        remaining = context.time_remaining()
        if remaining is not None and remaining <= 0:
            raise Deadline(f"the deadline passed before {what} finished; give the call a longer deadline")
        if not context.is_active():
            raise Cancelled(f"the client went away during {what}")
        try:
            return True, task.result(timeout=min(seconds, remaining) if remaining is not None else seconds)
        except futures.TimeoutError:
            return False, None
        except futures.CancelledError:  # the call ended (its callback cancelled the search) as it was polled
            raise Cancelled(f"the client went away during {what}") from None
        except WorkerDied as e:
            raise RuntimeError(f"{what} failed: {e}") from None

    def submit(self, context, fn, *args, on_progress=None):
        """Hand `fn(*args)` to the executor; refused when the call's deadline is already over."""
        remaining = context.time_remaining() if context is not None else None
        if remaining is not None and remaining < 0.01:
            raise Deadline("the call's deadline is already over; give it a longer deadline")
        return self.executor.submit(fn, *args, on_progress=on_progress)

    def follow(self, context, what: str, fn, *args):
        """`submit` then wait as `wait` does, yielding the task's progress `(stage, done, total)` each time
        it changes; the generator's return value is the task's result."""
        task = self.submit(context, fn, *args)
        context.add_callback(task.cancel)
        reported = None
        try:
            while True:
                finished, result = self._poll(task, context, what)
                # before returning: a task that ended between two polls may have progressed since the last
                if task.progress[0] and task.progress != reported:
                    reported = task.progress
                    yield reported
                if finished:
                    return result
        except (Deadline, Cancelled):
            task.cancel()
            raise

    def warm_searches(self) -> futures.Future:
        """Start the search processes and load the compiled search in them, in the background, once.

        Called when a song is analysed, the step before an animator's first Recommend, so that
        Recommend waits for neither the processes nor the search's code; a server nobody asks
        for a dance never starts them.
        """
        with self._lock:
            if self._warming is None:
                self._warming = self._searches.submit(
                    lambda: self.executor.map(worker.warm_search, range(max(1, self.cfg.workers))))
            return self._warming

    def search(self, context, what: str, fn, item):
        """`fn(item)` on the executor's long-lived processes (`Executor.map`), waited for as `wait` does.

        The long-lived processes keep what a search loads between calls, so the search is not a
        task of its own process. The request thread waits no longer than the call's deadline; a
        search whose client went away before it started is dropped (a started one ends on its own).
        """
        future = self._searches.submit(lambda: self.executor.map(fn, [item])[0])
        return self.wait(future, context, what)

    def shutdown(self) -> None:
        """Stop the searches' threads and the executor."""
        self._searches.shutdown(wait=False, cancel_futures=True)
        self.executor.shutdown()

    def run(self, context, what: str, fn, *args):
        """`submit` then `wait`: the result of heavy work the call waits for."""
        return self.wait(self.submit(context, fn, *args), context, what)

