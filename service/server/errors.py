"""Exceptions to gRPC status codes, in one place; the message says what to fix.

INVALID_ARGUMENT for bad input, NOT_FOUND for an unknown id, ALREADY_EXISTS for a name
taken, FAILED_PRECONDITION for a step out of order (a lock conflict, a missing vocabulary),
ABORTED for a stale version, RESOURCE_EXHAUSTED for an over-size upload, a full queue or
store, DEADLINE_EXCEEDED, CANCELLED; anything else is INTERNAL, named by its type only (its
words go to the server's log). No message quotes a server path.
"""

from __future__ import annotations

import functools
import inspect
import logging
import tempfile

import grpc

from exporters.usd import ExportError
from service.dance import editing
from service.dance.controller import ControllerError
from service.executor import Busy, Cancelled
from service import store
from service.server.db import InUse, NameTaken, QuotaExceeded

log = logging.getLogger("coactive.server")
MAX_DETAILS = 1000  # characters of a status message; grpc's metadata limit refuses much longer ones


class NotFound(LookupError):
    pass


class Precondition(RuntimeError):
    pass


class TooLarge(RuntimeError):
    pass


class Deadline(RuntimeError):
    pass


CODES = (  # the first row whose types the exception is an instance of gives its code
    ((NotFound,), grpc.StatusCode.NOT_FOUND),
    ((NameTaken,), grpc.StatusCode.ALREADY_EXISTS),
    ((editing.StaleVersion,), grpc.StatusCode.ABORTED),
    ((editing.LockConflict, editing.NothingToUndo, Precondition, InUse), grpc.StatusCode.FAILED_PRECONDITION),
    ((Busy, TooLarge, QuotaExceeded), grpc.StatusCode.RESOURCE_EXHAUSTED),
    ((Deadline,), grpc.StatusCode.DEADLINE_EXCEEDED),
    ((Cancelled,), grpc.StatusCode.CANCELLED),
    ((ExportError,), grpc.StatusCode.INTERNAL),  # a ValueError, but the server wrote the clip: not the caller's
    ((ControllerError,), grpc.StatusCode.FAILED_PRECONDITION),  # e.g. a policy asked for that is not this character's
    ((ValueError,), grpc.StatusCode.INVALID_ARGUMENT),  # EditError, AudioError, CharacterError
)


def status_code(e: BaseException) -> grpc.StatusCode:
    for types, code in CODES:
        if isinstance(e, types):
            return code
    return grpc.StatusCode.INTERNAL


def details(e: BaseException, code: grpc.StatusCode) -> str:
    """The status message of `e`: its words with no server path, at most MAX_DETAILS characters.

    A server path tells a client nothing it can use and an attacker something; an INTERNAL
    error's own words are the server's (they go to its log), the client learns its type.
    A message cut short keeps its start (the cause) and its end (what to do).
    """
    if code == grpc.StatusCode.INTERNAL:
        return (f"internal error ({type(e).__name__}); this is the server's fault, not the request's: its log has "
                "the details")
    message = str(e)
    for root in {str(store.home()), tempfile.gettempdir()}:
        message = message.replace(root, "<server>")
    if len(message) > MAX_DETAILS:
        half = MAX_DETAILS // 2 - 3
        message = f"{message[:half]} ... {message[-half:]}"
    return message


def handled(fn):
    """Turn the exceptions of an RPC (plain or streaming) into a status code and message."""
    def fail(context, e):
        code = status_code(e)
        if code == grpc.StatusCode.INTERNAL:
            log.error("%s failed", fn.__name__, exc_info=e)
        context.abort(code, details(e, code))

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
