"""The headless gRPC service: a thin layer over the pipeline, the editing session and the store.

Every RPC checks its input, reads or writes the embedded store (service/db.py) and hands
heavy work (analysis, babble and move discovery, dance-policy training, performance) to
the executor, waiting for it no longer than the call's deadline. Errors become status
codes whose message says what to fix: INVALID_ARGUMENT for bad input, NOT_FOUND for an
unknown id, FAILED_PRECONDITION for a step out of order (a lock conflict, a missing
vocabulary), ABORTED for a stale version, RESOURCE_EXHAUSTED for an over-size upload or
a full queue, DEADLINE_EXCEEDED, UNAUTHENTICATED. Any bind beyond loopback requires a token.
"""

from __future__ import annotations

import functools
import hashlib
import hmac
import inspect
import ipaddress
import json
import os
import re
import shutil
import signal
import threading
import time
from collections import OrderedDict
from concurrent import futures
from dataclasses import dataclass, field
from pathlib import Path

import grpc
import numpy as np
from grpc_health.v1 import health, health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection

from service.dance import editing
from service import store
from service.server import worker
from service.api import coactive_pb2 as pb
from service.api import coactive_pb2_grpc as rpc
from service.body.character import MAX_FILE_BYTES
from service.server.db import NameTaken, Store
from service.executor import Busy, Cancelled, Executor, WorkerDied, make_executor
from service.server.worker import ServiceOptions

AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".mp3")
CHARACTER_FILENAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,127}$")
CHUNK = 256 * 1024
MAX_MESSAGE = 2 * MAX_FILE_BYTES + CHUNK  # a character upload: the file and its sidecar
SERVICES = ("Characters", "Songs", "Choreographies", "Performances", "Jobs")
JOB_STATES = {"queued": pb.JOB_STATE_QUEUED, "running": pb.JOB_STATE_RUNNING, "succeeded": pb.JOB_STATE_SUCCEEDED,
              "failed": pb.JOB_STATE_FAILED, "cancelled": pb.JOB_STATE_CANCELLED,
              "interrupted": pb.JOB_STATE_INTERRUPTED}
SESSIONS = 4096  # parsed sessions kept in memory, the least recently used dropped first
ENDED = ("succeeded", "failed", "cancelled", "interrupted")
RESUMABLE = ("failed", "cancelled", "interrupted")


class ConfigError(ValueError):
    """A server configuration that must not start (e.g. a public bind without a token)."""


@dataclass(frozen=True)
class Config:
    host: str = "127.0.0.1"
    port: int = 50051
    token: str | None = None
    cert: str | None = None  # PEM certificate chain; with key, serve TLS
    key: str | None = None
    max_upload_bytes: int = 200 * 1024 * 1024
    workers: int = 2  # worker processes for heavy work
    queue: int = 16  # heavy tasks waiting beyond those
    ray: str | None = None  # run heavy work on a Ray cluster: an address, "auto" or "local"
    rpc_threads: int = 32
    max_concurrent_rpcs: int = 128
    fsync_every_edit: bool = False  # the store's sync FULL instead of NORMAL (see service/db.py)
    options: ServiceOptions = field(default_factory=ServiceOptions)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_config(cfg: Config) -> None:
    if not is_loopback(cfg.host) and not cfg.token:
        raise ConfigError(f"refusing to listen on {cfg.host}: anything but loopback (127.0.0.1) needs a token; "
                          "give --token SECRET (or set COACTIVE_TOKEN) and send it as 'authorization: Bearer SECRET'")
    if bool(cfg.cert) != bool(cfg.key):
        raise ConfigError("TLS needs both --cert and --key")
    for path in (cfg.cert, cfg.key):
        if path and not Path(path).is_file():
            raise ConfigError(f"TLS file {path} does not exist")


# ---------------------------------------------------------------- errors


class NotFound(LookupError):
    pass


class Precondition(RuntimeError):
    pass


class TooLarge(RuntimeError):
    pass


class Deadline(RuntimeError):
    pass


def _status(e: BaseException) -> grpc.StatusCode:
    from exporters.usd import ExportError

    if isinstance(e, NotFound):
        return grpc.StatusCode.NOT_FOUND
    if isinstance(e, NameTaken):
        return grpc.StatusCode.ALREADY_EXISTS
    if isinstance(e, editing.StaleVersion):
        return grpc.StatusCode.ABORTED
    if isinstance(e, (editing.LockConflict, editing.NothingToUndo, Precondition)):
        return grpc.StatusCode.FAILED_PRECONDITION
    if isinstance(e, (Busy, TooLarge)):
        return grpc.StatusCode.RESOURCE_EXHAUSTED
    if isinstance(e, Deadline):
        return grpc.StatusCode.DEADLINE_EXCEEDED
    if isinstance(e, Cancelled):
        return grpc.StatusCode.CANCELLED
    if isinstance(e, ExportError):
        return grpc.StatusCode.INTERNAL
    if type(e).__name__ == "TrainingError" and type(e).__module__ == "service.learning.dance_policy":
        return grpc.StatusCode.FAILED_PRECONDITION  # e.g. a policy asked for that is not this character file's
    if isinstance(e, ValueError):  # EditError, AudioError, CharacterError
        return grpc.StatusCode.INVALID_ARGUMENT
    return grpc.StatusCode.INTERNAL


