"""The headless gRPC server: the servicers behind the token check, with health checking and reflection.

`build_server` starts one on a bound port, `serve` runs it until SIGINT or SIGTERM. Any
bind beyond loopback requires a token (service/server/config.py); docs/design/server.md
has the design.
"""

from __future__ import annotations

import hmac
import signal
import threading
from concurrent import futures
from pathlib import Path

import grpc
from grpc_health.v1 import health, health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection

from service.api import coactive_pb2 as pb
from service.api import coactive_pb2_grpc as rpc
from service.executor import Executor, make_executor
from service.server.admission import Admission
from service.server.characters import Characters
from service.server.choreographies import Choreographies, ChoreographyBook
from service.server.config import MAX_MESSAGE, Config, ConfigError, check_config, limits
from service.server.db import Store
from service.server.engine import Engine
from service.server.info import Server
from service.server.jobs import Jobs
from service.server.performances import Performances
from service.server.songs import Songs

SERVICES = ("Server", "Characters", "Songs", "Choreographies", "Performances", "Jobs")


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


def add_servicers(engine: Engine, server: grpc.Server) -> None:
    book = ChoreographyBook(engine)  # the choreographies' sessions, shared by editing and performing
    rpc.add_ServerServicer_to_server(Server(engine), server)
    rpc.add_CharactersServicer_to_server(Characters(engine), server)
    rpc.add_SongsServicer_to_server(Songs(engine), server)
    choreographies = Choreographies(engine, book)
    rpc.add_ChoreographiesServicer_to_server(choreographies, server)
    rpc.add_PerformancesServicer_to_server(Performances(engine, book, choreographies.tastes), server)
    rpc.add_JobsServicer_to_server(Jobs(engine), server)


def build_server(cfg: Config, db: Store | None = None, executor: Executor | None = None):
    """A started grpc.Server and its bound port (cfg.port 0 picks a free one).

    One bounded pool of `cfg.rpc_threads` request threads serves every call; `Admission`
    keeps the long calls of each kind under their limits, so the threads beyond those
    limits are always there for the short calls. grpc itself refuses calls beyond
    `cfg.max_concurrent_rpcs` with RESOURCE_EXHAUSTED instead of queueing them.
    """
    check_config(cfg)
    db = db or Store(sync="FULL" if cfg.fsync_every_edit else "NORMAL")
    db.interrupt_running_jobs()
    db.clear_temp()
    engine = Engine(cfg, db, executor or make_executor(cfg.workers, cfg.queue, cfg.ray))
    # the token check first, so a caller without the token takes no slot of a long call's kind
    interceptors = ([TokenInterceptor(cfg.token)] if cfg.token else []) + [Admission(limits(cfg))]
    server = grpc.server(futures.ThreadPoolExecutor(cfg.rpc_threads, thread_name_prefix="coactive-rpc"),
                         interceptors=interceptors, maximum_concurrent_rpcs=cfg.max_concurrent_rpcs,
                         options=[("grpc.max_receive_message_length", MAX_MESSAGE)])
    add_servicers(engine, server)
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
    server.engine.shutdown()
    return 0
