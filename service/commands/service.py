"""`coactive serve` (the gRPC service) and `coactive batch` (its reference client)."""

from __future__ import annotations

import os
from pathlib import Path

from client_plugin import batch
from service.commands import help_line
from service.commands.dance import retry_count
from service.executor import ExecutorError
from service.dance.steadying import RETRIES
from service.server.app import Config, ConfigError, serve
from service.server.worker import ServiceOptions


class ServiceCommandError(RuntimeError):
    """A refused server configuration or an impossible batch, shown as one line."""


ERRORS = (ServiceCommandError,)


def token_of(args) -> str | None:
    """The token from --token, --token-file or $COACTIVE_TOKEN, the first given; a file's first line.

    A file or the environment keeps the token out of the process list, where --token shows.
    """
    if args.token:
        return args.token
    if args.token_file:
        try:
            lines = Path(args.token_file).read_text().splitlines()
        except OSError as e:
            raise ServiceCommandError(f"cannot read --token-file {args.token_file}: {e.strerror}") from None
        if not lines or not lines[0].strip():
            raise ServiceCommandError(f"--token-file {args.token_file} is empty; put the token on its first line")
        return lines[0].strip()
    return os.environ.get("COACTIVE_TOKEN") or None


def cmd_serve(args) -> int:
    options = ServiceOptions(babble_episodes=args.babble_episodes, moves=args.moves, beam_width=args.beam_width,
                             seed=args.seed)
    cfg = Config(host=args.host, port=args.port, token=token_of(args), insecure=args.insecure,
                 cert=args.cert, key=args.key, max_upload_bytes=int(args.max_upload_mb * 1024 * 1024),
                 workers=args.workers, queue=args.queue, ray=args.ray, fsync_every_edit=args.fsync_every_edit,
                 rpc_threads=args.rpc_threads, max_concurrent_rpcs=args.max_concurrent_rpcs,
                 max_watch_streams=args.max_watch_streams, max_reflection_streams=args.max_reflection_streams,
                 max_uploads=args.max_uploads, max_heavy_calls=args.max_heavy_calls,
                 upload_idle_s=args.upload_idle_s, upload_total_s=args.upload_total_s,
                 max_store_bytes=int(args.max_store_mb * 1024 * 1024), max_song_seconds=args.max_song_minutes * 60,
                 options=options)
    try:
        return serve(cfg)
    except (ConfigError, ExecutorError) as e:
        raise ServiceCommandError(str(e)) from None


def cmd_batch(args) -> int:
    try:
        return batch.run(args)
    except batch.BatchError as e:
        raise ServiceCommandError(str(e)) from None