def handled(fn):
    """Turn the exceptions of an RPC (plain or streaming) into a status code and message."""
    def fail(context, e):
        code = _status(e)
        message = str(e) if code != grpc.StatusCode.INTERNAL else f"internal error: {type(e).__name__}: {e}"
        context.abort(code, message)

    if inspect.isgeneratorfunction(fn):
        @functools.wraps(fn)
        def stream(self, request, context):
            try:
                yield from fn(self, request, context)
            except grpc.RpcError:
                raise
            except Exception as e:
                fail(context, e)
        return stream

    @functools.wraps(fn)
    def unary(self, request, context):
        try:
            return fn(self, request, context)
        except grpc.RpcError:
            raise
        except Exception as e:
            fail(context, e)
    return unary


class TokenInterceptor(grpc.ServerInterceptor):
    """Calls must carry `authorization: Bearer TOKEN`; health checks need none."""

    def __init__(self, token: str):
        self.expected = f"Bearer {token}".encode()

    def intercept_service(self, continuation, details):
        if details.method.startswith("/grpc.health.v1.Health/"):
            return continuation(details)
        sent = dict(details.invocation_metadata).get("authorization")
        if sent is None:
            return self._deny(continuation(details), "this server needs a token: send metadata "
                                                     "'authorization: Bearer TOKEN'")
        if not hmac.compare_digest(sent.encode(), self.expected):
            return self._deny(continuation(details), "the token sent in 'authorization' is wrong; check it")
        return continuation(details)

    @staticmethod
    def _deny(handler, message):
        def abort(request, context):
            context.abort(grpc.StatusCode.UNAUTHENTICATED, message)

        if handler is None:
            return None
        if handler.request_streaming and handler.response_streaming:
            return grpc.stream_stream_rpc_method_handler(abort)
        if handler.request_streaming:
            return grpc.stream_unary_rpc_method_handler(abort)
        if handler.response_streaming:
            return grpc.unary_stream_rpc_method_handler(abort)
        return grpc.unary_unary_rpc_method_handler(abort)


# ---------------------------------------------------------------- shared state


class Engine:
    """What the servicers share: the store, the executor, the options and cached contexts."""

    def __init__(self, cfg: Config, db: Store, executor: Executor):
        self.cfg, self.db, self.executor = cfg, db, executor
        self.options = cfg.options
        self._lock = threading.Lock()
        self._vocabularies: dict[str, object] = {}
        self._characters: dict[str, object] = {}
        self._contexts: dict[tuple, editing.Context] = {}
        self.tasks: dict[str, object] = {}  # job id -> running Task

    def resolve(self, ref: str) -> tuple[str, str]:
        """(name, source) of a built-in's name or an uploaded character's name or id.

        `source` is what `character.load` takes in a worker: the built-in's name or the stored file.
        """
        from service.body import character as characters

        if ref in characters.builtin_names():
            return ref, ref
        row = self.db.character(ref) if ref else None
        if row is None:
            raise NotFound(f"unknown character {ref!r}; the built-ins are {', '.join(characters.builtin_names())}, "
                           "or upload your own with Characters.UploadCharacter and use its name or id")
        return row["name"], row["path"]

    def character(self, ref: str):
        """The validated character, loaded once per server (uploaded names never change their file)."""
        from service.body import character as characters

        name, source = self.resolve(ref)
        with self._lock:
            if name in self._characters:
                return self._characters[name]
        ch = characters.load(source)
        with self._lock:
            return self._characters.setdefault(name, ch)

    def song(self, song_id: str) -> dict:
        song = self.db.song(song_id) if song_id else None
        if song is None:
            raise NotFound(f"no song {song_id!r}; upload it with Songs.UploadSong and use the id it returns")
        return song

    def vocabulary(self, name: str):
        from service.dance.vocabulary import Vocabulary

        ch = self.character(name)
        with self._lock:
            if name in self._vocabularies:
                return self._vocabularies[name]
        if not worker.vocabulary_ready(ch, self.options):
            raise Precondition(f"{name} has no move vocabulary yet; start a JOB_KIND_VOCABULARY job for it "
                               "(Jobs.StartJob) and wait for it to succeed")
        vocab = Vocabulary.load(worker.vocabulary_folder(ch, self.options))
        with self._lock:
            return self._vocabularies.setdefault(name, vocab)

    def context(self, song_id: str, character: str, beam_width: int, seed: int) -> editing.Context:
        k = (song_id, character, beam_width, seed)
        with self._lock:
            if k in self._contexts:
                return self._contexts[k]
        analysis = self.db.analysis(song_id)
        if analysis is None:
            self.song(song_id)
            raise Precondition(f"song {song_id} is not analysed yet; call Songs.AnalyzeSong first")
        vocab = self.vocabulary(character)
        ctx = editing.Context(np.asarray(analysis["count_melody"]), np.asarray(analysis["count_segments"]),
                              vocab.features, vocab.graph, beam_width=beam_width, seed=seed)
        with self._lock:
            return self._contexts.setdefault(k, ctx)

    def wait(self, task, context, what: str):
        """The task's result, cancelling it when the call's deadline passes or the client goes away."""
        while True:
            remaining = context.time_remaining()
            if remaining is not None and remaining <= 0:
                task.cancel()
                raise Deadline(f"the deadline passed before {what} finished; give the call a longer deadline")
            if not context.is_active():
                task.cancel()
                raise Cancelled(f"the client went away during {what}")
            try:
                return task.result(timeout=min(0.25, remaining) if remaining is not None else 0.25)
            except futures.TimeoutError:
                continue
            except WorkerDied as e:
                raise RuntimeError(f"{what} failed: {e}") from None

    def submit(self, context, fn, *args, on_progress=None):
        remaining = context.time_remaining() if context is not None else None
        if remaining is not None and remaining < 0.01:
            raise Deadline("the call's deadline is already over; give it a longer deadline")
        return self.executor.submit(fn, *args, on_progress=on_progress)


