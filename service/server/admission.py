"""Admission: long calls cannot take every request thread, and no request is read past its limits.

The server's request threads are one bounded pool. Calls that hold a thread for long
(streams that wait on a job or a health status, uploads, calls that wait on heavy work,
reflection streams) are counted per kind, and a call beyond its kind's limit is refused at
once with RESOURCE_EXHAUSTED. `check_config` requires more threads than all the limits
together, so the short calls (health checks, describe, get, edits) always find a thread.
A request that does not parse is INVALID_ARGUMENT, not grpc's own INTERNAL. An upload's
messages are read with an idle timeout and a total-time limit (`paced`).
"""

from __future__ import annotations

import queue
import threading
import time

import grpc

from service.server.errors import Deadline

# The kinds of calls that hold a request thread for long, by full method name.
KINDS = {
    "/coactive.v1.Jobs/WatchJob": "watch",
    "/grpc.health.v1.Health/Watch": "watch",
    "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo": "reflection",
    "/grpc.reflection.v1.ServerReflection/ServerReflectionInfo": "reflection",
    "/coactive.v1.Songs/UploadSong": "upload",
    "/coactive.v1.Characters/UploadCharacter": "upload",
    "/coactive.v1.Songs/AnalyzeSong": "heavy",
    "/coactive.v1.Choreographies/Recommend": "heavy",
    "/coactive.v1.Choreographies/Rerecommend": "heavy",
    "/coactive.v1.Choreographies/AdjustBeats": "heavy",
    "/coactive.v1.Performances/Perform": "heavy",
    "/coactive.v1.Jobs/CancelJob": "heavy",
    "/coactive.v1.Jobs/GetGaitClip": "heavy",  # a stream a slow reader can hold open
}

# What a refusal calls each kind, and the serve flag that sets its limit.
LABELS = {
    "watch": ("streams waiting on a job or a health status (Jobs.WatchJob, Health.Watch)", "--max-watch-streams"),
    "reflection": ("reflection streams", "--max-reflection-streams"),
    "upload": ("uploads (Songs.UploadSong, Characters.UploadCharacter)", "--max-uploads"),
    "heavy": ("calls waiting on heavy work (analysis, search, performance, a gait clip, cancelling a job)", "--max-heavy-calls"),
}

MALFORMED = object()  # what a request that does not parse becomes, so the call can refuse it by name


def safe_deserializer(deserialize):
    """`deserialize`, answering MALFORMED instead of raising: grpc would answer INTERNAL for the client's bytes."""
    if deserialize is None:
        return None

    def parse(data: bytes):
        try:
            return deserialize(data)
        except Exception:
            return MALFORMED
    return parse


class Malformed(ValueError):
    """A request message that does not parse as its method's request type."""

    def __init__(self):
        super().__init__("the request message does not parse as this method's request type; send it with the "
                         "coactive.v1 stubs of this server")


def _refuse_malformed(context) -> None:
    context.abort(grpc.StatusCode.INVALID_ARGUMENT, str(Malformed()))


def _checked_requests(requests):
    for request in requests:
        if request is MALFORMED:
            raise Malformed()
        yield request


