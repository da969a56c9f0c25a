"""Server: what a client shows when it connects (the version and what the server offers)."""

from __future__ import annotations

from importlib import metadata

from service.api import coactive_pb2 as pb
from service.api import coactive_pb2_grpc as rpc
from service.dance.controller import CONTROLLERS
from service.server.engine import Engine
from service.server.errors import handled


def version() -> str:
    """The installed coactive package's version ("unknown" when run from a tree that was never installed)."""
    try:
        return metadata.version("coactive")
    except metadata.PackageNotFoundError:
        return "unknown"


class Server(rpc.ServerServicer):
    def __init__(self, engine: Engine):
        self.engine = engine

    @handled
    def GetServerInfo(self, request, context):
        return pb.ServerInfo(version=version(), api=pb.DESCRIPTOR.package, workers=self.engine.cfg.workers,
                             controllers=list(CONTROLLERS), fps=self.engine.options.fps)