# ---------------------------------------------------------------- servicers


def _range(pair) -> pb.Range:
    return pb.Range(low=float(pair[0]), high=float(pair[1]))


class Characters(rpc.CharactersServicer):
    def __init__(self, engine: Engine):
        self.engine = engine

    def _info(self, ch, char_id: str = "") -> pb.CharacterInfo:
        dofs = []
        for j in ch.joints:
            for k, name in enumerate(j.dof_names):
                dofs.append(pb.Dof(name=name, joint=j.name, limit=_range((j.lower[k], j.upper[k])),
                                   babble_angle=_range(j.babble_angle[k]), babble_velocity=_range(j.babble_velocity[k])))
        return pb.CharacterInfo(name=ch.name, description=ch.description, links=[l.name for l in ch.links],
                                joints=[j.name for j in ch.joints], dofs=dofs, total_mass=ch.total_mass,
                                vocabulary_ready=worker.vocabulary_ready(ch, self.engine.options),
                                id=char_id, builtin=not char_id, warnings=ch.warnings)

    def _described(self, ref: str) -> pb.CharacterInfo:
        row = self.engine.db.character(ref) if ref else None
        return self._info(self.engine.character(ref), row["id"] if row else "")

    @handled
    def ListCharacters(self, request, context):
        from service.body.character import builtin_names

        names = builtin_names() + [row["name"] for row in self.engine.db.characters()]
        return pb.ListCharactersResponse(characters=[self._described(n) for n in names])

    @handled
    def DescribeCharacter(self, request, context):
        return self._described(request.name)

    @handled
    def UploadCharacter(self, request, context):
        """Check the file as the CLI does, in a folder of its own, then store that folder whole."""
        from service.body import character as characters
        from service.body.importer import SUFFIXES, sidecar_path

        filename, data, sidecar = request.filename, request.data, request.sidecar
        suffixes = (".json", *SUFFIXES)
        if not filename or not CHARACTER_FILENAME.match(filename) or Path(filename).suffix.lower() not in suffixes:
            raise ValueError(f"filename {filename!r}: name the file as it is on disk, without folders, ending in "
                             f"{', '.join(suffixes)} (letters, digits, '.', '_' and '-' only)")
        for label, blob in (("the file", data), ("the sidecar", sidecar)):
            if len(blob) > characters.MAX_FILE_BYTES:
                raise TooLarge(f"{filename}: {label} is {len(blob)} bytes; this server takes character files up to "
                               f"{characters.MAX_FILE_BYTES} bytes")
        if sidecar and Path(filename).suffix.lower() == ".json":
            raise ValueError(f"{filename}: a sidecar goes with a URDF or MJCF file; put Coactive's extras in the "
                             "JSON itself")
        folder = self.engine.db.temp_file()
        folder.mkdir()
        try:
            path = folder / filename
            path.write_bytes(data)
            if sidecar:
                sidecar_path(path).write_bytes(sidecar)
            try:
                ch = characters.load(path)
            except characters.CharacterError as e:
                raise characters.CharacterError(str(e).replace(str(path), filename)) from None
            if ch.name in characters.builtin_names():
                raise ValueError(f"{filename}: {ch.name!r} is a built-in character's name; give yours another "
                                 "(URDF robot name, MJCF model, or the JSON's name)")
            digest = hashlib.sha256(data + b"\0sidecar\0" + sidecar).hexdigest()
            row = self.engine.db.add_character(ch.name, filename, folder, digest)
        finally:
            shutil.rmtree(folder, ignore_errors=True)
        return self._info(self.engine.character(row["id"]), row["id"])


def _check_audio(path: Path, filename: str) -> None:
    """A quick look at the received file: decodable audio with all the frames its header announces."""
    import soundfile as sf

    from service.music.analysis import AudioError, _wav_truncated

    try:
        info = sf.info(str(path))
    except (sf.LibsndfileError, RuntimeError) as e:
        raise AudioError(f"{filename} is not audio the server can decode ({e}); send a complete wav, flac, ogg "
                         "or mp3 file") from None
    if info.frames == 0:
        raise AudioError(f"{filename} holds no audio samples; export the song again")
    if _wav_truncated(path):
        raise AudioError(f"{filename} is truncated: the file ends before the audio its header announces; "
                         "export it again")


