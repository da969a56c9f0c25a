"""What the servicers share: the store, the executor, the options, and the contexts cached per server.

Heavy work goes to the executor through `submit` and is waited for with `wait`, no longer
than the call's deadline and no longer than its client stays.
"""

from __future__ import annotations

import threading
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


class Engine:
    """The store, the executor, the options and the characters, vocabularies and contexts loaded once."""

    def __init__(self, cfg: Config, db: Store, executor: Executor):
        self.cfg, self.db, self.executor = cfg, db, executor
        self.options = cfg.options
        self._lock = threading.Lock()
        self._vocabularies: dict[str, object] = {}
        self._characters: dict[str, object] = {}
        self._contexts: dict[tuple, editing.Context] = {}
        self._analyses: dict[str, dict] = {}
        self.tasks: dict[str, object] = {}  # job id -> running Task

    def resolve(self, ref: str) -> tuple[str, str]:
        """(name, source) of a built-in's name or an uploaded character's name or id.

        `source` is what `character.load` takes in a worker: the built-in's name or the stored file.
        """
        if ref in builtin_names():
            return ref, ref
        row = self.db.character(ref) if ref else None
        if row is None:
            raise NotFound(f"unknown character {ref!r}; the built-ins are {', '.join(builtin_names())}, "
                           "or upload your own with Characters.UploadCharacter and use its name or id")
        return row["name"], row["path"]

    def character(self, ref: str):
        """The validated character, loaded once per server (uploaded names never change their file)."""
        name, source = self.resolve(ref)
        with self._lock:
            if name in self._characters:
                return self._characters[name]
        ch = load_character(source)
        with self._lock:
            return self._characters.setdefault(name, ch)

    def song(self, song_id: str) -> dict:
        song = self.db.song(song_id) if song_id else None
        if song is None:
            raise NotFound(f"no song {song_id!r}; upload it with Songs.UploadSong and use the id it returns")
        return song

    def vocabulary_ready(self, ch) -> bool:
        return worker.vocabulary_ready(ch, self.options)

    def vocabulary(self, name: str) -> Vocabulary:
        ch = self.character(name)
        with self._lock:
            if name in self._vocabularies:
                return self._vocabularies[name]
        if not self.vocabulary_ready(ch):
            raise Precondition(f"{name} has no move vocabulary yet; start a JOB_KIND_VOCABULARY job for it "
                               "(Jobs.StartJob) and wait for it to succeed")
        vocab = Vocabulary.load(worker.vocabulary_folder(ch, self.options))
        with self._lock:
            return self._vocabularies.setdefault(name, vocab)

    def analysis(self, song_id: str, path: str | None = None) -> dict:
        """The song's stored analysis, or the one at `path` (a choreography's adjusted beats), read once."""
        path = path or self.db.analysis_path(song_id)
        if path is None:
            self.song(song_id)
            raise Precondition(f"song {song_id} is not analysed yet; call Songs.AnalyzeSong first")
        with self._lock:
            if path in self._analyses:
                return self._analyses[path]
        analysis = store.read_json(path)
        with self._lock:
            if len(self._analyses) >= 256:
                self._analyses.clear()
            return self._analyses.setdefault(path, analysis)

    def context(self, song_id: str, name: str, beam_width: int, seed: int,
                analysis_path: str | None = None) -> editing.Context:
        k = (song_id, name, beam_width, seed, analysis_path)
        with self._lock:
            if k in self._contexts:
                return self._contexts[k]
        analysis = self.analysis(song_id, analysis_path)
        vocab = self.vocabulary(name)
        ctx = editing.Context(np.asarray(analysis["count_melody"]), np.asarray(analysis["count_segments"]),
                              vocab.features, vocab.graph, beam_width=beam_width, seed=seed)
        with self._lock:
            return self._contexts.setdefault(k, ctx)

    def policy_path(self, ch) -> Path:
        """Where the server keeps the character's trained dance policy (a file that may not exist yet)."""
        return worker.policy_path(self.db.artifact(), ch, self.options)

    def wait(self, task, context, what: str):
        """The task's result, cancelling it when the call's deadline passes or the client goes away."""
        while True:
            finished, result = self._poll(task, context, what)
            if finished:
                return result

    def _poll(self, task, context, what: str, seconds: float = 0.25) -> tuple[bool, object]:
        """Wait up to `seconds` for the task: (True, its result), or (False, None) while it runs; raises
        Deadline or Cancelled (cancelling the task) when the call's deadline passes or its client goes away."""
        remaining = context.time_remaining()
        if remaining is not None and remaining <= 0:
            task.cancel()
            raise Deadline(f"the deadline passed before {what} finished; give the call a longer deadline")
        if not context.is_active():
            task.cancel()
            raise Cancelled(f"the client went away during {what}")
        try:
            return True, task.result(timeout=min(seconds, remaining) if remaining is not None else seconds)
        except futures.TimeoutError:
            return False, None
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
        shown = None
        while True:
            finished, result = self._poll(task, context, what)
            if finished:
                return result
            if task.progress[0] and task.progress != shown:
                shown = task.progress
                yield shown

    def run(self, context, what: str, fn, *args):
        """`submit` then `wait`: the result of heavy work the call waits for."""
        return self.wait(self.submit(context, fn, *args), context, what)