class Admission(grpc.ServerInterceptor):
    """Counts the long calls per kind, refusing beyond each kind's limit; refuses requests that do not parse.

    Parameters
    ----------
    limits : dict
        The most calls of each kind of `KINDS` running at once ("watch", "reflection",
        "upload", "heavy"). A kind's slot is taken when its handler starts and given
        back when the handler returns, so the limit bounds the threads a kind holds.
    """

    def __init__(self, limits: dict[str, int]):
        self.limits = dict(limits)
        self._slots = {kind: threading.BoundedSemaphore(n) for kind, n in self.limits.items()}

    def intercept_service(self, continuation, details):
        handler = continuation(details)
        if handler is None:
            return None
        kind = KINDS.get(details.method)
        return self._wrap(handler, kind)

    def _take(self, kind, context) -> bool:
        """Take a slot of `kind` (True), or refuse the call with RESOURCE_EXHAUSTED; no kind needs none (False)."""
        if kind is None:
            return False
        if not self._slots[kind].acquire(blocking=False):
            label, flag = LABELS[kind]
            context.abort(grpc.StatusCode.RESOURCE_EXHAUSTED,
                          f"this server already runs {self.limits[kind]} {label}, its limit ({flag}); close one of "
                          "yours or retry in a moment")
        return True

    def _wrap(self, handler, kind):
        slots = self._slots

        def unary_request(behavior):
            def call(request, context):
                if request is MALFORMED:
                    _refuse_malformed(context)
                held = self._take(kind, context)
                try:
                    return behavior(request, context)
                finally:
                    if held:
                        slots[kind].release()
            return call

        def streamed_request(behavior):
            def call(requests, context):
                held = self._take(kind, context)
                try:
                    return behavior(_checked_requests(requests), context)
                except Malformed as e:  # a servicer's own `handled` answers it first; health and reflection do not
                    context.abort(grpc.StatusCode.INVALID_ARGUMENT, str(e))
                finally:
                    if held:
                        slots[kind].release()
            return call

        def streamed_response(behavior, requests_streamed):
            def call(request, context):  # a generator: the slot is held while grpc reads it
                if not requests_streamed and request is MALFORMED:
                    _refuse_malformed(context)
                held = self._take(kind, context)
                try:
                    yield from behavior(_checked_requests(request) if requests_streamed else request, context)
                except Malformed as e:
                    context.abort(grpc.StatusCode.INVALID_ARGUMENT, str(e))
                finally:
                    if held:
                        slots[kind].release()
            return call

        options = dict(request_deserializer=safe_deserializer(handler.request_deserializer),
                       response_serializer=handler.response_serializer)
        if handler.request_streaming and handler.response_streaming:
            return grpc.stream_stream_rpc_method_handler(streamed_response(handler.stream_stream, True), **options)
        if handler.request_streaming:
            return grpc.stream_unary_rpc_method_handler(streamed_request(handler.stream_unary), **options)
        if handler.response_streaming:
            return grpc.unary_stream_rpc_method_handler(streamed_response(handler.unary_stream, False), **options)
        return grpc.unary_unary_rpc_method_handler(unary_request(handler.unary_unary), **options)


_END = object()


def paced(messages, idle: float, total: float, what: str = "the upload"):
    """The messages of a client stream, ended with Deadline when none arrives for `idle` seconds or the
    whole stream takes longer than `total`.

    grpc's request iterator blocks its thread until a message comes; a client that sends a
    header and then nothing would hold the thread for as long as it likes. A reader thread
    takes the messages and the handler waits for each no longer than the limits allow;
    when the handler ends, its call ends, and the reader's wait ends with it.

    Parameters
    ----------
    messages : iterator
        The call's request iterator.
    idle, total : float
        Seconds the stream may go without a message, and seconds it may take in all.
    what : str
        The stream in words, for the message.
    """
    box: queue.Queue = queue.Queue(maxsize=8)
    stop = threading.Event()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                box.put(item, timeout=0.5)
                return True
            except queue.Full:
                continue
        return False

    def read():
        try:
            for message in messages:
                if not put((message, None)):
                    return
            put((_END, None))
        except Exception as e:  # the client cancelled, or a request did not parse: the handler raises it
            put((_END, e))

    threading.Thread(target=read, name="coactive-upload-reader", daemon=True).start()
    ends = time.monotonic() + total
    try:
        while True:
            left = ends - time.monotonic()
            try:
                if left <= 0:
                    raise queue.Empty
                message, error = box.get(timeout=min(idle, left))
            except queue.Empty:
                if time.monotonic() >= ends:
                    raise Deadline(f"{what} took longer than this server's limit of {total:g} s; send the file "
                                   "faster, or a smaller one") from None
                raise Deadline(f"no data of {what} arrived for {idle:g} s; send the file without pauses") from None
            if message is _END:
                if error is not None:
                    raise error
                return
            yield message
    finally:
        stop.set()