class Songs(rpc.SongsServicer):
    def __init__(self, engine: Engine):
        self.engine = engine

    @handled
    def UploadSong(self, request_iterator, context):
        db, limit = self.engine.db, self.engine.cfg.max_upload_bytes
        header, received, digest = None, 0, hashlib.sha256()
        tmp = None
        try:
            for message in request_iterator:
                if header is None:
                    if not message.HasField("header") or not message.header.filename:
                        raise ValueError("the first message of an upload must carry the header (filename and size)")
                    header = message.header
                    suffix = Path(header.filename).suffix.lower()
                    if suffix not in AUDIO_SUFFIXES:
                        raise ValueError(f"{header.filename}: songs must be {', '.join(AUDIO_SUFFIXES)} files")
                    if header.size <= 0:
                        raise ValueError(f"{header.filename}: the header's size must be the file's size in bytes")
                    if header.size > limit:
                        raise TooLarge(f"{header.filename} is {header.size} bytes; this server takes songs up to "
                                       f"{limit} bytes (shorten or compress it, e.g. to ogg)")
                    tmp = db.temp_file(suffix)
                    out = open(tmp, "wb")
                elif message.HasField("header"):
                    raise ValueError("only the first message of an upload may carry a header")
                received += len(message.chunk)
                if received > limit:
                    raise TooLarge(f"{header.filename}: more than {limit} bytes arrived; this server takes songs up "
                                   "to that size (shorten or compress it)")
                if received > header.size:
                    raise ValueError(f"{header.filename}: more bytes arrived than the {header.size} the header "
                                     "announced; send the file's true size")
                digest.update(message.chunk)
                out.write(message.chunk)
            if header is None:
                raise ValueError("the upload was empty; send a header, then the file in chunks")
            out.close()
            if received != header.size:
                raise ValueError(f"{header.filename}: the upload ended after {received} of {header.size} bytes; "
                                 "send the whole file")
            _check_audio(tmp, header.filename)
            song = db.add_song(Path(header.filename).name, tmp, received, digest.hexdigest())
            tmp = None
            return pb.Song(id=song["id"], filename=song["filename"], size=song["size"], sha256=song["sha256"])
        finally:
            if tmp is not None:
                if not out.closed:
                    out.close()
                tmp.unlink(missing_ok=True)

    @handled
    def AnalyzeSong(self, request, context):
        engine = self.engine
        song = engine.song(request.song_id)
        analysis = engine.db.analysis(song["id"])
        if analysis is None:
            task = engine.submit(context, worker.analyze_song, song["path"])
            analysis = engine.wait(task, context, "the analysis")
            engine.db.save_analysis(song["id"], analysis)
        segments = analysis["count_segments"]
        return pb.Analysis(
            song_id=song["id"], duration=analysis["duration"], tempo=analysis["tempo"], beats=analysis["beats"],
            eight_counts=[pb.EightCount(start=a, end=b, segment=s) for (a, b), s in zip(analysis["eight_counts"], segments)],
            melody_line=analysis["melody_line"], segments=analysis["segments"], json=json.dumps(analysis))


class Choreographies(rpc.ChoreographiesServicer):
    """Edits read the session parsed once and kept per choreography, and write it back guarded by its version."""

    def __init__(self, engine: Engine):
        self.engine = engine
        self._sessions: OrderedDict[str, editing.Session] = OrderedDict()  # the latest session of each choreography
        self._sessions_lock = threading.Lock()

    def _session(self, chor_id: str, version: int) -> editing.Session:
        """The session at `version` from the cache, or parsed from the store (then of whatever version it holds)."""
        with self._sessions_lock:
            cached = self._sessions.get(chor_id)
            if cached is not None and cached.version == version:
                self._sessions.move_to_end(chor_id)
                return cached
        session = editing.Session.from_dict(self._load(chor_id)["session"])
        self._remember(chor_id, session)
        return session

    def _remember(self, chor_id: str, session: editing.Session) -> None:
        with self._sessions_lock:
            cached = self._sessions.get(chor_id)
            if cached is None or cached.version <= session.version:
                self._sessions[chor_id] = session
                self._sessions.move_to_end(chor_id)
            while len(self._sessions) > SESSIONS:
                self._sessions.popitem(last=False)

    def _load(self, chor_id: str, session: bool = True) -> dict:
        chor = self.engine.db.choreography(chor_id, session) if chor_id else None
        if chor is None:
            raise NotFound(f"no choreography {chor_id!r}; make one with Choreographies.Recommend")
        return chor

    def _ctx(self, chor: dict) -> editing.Context:
        o = chor["options"]
        return self.engine.context(chor["song_id"], chor["character"], o["beam_width"], o["seed"])

    def _message(self, chor: dict, ctx: editing.Context, session: editing.Session) -> pb.Choreography:
        scored = editing.scored(session, ctx)
        message = pb.Choreography(
            id=chor["id"], song_id=chor["song_id"], character=chor["character"], version=session.version,
            moves=session.state.moves, locked=session.state.locked,
            total_score=scored.total_score, vocabulary_size=len(ctx.features),
            can_undo=bool(session.undo), can_redo=bool(session.redo))
        for c in scored.choices:  # add() and item writes: half the time of Choice(terms=...) per count
            terms = message.choices.add(move=c.move, score=c.score).terms
            for k, v in c.terms.items():
                terms[k] = v
        return message

    def _edit(self, request, op: str, args: dict, change):
        chor = self._load(request.choreography_id, session=False)
        editing.require_version(chor["version"], request.version)  # cheap refusal; the transaction checks again
        ctx = self._ctx(chor)
        new = change(self._session(chor["id"], chor["version"]), ctx)
        if not self.engine.db.commit_edit(chor["id"], op, {"version": request.version, **args}, request.version,
                                          new.to_dict()):  # another edit of this version was committed first
            editing.require_version(self._load(chor["id"], session=False)["version"], request.version)
            raise editing.StaleVersion(f"another edit of version {request.version} was accepted first; fetch the "
                                       "choreography again and reapply the edit")
        self._remember(chor["id"], new)
        return self._message(chor, ctx, new)

    def _search(self, chor: dict, beam: int, seed: int, locked: dict[int, int] | None = None) -> list[int]:
        """The beam search on one of the executor's long-lived processes, so it holds their GIL, not the server's."""
        engine = self.engine
        search = (engine.db.analysis_path(chor["song_id"]),
                  str(worker.vocabulary_folder(engine.character(chor["character"]), engine.options)), beam, seed,
                  locked or {})
        return engine.executor.map(worker.recommend_moves, [search])[0]

    @handled
    def Recommend(self, request, context):
        engine = self.engine
        song = engine.song(request.song_id)
        name, _ = engine.resolve(request.character)
        beam = request.beam_width or engine.options.beam_width
        if beam < 1 or beam > 256:
            raise ValueError(f"beam_width must be 1 to 256 (0 for the server's {engine.options.beam_width}), got {beam}")
        ctx = engine.context(song["id"], name, beam, request.seed)
        moves = self._search({"song_id": song["id"], "character": name}, beam, request.seed)
        session = editing.Session(1, editing.State(tuple(moves)))
        chor = engine.db.add_choreography(song["id"], name, {"beam_width": beam, "seed": request.seed},
                                          session.to_dict())
        self._remember(chor["id"], session)
        return self._message(chor, ctx, session)

    @handled
    def GetChoreography(self, request, context):
        chor = self._load(request.choreography_id, session=False)
        return self._message(chor, self._ctx(chor), self._session(chor["id"], chor["version"]))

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
            chor = self._load(request.choreography_id, session=False)
            return editing.rerecommend(session, ctx, request.version,
                                       lambda locked: self._search(chor, ctx.beam_width, ctx.seed, locked))

        return self._edit(request, "rerecommend", {}, change)

    @handled
    def Undo(self, request, context):
        return self._edit(request, "undo", {}, lambda s, ctx: editing.undo(s, request.version))

    @handled
    def Redo(self, request, context):
        return self._edit(request, "redo", {}, lambda s, ctx: editing.redo(s, request.version))

    @handled
    def Alternatives(self, request, context):
        chor = self._load(request.choreography_id, session=False)
        session = self._session(chor["id"], chor["version"])
        alts = editing.ranked_alternatives(session, self._ctx(chor), request.count, request.top or 5)
        return pb.AlternativesResponse(version=session.version, alternatives=[
            pb.Choice(move=a.move, score=a.score, terms=a.terms) for a in alts])


