"""A performance: the choreography simulated on the server, its USD clip and report kept as a take."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import grpc

from .api import coactive_pb2 as pb
from .connection import HEAVY_DEADLINE, Cancelled, CoactiveError, Connection, error_of
from .tasks import Work

FALL_RETRIES = 6  # counts a performance may choose anew where the body falls: `coactive dance`'s default


@dataclass(frozen=True)
class Take:
    """A performed clip on disk and what the scene needs of it."""

    clip: Path  # the .usda the server streamed
    report: dict
    fps: float
    frames: int  # time codes 0 .. frames - 1
    duration: float  # the song's seconds
    choreography_id: str
    version: int


def write_atomic(path: Path, data: bytes) -> None:
    """Write `data` to `path` whole or not at all (a temporary file renamed into place), readable by all
    as an ordinary file would be (mkstemp alone makes it the owner's only)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def place_song(song: str | Path, folder: Path) -> None:
    """The song beside the clip, where the clip's SpatialAudio prim looks for it (./SONG), hard-linked
    when the file system allows, copied otherwise; a file already there is kept."""
    song, target = Path(song), folder / Path(song).name
    if not song.is_file() or target.exists():
        return
    try:
        os.link(song, target)
    except OSError:
        shutil.copy2(song, target)


def perform(conn: Connection, choreography_id: str, version: int, folder: str | Path, name: str,
            controller: str = "", work: Work | None = None, song: str | Path = "",
            fall_retries: int = FALL_RETRIES) -> Take:
    """Simulate the choreography at `version` and write its clip to FOLDER/NAME-vVERSION.usda.

    Progress (seconds danced out of the song's) goes to `work`; cancelling it cancels the call and
    the simulation on the server, and writes nothing. `song`, the audio file uploaded, is placed
    beside the clip so that the clip's sound resolves. Where the character falls, the server
    chooses the unlocked count anew up to `fall_retries` times and keeps the dance it danced as
    the next version, whose number the take (and its file name) carries.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    request = pb.PerformRequest(choreography_id=choreography_id, version=version, controller=controller,
                                fall_retries=fall_retries)
    call = conn.stream(conn.performances.Perform, request, timeout=HEAVY_DEADLINE)
    if work is not None:
        work.on_cancel(call.cancel)
    usda, report = bytearray(), None
    try:
        for part in call:
            kind = part.WhichOneof("part")
            if kind == "progress" and work is not None:
                work.progress(part.progress.stage, part.progress.done, part.progress.total)
            elif kind == "usda_chunk":
                usda += part.usda_chunk
            elif kind == "report_json":
                report = json.loads(part.report_json)
    except grpc.RpcError as e:
        if work is not None and work.cancelled:
            raise Cancelled("the performance") from None
        raise error_of(e, "performing the choreography") from None
    if report is None or not usda.startswith(b"#usda"):
        raise CoactiveError("the performance ended without its clip and report; perform again", "DATA_LOSS")
    clip = folder / f"{name}-v{report.get('version', version)}.usda"
    if song:
        place_song(song, folder)
    write_atomic(clip, bytes(usda))
    write_atomic(clip.with_suffix(".json"), json.dumps(report, indent=1).encode())
    return Take(clip, report, float(report["fps"]), int(report["frames"]), float(report["duration"]),
                choreography_id, int(report.get("version") or version))