def register(sub) -> None:
    defaults, limits = ServiceOptions(), Config()
    p = sub.add_parser("serve", help=help_line("serve"),
                       description="Serve the coactive.v1 gRPC API (characters, songs, choreographies, performances, "
                                   "jobs) with health checking and reflection. The store lives in "
                                   "$COACTIVE_HOME/service. Binding beyond loopback requires --token.")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default: 127.0.0.1)")
    p.add_argument("--port", type=int, default=50051, help="port (default: 50051; 0 picks a free one and prints it)")
    p.add_argument("--token", help="require 'authorization: Bearer TOKEN' on every call; it shows in the process "
                                   "list, so prefer --token-file or $COACTIVE_TOKEN (default: $COACTIVE_TOKEN)")
    p.add_argument("--token-file", help="read the token from the first line of this file")
    p.add_argument("--insecure", action="store_true",
                   help="allow a bind beyond loopback without TLS (the token then crosses the network in clear text)")
    p.add_argument("--cert", help="PEM certificate chain: serve TLS (with --key)")
    p.add_argument("--key", help="PEM private key of --cert")
    p.add_argument("--max-upload-mb", type=float, default=200.0, help="largest song upload (default: 200)")
    p.add_argument("--workers", type=int, default=2, help="worker processes for heavy work (default: 2)")
    p.add_argument("--queue", type=int, default=16, help="heavy tasks that may wait beyond those (default: 16)")
    p.add_argument("--ray", metavar="ADDRESS", help="run heavy work on a Ray cluster instead of local processes: "
                                                     "HOST:PORT or ray://HOST:PORT, 'auto' for the cluster this "
                                                     "machine is in, 'local' to start one here with --workers CPUs")
    p.add_argument("--rpc-threads", type=int, default=limits.rpc_threads,
                   help="request threads; must exceed the four limits below together, the rest serve short calls "
                        "(default: %(default)s)")
    p.add_argument("--max-concurrent-rpcs", type=int, default=limits.max_concurrent_rpcs,
                   help="calls running or waiting for a thread; beyond them RESOURCE_EXHAUSTED (default: %(default)s)")
    p.add_argument("--max-watch-streams", type=int, default=limits.max_watch_streams,
                   help="WatchJob and Health.Watch streams open at once (default: %(default)s)")
    p.add_argument("--max-reflection-streams", type=int, default=limits.max_reflection_streams,
                   help="reflection streams open at once (default: %(default)s)")
    p.add_argument("--max-uploads", type=int, default=limits.max_uploads,
                   help="song and character uploads at once (default: %(default)s)")
    p.add_argument("--max-heavy-calls", type=int, default=limits.max_heavy_calls,
                   help="calls waiting on heavy work at once: analysis, recommend, adjust beats, perform, cancel "
                        "(default: %(default)s)")
    p.add_argument("--upload-idle-s", type=float, default=limits.upload_idle_s,
                   help="end an upload that sends nothing for this long (default: %(default)s)")
    p.add_argument("--upload-total-s", type=float, default=limits.upload_total_s,
                   help="end an upload that takes longer than this in all (default: %(default)s)")
    p.add_argument("--max-store-mb", type=float, default=limits.max_store_bytes / 1024 ** 2,
                   help="songs and character files stored in all; uploads beyond are RESOURCE_EXHAUSTED "
                        "(default: %(default)g)")
    p.add_argument("--max-song-minutes", type=float, default=limits.max_song_seconds / 60,
                   help="longest song taken (default: %(default)g)")
    p.add_argument("--fsync-every-edit", action="store_true",
                   help="flush every commit to the disk: edits survive a power cut too, each a little slower")
    p.add_argument("--babble-episodes", type=int, default=defaults.babble_episodes,
                   help="motor babble episodes of a vocabulary job (default: %(default)s)")
    p.add_argument("--moves", type=int, default=defaults.moves, help="moves a vocabulary job finds (default: %(default)s)")
    p.add_argument("--beam-width", type=int, default=defaults.beam_width, help="default beam width (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed of babble and exploration (default: 0)")
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("batch", help=help_line("batch"),
                       description="For every song: upload, analyse, recommend, perform; write DIR/SONG.usda and "
                                   "DIR/SONG.json. SONGS may be files, folders or globs.")
    p.add_argument("songs", nargs="+", help="audio files, folders of them, or globs")
    p.add_argument("--server", default="127.0.0.1:50051", help="service address (default: 127.0.0.1:50051)")
    p.add_argument("--character", "-c", default="salamander",
                   help="built-in character, or a character file (.json, .urdf, .xml, .mjcf; a NAME.coactive.json "
                        "beside it goes too) to upload first (default: salamander)")
    p.add_argument("--output", "-o", required=True, help="folder to write SONG.usda and SONG.json into")
    p.add_argument("--resume", action="store_true", help="skip songs whose .usda and .json are already in the folder")
    p.add_argument("--token", help="token of the server (default: $COACTIVE_TOKEN)")
    p.add_argument("--ca", help="PEM root certificate: connect with TLS")
    p.add_argument("--retries", type=int, default=5, help="retries of a call that finds the server UNAVAILABLE (default: 5)")
    p.add_argument("--fall-retries", type=retry_count, default=RETRIES, metavar="N",
                   help="where the character falls, the server chooses the eight-count it fell in anew and dances "
                        "again, up to N times, as `coactive dance --fall-retries` does (0 to 10; default: %(default)s)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_batch)