class Performances(rpc.PerformancesServicer):
    def __init__(self, engine: Engine, choreographies: Choreographies):
        self.engine, self.choreographies = engine, choreographies

    def _controller(self, name: str, mode: str) -> tuple[str, str]:
        """The server's policy file for the character's vocabulary ("" for none) and a tag of what may dance:
        the clock, or the policy file (the server's or the committed one) by its digest."""
        from service.learning.dance_policy import CONTROLLERS, POLICIES

        if mode not in CONTROLLERS:
            raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)} (empty for auto), got {mode!r}")
        if mode == "clock":
            return "", "clock"
        ch = self.engine.character(name)
        stored = worker.policy_path(self.engine.db.artifact(), ch, self.engine.options)
        file = stored if stored.is_file() else POLICIES / f"{ch.name}.pt"
        if not file.is_file():
            if mode == "policy":
                raise Precondition(f"{name} has no trained dance policy; start a JOB_KIND_DANCE_POLICY job for it "
                                   "(Jobs.StartJob), or perform with controller 'auto' or 'clock'")
            return "", "clock"
        digest = hashlib.sha256(file.read_bytes()).hexdigest()[:12]
        return (str(stored) if stored.is_file() else ""), f"{mode}-{digest}"

    @handled
    def Perform(self, request, context):
        engine = self.engine
        head = self.choreographies._load(request.choreography_id, session=False)
        if request.version and request.version != head["version"]:
            raise editing.StaleVersion(f"asked to perform version {request.version} but the choreography is at "
                                       f"version {head['version']}; fetch it again (or send version 0 for the latest)")
        chor = head
        session = self.choreographies._session(chor["id"], head["version"])
        if request.version and request.version != session.version:  # an edit landed between the two reads
            raise editing.StaleVersion(f"asked to perform version {request.version} but the choreography is now at "
                                       f"version {session.version}; fetch it again")
        fps = request.fps or engine.options.fps
        if not 1 <= fps <= 240:
            raise ValueError(f"fps must be 1 to 240 (0 for 30), got {fps}")
        song = engine.song(chor["song_id"])
        analysis = engine.db.analysis(song["id"])
        engine.vocabulary(chor["character"])
        policy, controller = self._controller(chor["character"], request.controller or "auto")
        folder = engine.db.artifact("performances", f"{chor['id']}-v{session.version}-{fps:g}-{controller}")
        usd = folder / f"{Path(song['filename']).stem}.usda"
        report_path = folder / "report.json"
        if not report_path.exists():
            work = engine.db.temp_file()
            work.mkdir()
            audio = work / song["filename"]
            try:
                os.link(song["path"], audio)
            except OSError:
                shutil.copyfile(song["path"], audio)
            options = ServiceOptions(**{**engine.options.__dict__, "fps": fps})
            task = engine.submit(context, worker.perform_dance, engine.resolve(chor["character"])[1], options, str(audio), analysis,
                                 list(session.state.moves), str(work / usd.name), policy, request.controller or "auto")
            try:
                report = engine.wait(task, context, "the performance")
                report.update(song=song["filename"], choreography_id=chor["id"], version=session.version)
                (work / "report.json").write_text(json.dumps(report, indent=1))
                folder.parent.mkdir(parents=True, exist_ok=True)
                try:
                    os.replace(work, folder)
                except OSError:  # another call finished the same performance first
                    pass
            finally:
                shutil.rmtree(work, ignore_errors=True)
        with open(usd, "rb") as f:
            while chunk := f.read(CHUNK):
                yield pb.PerformResponse(usda_chunk=chunk)
        yield pb.PerformResponse(report_json=report_path.read_text())


