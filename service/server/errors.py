"""Exceptions to gRPC status codes, in one place; the message says what to fix.

INVALID_ARGUMENT for bad input, NOT_FOUND for an unknown id, ALREADY_EXISTS for a name
taken, FAILED_PRECONDITION for a step out of order (a lock conflict, a missing vocabulary),
ABORTED for a stale version, RESOURCE_EXHAUSTED for an over-size upload or a full queue,
DEADLINE_EXCEEDED, CANCELLED; anything else is INTERNAL and names the exception.
"""

from __future__ import annotations

import functools
import inspect

import grpc

from exporters.usd import ExportError
from service.dance import editing
from service.dance.controller import ControllerError
from service.executor import Busy, Cancelled
from service.server.db import NameTaken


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
    ((editing.LockConflict, editing.NothingToUndo, Precondition), grpc.StatusCode.FAILED_PRECONDITION),
    ((Busy, TooLarge), grpc.StatusCode.RESOURCE_EXHAUSTED),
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


def handled(fn):
    """Turn the exceptions of an RPC (plain or streaming) into a status code and message."""
    def fail(context, e):
        code = status_code(e)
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
