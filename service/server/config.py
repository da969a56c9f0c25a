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
    rpc_threads: int = 64  # request threads; more than the long calls' limits together, so short calls find one
    max_concurrent_rpcs: int = 256  # calls in progress or queued for a thread; grpc refuses beyond them
    max_watch_streams: int = 16  # Jobs.WatchJob and Health.Watch streams open at once
    max_reflection_streams: int = 4
    max_uploads: int = 8  # UploadSong and UploadCharacter calls at once
    max_heavy_calls: int = 16  # calls waiting on heavy work at once (analysis, search, performance, CancelJob)
    upload_idle_s: float = 30.0  # an upload that sends nothing this long is ended
    upload_total_s: float = 600.0  # an upload that takes longer in all is ended
    max_store_bytes: int = 20 * 1024 ** 3  # songs and character files stored, in all
    max_song_seconds: float = 600.0  # longest song taken
    insecure: bool = False  # allow a public bind with a token but without TLS
    fsync_every_edit: bool = False  # the store's sync FULL instead of NORMAL (see service/server/db.py)
    options: ServiceOptions = field(default_factory=ServiceOptions)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def limits(cfg: Config) -> dict[str, int]:
    """The most long calls of each kind at once (service/server/admission.py)."""
    return {"watch": cfg.max_watch_streams, "reflection": cfg.max_reflection_streams, "upload": cfg.max_uploads,
            "heavy": cfg.max_heavy_calls}


def check_config(cfg: Config) -> None:
    """Refuse a configuration that must not start.

    A bind beyond loopback needs a token, and TLS (or an explicit `insecure`), since the
    token would otherwise cross the network in clear text. The request threads must
    outnumber the long calls' limits together: the threads left over are what the short
    calls (health, describe, get, edits) can always use.
    """
    if not is_loopback(cfg.host) and not cfg.token:
        raise ConfigError(f"refusing to listen on {cfg.host}: anything but loopback (127.0.0.1) needs a token; "
                          "give --token-file FILE (or set COACTIVE_TOKEN) and send it as "
                          "'authorization: Bearer SECRET'")
    if not is_loopback(cfg.host) and not cfg.cert and not cfg.insecure:
        raise ConfigError(f"refusing to listen on {cfg.host} without TLS: the token would cross the network in "
                          "clear text; give --cert and --key, or --insecure if the network is yours alone")
    for name, value in limits(cfg).items():
        if value < 1:
            raise ConfigError(f"the limit of {name} calls must be at least 1, got {value}")
    long_calls = sum(limits(cfg).values())
    if cfg.rpc_threads <= long_calls:
        raise ConfigError(f"--rpc-threads {cfg.rpc_threads} leaves no thread for short calls: the long calls' limits "
                          f"add up to {long_calls}; give more threads or lower the limits")
    if cfg.max_concurrent_rpcs < cfg.rpc_threads:
        raise ConfigError(f"--max-concurrent-rpcs {cfg.max_concurrent_rpcs} must be at least --rpc-threads "
                          f"{cfg.rpc_threads}")
    if cfg.upload_idle_s <= 0 or cfg.upload_total_s <= 0:
        raise ConfigError("--upload-idle-s and --upload-total-s must be more than 0")
    if cfg.max_song_seconds <= 0 or cfg.max_store_bytes <= 0:
        raise ConfigError("--max-song-minutes and --max-store-mb must be more than 0")
    if bool(cfg.cert) != bool(cfg.key):
        raise ConfigError("TLS needs both --cert and --key")
    for path in (cfg.cert, cfg.key):
        if path and not Path(path).is_file():
            raise ConfigError(f"TLS file {path} does not exist")