KINDS = {"vocabulary": pb.JOB_KIND_VOCABULARY, "discovery": pb.JOB_KIND_DISCOVERY,
         "dance-policy": pb.JOB_KIND_DANCE_POLICY}
METHODS = {pb.DISCOVERY_METHOD_UNSPECIFIED: "gan", pb.DISCOVERY_METHOD_GAN: "gan",
           pb.DISCOVERY_METHOD_RANDOM: "random"}
MAX_MOVES = 256
TRAIN_DEFAULTS = {"steps": 50_000, "checkpoint_every": 10_000, "validation_episodes": 2, "validation_beats": 32}


def job_request(request, options: ServiceOptions) -> tuple[str, dict]:
    """The job kind and its parameters, the server's defaults filled in; bad ones are INVALID_ARGUMENT."""
    kinds = {v: k for k, v in KINDS.items()}
    if request.kind not in kinds:
        raise ValueError(f"unknown job kind {request.kind}; use JOB_KIND_VOCABULARY (babble and move discovery), "
                         "JOB_KIND_DISCOVERY (move discovery by the GAN or random exploration) or "
                         "JOB_KIND_DANCE_POLICY (training the dance controller)")
    kind = kinds[request.kind]
    if kind == "vocabulary":
        return kind, {}
    if kind == "discovery":
        if request.method not in METHODS:
            raise ValueError(f"unknown discovery method {request.method}; use DISCOVERY_METHOD_GAN or "
                             "DISCOVERY_METHOD_RANDOM")
        count = request.count or options.moves
        if not 1 <= count <= MAX_MOVES:
            raise ValueError(f"count must be 1 to {MAX_MOVES} moves (0 for the server's {options.moves}), got {count}")
        budget = request.budget or 20 * count
        if budget < 1:
            raise ValueError(f"budget must be a positive number of physics validations (0 for 20 per move), "
                             f"got {budget}")
        return kind, {"method": METHODS[request.method], "count": count, "budget": budget, "seed": request.seed}
    params = {k: getattr(request, k) or v for k, v in TRAIN_DEFAULTS.items()}
    for k in ("steps", "checkpoint_every", "validation_episodes"):
        if params[k] < 1:
            raise ValueError(f"{k} must be at least 1 (0 for {TRAIN_DEFAULTS[k]}), got {params[k]}")
    if params["validation_beats"] not in worker.VALIDATION_LEVELS:
        raise ValueError(f"validation_beats must be 8, 16 or 32 (0 for 32), got {params['validation_beats']}")
    if request.validation_moves < 0:
        raise ValueError(f"validation_moves must be 0 or more, got {request.validation_moves}")
    from service.learning.dance_env import balance_problems

    for name, value, rule in balance_problems(request.balance_guard, request.balance_reflex):
        raise ValueError(f"{name} must be {rule}, got {value:g}")
    return kind, {**params, "seed": request.seed, "validation_moves": request.validation_moves,
                  "balance_guard": request.balance_guard, "balance_reflex": request.balance_reflex}


def _job_message(job: dict, record: dict) -> pb.Job:
    request = dict(record.get("request", {}))
    if "method" in request:
        request["method"] = pb.DISCOVERY_METHOD_GAN if request["method"] == "gan" else pb.DISCOVERY_METHOD_RANDOM
    result = record.get("result")
    message = pb.Job(id=job["id"], kind=KINDS[job["kind"]], character=job["character"],
                     state=JOB_STATES[job["state"]], stage=job["stage"], done=job["done"], total=job["total"],
                     message=job["message"], created=job["created"], updated=job["updated"],
                     request=pb.StartJobRequest(kind=KINDS[job["kind"]], character=job["character"], **request))
    if result and job["state"] == "succeeded":
        fields = {k: result[k] for k in ("artifact", "moves", "validations", "steps", "exported_steps",
                                         "validation_bas", "resumed_from") if k in result}
        message.result.CopyFrom(pb.JobResult(**fields, json=json.dumps(result)))
    return message


