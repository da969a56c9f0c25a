"""The server's configuration: what it listens on, what it requires of callers, how much it takes.

`check_config` refuses a configuration that must not start; any bind beyond loopback needs a token.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass, field
from pathlib import Path

from service.body.character import MAX_FILE_BYTES
from service.server.worker import ServiceOptions

CHUNK = 256 * 1024  # bytes of one streamed message
MAX_MESSAGE = 2 * MAX_FILE_BYTES + CHUNK  # a character upload: the file and its sidecar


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
    fsync_every_edit: bool = False  # the store's sync FULL instead of NORMAL (see service/server/db.py)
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
