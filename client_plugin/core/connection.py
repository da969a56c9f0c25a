"""A connection to a Coactive server: the stubs on one channel, the token, deadlines and retries.

Every call has a deadline and is retried with exponential backoff while the server is
UNAVAILABLE (it may be starting); every other failure becomes a `CoactiveError` carrying
the server's status and message as it gave them, for the client to show.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc

from .api import coactive_pb2 as pb
from .api import coactive_pb2_grpc as rpc

DEADLINE = 60.0  # seconds for a call that does no heavy work
HEAVY_DEADLINE = 3600.0  # seconds for analysis, search, performance and jobs
RETRIES = 4
BACKOFF = 0.25  # seconds before the first retry; doubles each time


class CoactiveError(RuntimeError):
    """A call failed; `code` is the gRPC status name ("NOT_FOUND", ...) and the message says what to do."""

    def __init__(self, message: str, code: str = "UNKNOWN"):
        super().__init__(message)
        self.code = code


class Cancelled(CoactiveError):
    """The user cancelled the work."""

    def __init__(self, what: str):
        super().__init__(f"{what}: cancelled", "CANCELLED")


class StaleVersion(CoactiveError):
    """Someone else edited the choreography first; the client's copy was refreshed, nothing overwritten."""


def error_of(e: grpc.RpcError, what: str) -> CoactiveError:
    """The CoactiveError of a failed call, with the server's own message."""
    code = e.code() if hasattr(e, "code") else grpc.StatusCode.UNKNOWN
    details = (e.details() if hasattr(e, "details") else "") or str(e)
    if code == grpc.StatusCode.UNAVAILABLE:
        return CoactiveError(f"{what}: the server is not reachable ({details}); check the address and that "
                             "`coactive serve` runs there", code.name)
    if code == grpc.StatusCode.UNAUTHENTICATED:
        return CoactiveError(f"{what}: {details} (set the token in the add-on's preferences)", code.name)
    if code == grpc.StatusCode.DEADLINE_EXCEEDED:
        return CoactiveError(f"{what}: the server did not answer in time ({details})", code.name)
    if code == grpc.StatusCode.CANCELLED:
        return CoactiveError(f"{what}: cancelled", code.name)
    return CoactiveError(f"{what}: {details}", code.name)


@dataclass(frozen=True)
class ServerStatus:
    """What Connect shows: the health check's answer and the server's version."""

    address: str
    health: str  # "SERVING", "NOT_SERVING", ...
    version: str
    api: str
    fps: float
    controllers: tuple[str, ...]


@dataclass
class Connection:
    """The stubs on one channel, the call metadata (the token) and the retry policy."""

    address: str
    token: str = ""
    ca: str = ""  # a PEM certificate file for a TLS server; empty for a plain loopback one
    retries: int = RETRIES
    backoff: float = BACKOFF
    channel: grpc.Channel = field(init=False, repr=False)

    def __post_init__(self):
        if not self.address.strip():
            raise CoactiveError("no server address; set one (host:port) in the add-on's preferences",
                                "INVALID_ARGUMENT")
        if self.ca:
            creds = grpc.ssl_channel_credentials(Path(self.ca).read_bytes())
            self.channel = grpc.secure_channel(self.address, creds)
        else:
            self.channel = grpc.insecure_channel(self.address)
        self.metadata = (("authorization", f"Bearer {self.token}"),) if self.token else ()
        self.server = rpc.ServerStub(self.channel)
        self.characters = rpc.CharactersStub(self.channel)
        self.songs = rpc.SongsStub(self.channel)
        self.choreographies = rpc.ChoreographiesStub(self.channel)
        self.performances = rpc.PerformancesStub(self.channel)
        self.jobs = rpc.JobsStub(self.channel)
        self.health = health_pb2_grpc.HealthStub(self.channel)

    def call(self, method, request, what: str, timeout: float = DEADLINE, work=None):
        """`method(request)` within `timeout` seconds, retried while the server is UNAVAILABLE.

        `request` may be a callable making the request (a client stream is made anew for each try).
        With `work` (a tasks.Work) the call is made as a future that cancelling the work cancels.
        Raises CoactiveError with the server's message on any other failure, Cancelled when cancelled.
        """
        for attempt in range(self.retries + 1):
            message = request() if callable(request) else request
            try:
                if work is None:
                    return method(message, timeout=timeout, metadata=self.metadata)
                work.check()
                future = method.future(message, timeout=timeout, metadata=self.metadata)
                work.on_cancel(future.cancel)
                return future.result()
            except grpc.FutureCancelledError:
                raise Cancelled(what) from None
            except grpc.RpcError as e:
                if work is not None and work.cancelled:
                    raise Cancelled(what) from None
                if e.code() != grpc.StatusCode.UNAVAILABLE or attempt == self.retries:
                    raise error_of(e, what) from None
                time.sleep(self.backoff * 2 ** attempt)

    def stream(self, method, request, timeout: float = HEAVY_DEADLINE):
        """A server stream's call object: iterate it for the messages, `cancel()` it to stop."""
        return method(request, timeout=timeout, metadata=self.metadata)

    def close(self) -> None:
        self.channel.close()


def status(conn: Connection) -> ServerStatus:
    """The server's health and version; CoactiveError when it cannot be reached or refuses the token."""
    try:
        health = conn.health.Check(health_pb2.HealthCheckRequest(), timeout=10)
    except grpc.RpcError as e:
        raise error_of(e, f"connecting to {conn.address}") from None
    info = conn.call(conn.server.GetServerInfo, pb.GetServerInfoRequest(), f"connecting to {conn.address}",
                     timeout=10)
    return ServerStatus(conn.address, health_pb2.HealthCheckResponse.ServingStatus.Name(health.status),
                        info.version, info.api, info.fps, tuple(info.controllers))