class Jobs(rpc.JobsServicer):
    """Long jobs run in the executor whatever happens to the call that started them.

    Each job's parameters and result are kept in artifacts/jobs/JOB_ID.json beside its
    checkpoint folder artifacts/jobs/JOB_ID/.
    """

    def __init__(self, engine: Engine):
        self.engine = engine
        self._lock = threading.Lock()

    def _job(self, job_id: str) -> dict:
        job = self.engine.db.job(job_id) if job_id else None
        if job is None:
            raise NotFound(f"no job {job_id!r}; list them with Jobs.ListJobs")
        return job

    def _record_path(self, job_id: str) -> Path:
        return self.engine.db.artifact("jobs", f"{job_id}.json")

    def _record(self, job_id: str) -> dict:
        path = self._record_path(job_id)
        return store.read_json(path) if path.exists() else {}

    def _message(self, job_id: str) -> pb.Job:
        return _job_message(self.engine.db.job(job_id), self._record(job_id))

    def _running(self, name: str, kind: str) -> list[dict]:
        return [j for j in self.engine.db.jobs()
                if j["character"] == name and j["kind"] == kind and j["state"] in ("queued", "running")]

    @handled
    def StartJob(self, request, context):
        engine = self.engine
        kind, params = job_request(request, engine.options)
        name, _ = engine.resolve(request.character)
        ch = engine.character(name)
        if kind == "dance-policy" and not worker.vocabulary_ready(ch, engine.options):
            raise Precondition(f"{name} has no move vocabulary yet, and a dance policy trains on it; start a "
                               "JOB_KIND_VOCABULARY job for it (Jobs.StartJob) and wait for it to succeed")
        with self._lock:
            running = self._running(name, kind)
            if running:
                job = running[0]
                if self._record(job["id"]).get("request", {}) == params:
                    return _job_message(job, self._record(job["id"]))
                raise Precondition(f"job {job['id']} ({kind}) of {name} is {job['state']} with other parameters; "
                                   "watch it (Jobs.WatchJob) or cancel it (Jobs.CancelJob) first")
            job = engine.db.add_job(kind, name)
            store.write_json(self._record_path(job["id"]), {"request": params})
            self._run(job)
        return self._message(job["id"])

    @handled
    def ResumeJob(self, request, context):
        engine = self.engine
        with self._lock:
            job = self._job(request.job_id)
            if job["state"] not in RESUMABLE:
                raise Precondition(f"job {job['id']} is {job['state']}; only an interrupted, cancelled or failed "
                                   "job can be resumed")
            running = self._running(job["character"], job["kind"])
            if running:
                raise Precondition(f"job {running[0]['id']} ({job['kind']}) of {job['character']} is "
                                   f"{running[0]['state']}; watch it instead (Jobs.WatchJob)")
            saved = worker.checkpoint_summary(str(self._checkpoints(job["id"])))
            engine.db.update_job(job["id"], state="queued",
                                 message=f"resumed from the checkpoint: {saved}" if saved else "resumed from the start")
            self._run(job)
        return self._message(job["id"])

    def _checkpoints(self, job_id: str) -> Path:
        return self.engine.db.artifact("jobs", job_id)

    def _work(self, job: dict) -> tuple:
        """The worker function and its arguments for a job of this kind."""
        engine, folder = self.engine, str(self._checkpoints(job["id"]))
        source = engine.resolve(job["character"])[1]
        params = self._record(job["id"]).get("request", {})
        if job["kind"] == "discovery":
            return (worker.discover_vocabulary, source, params["method"], params["count"], params["budget"],
                    params["seed"], folder)
        if job["kind"] == "dance-policy":
            return worker.train_dance_policy, source, engine.options, params, folder, str(Path(folder) / "policy.pt")
        return worker.build_vocabulary, source, engine.options, folder

    def _run(self, job: dict) -> None:
        """Hand the job to the executor; progress goes to the store, at most five writes a second."""
        engine, last = self.engine, [0.0]

        def progress(stage, done, total):
            now = time.monotonic()
            if now - last[0] > 0.2 or done >= total:
                last[0] = now
                engine.db.update_job(job["id"], state="running", stage=stage, done=done, total=total)

        try:
            task = engine.submit(None, *self._work(job), on_progress=progress)
        except Busy:
            engine.db.update_job(job["id"], state="failed", message="the server was busy; resume it later")
            raise
        engine.tasks[job["id"]] = task
        task.future.add_done_callback(lambda f: self._finished(job, f))

    def _finished(self, job: dict, future) -> None:
        job_id = job["id"]
        self.engine.tasks.pop(job_id, None)
        error = future.exception()
        if error is None:
            try:
                result, message = self._result(job, future.result())
            except Exception as e:  # the job must not stay "running"
                self.engine.db.update_job(job_id, state="failed", message=f"{type(e).__name__}: {e}")
                return
            record = self._record(job_id)
            store.write_json(self._record_path(job_id), {**record, "result": result})
            self.engine.db.update_job(job_id, state="succeeded", message=message)
        elif isinstance(error, Cancelled):
            self.engine.db.update_job(job_id, state="cancelled", message="cancelled; Jobs.ResumeJob goes on from its "
                                                                         "last checkpoint")
        else:
            self.engine.db.update_job(job_id, state="failed", message=f"{type(error).__name__}: {error}")

    def _result(self, job: dict, out: dict) -> tuple[dict, str]:
        """The stored result and the job's message; a trained policy becomes the character's policy here."""
        if job["kind"] == "discovery":
            message = f"{out['found']} moves by {out['method']} in {out['validations']} physics validations"
            if out["found"] < out["count"]:
                message += f" (of {out['count']} asked; raise the budget for more)"
            if out["resumed_validations"]:
                message += f"; resumed: {out['resumed_validations']} validations from the checkpoint"
            return {**out, "artifact": str(self._checkpoints(job["id"])), "moves": out["found"],
                    "resumed_from": out["resumed_validations"]}, message
        if job["kind"] == "dance-policy":
            ch = self.engine.character(job["character"])
            target = worker.policy_path(self.engine.db.artifact(), ch, self.engine.options)
            with store.atomic_path(target) as tmp:
                shutil.copyfile(out["policy"], tmp)
            message = (f"{out['steps']} steps; exported the checkpoint of step {out['exported_steps']} (validation "
                       f"BAS {out['validation_bas']:.3f}, {out['validation_falls']} falls); Perform dances "
                       f"{job['character']} with it")
            if out["resumed_steps"]:
                message += f"; resumed from the checkpoint of step {out['resumed_steps']}"
            return {**out, "artifact": out["policy"], "resumed_from": out["resumed_steps"]}, message
        message = f"{out['vocabulary_size']} moves{' (cached)' if out['cached'] else ''}"
        resumed = out["resumed"]
        if resumed:
            message += (f"; resumed: {resumed['babble_episodes']} babble episodes from the checkpoint, "
                        f"{resumed['babble_run']} run{', coactivations from the checkpoint' if resumed.get('coactivations') else ''}")
        return {"moves": out["vocabulary_size"], "cached": out["cached"], "resumed": resumed}, message

    @handled
    def WatchJob(self, request, context):
        job = self._job(request.job_id)
        last = None
        while context.is_active():
            key = (job["state"], job["stage"], job["done"], job["updated"])
            if key != last:
                last = key
                yield _job_message(job, self._record(job["id"]))
            if job["state"] in ENDED:
                return
            time.sleep(0.1)
            job = self.engine.db.job(job["id"])

    @handled
    def CancelJob(self, request, context):
        job = self._job(request.job_id)
        task = self.engine.tasks.get(job["id"])
        if job["state"] in ENDED or task is None:
            raise Precondition(f"job {job['id']} has already ended ({job['state']}); nothing to cancel")
        task.cancel()
        try:
            task.future.exception(timeout=10)
        except futures.TimeoutError:
            pass
        deadline = time.monotonic() + 2
        while self.engine.db.job(job["id"])["state"] not in ENDED and time.monotonic() < deadline:
            time.sleep(0.02)
        return self._message(job["id"])

    @handled
    def ListJobs(self, request, context):
        return pb.ListJobsResponse(jobs=[_job_message(j, self._record(j["id"])) for j in self.engine.db.jobs()])

    @handled
    def GetJob(self, request, context):
        return self._message(self._job(request.job_id)["id"])


# ---------------------------------------------------------------- the server


def build_server(cfg: Config, db: Store | None = None, executor: Executor | None = None):
    """A started grpc.Server and its bound port (cfg.port 0 picks a free one)."""
    check_config(cfg)
    db = db or Store(sync="FULL" if cfg.fsync_every_edit else "NORMAL")
    db.interrupt_running_jobs()
    db.clear_temp()
    engine = Engine(cfg, db, executor or make_executor(cfg.workers, cfg.queue, cfg.ray))
    interceptors = [TokenInterceptor(cfg.token)] if cfg.token else []
    server = grpc.server(futures.ThreadPoolExecutor(cfg.rpc_threads, thread_name_prefix="coactive-rpc"),
                         interceptors=interceptors, maximum_concurrent_rpcs=cfg.max_concurrent_rpcs,
                         options=[("grpc.max_receive_message_length", MAX_MESSAGE)])
    choreographies = Choreographies(engine)
    rpc.add_CharactersServicer_to_server(Characters(engine), server)
    rpc.add_SongsServicer_to_server(Songs(engine), server)
    rpc.add_ChoreographiesServicer_to_server(choreographies, server)
    rpc.add_PerformancesServicer_to_server(Performances(engine, choreographies), server)
    rpc.add_JobsServicer_to_server(Jobs(engine), server)
    health_servicer = health.HealthServicer()
    health_pb2_grpc.add_HealthServicer_to_server(health_servicer, server)
    names = [pb.DESCRIPTOR.services_by_name[s].full_name for s in SERVICES]
    reflection.enable_server_reflection(names + [health.SERVICE_NAME, reflection.SERVICE_NAME], server)
    address = f"{cfg.host}:{cfg.port}" if ":" not in cfg.host else f"[{cfg.host.strip('[]')}]:{cfg.port}"
    if cfg.cert:
        creds = grpc.ssl_server_credentials([(Path(cfg.key).read_bytes(), Path(cfg.cert).read_bytes())])
        port = server.add_secure_port(address, creds)
    else:
        port = server.add_insecure_port(address)
    if port == 0:
        raise ConfigError(f"cannot listen on {address}: the port is taken or the host is not this machine's")
    server.start()
    for name in [""] + names:
        health_servicer.set(name, health_pb2.HealthCheckResponse.SERVING)
    server.engine = engine
    return server, port


def serve(cfg: Config) -> int:
    """Run until SIGINT or SIGTERM; prints the address it listens on (flushed, for scripts)."""
    server, port = build_server(cfg)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    scheme = "tls" if cfg.cert else "insecure"
    print(f"coactive serving on {cfg.host}:{port} ({scheme}{', token required' if cfg.token else ''}); "
          f"store {server.engine.db.root}", flush=True)
    stop.wait()
    server.stop(grace=5).wait()
    server.engine.executor.shutdown()
    return 0
