"""The batch client: songs in, USD clips and reports out, through a running coactive service.

Also the reference for writing a client of your own: it uses only the generated stubs
(service/api) and grpc. For each song it uploads the file in chunks, asks for the
analysis, makes sure the character has a move vocabulary (starting a job and watching
its progress if not), asks for a recommended choreography, performs it and writes
DIR/SONG.usda, the song beside it where the clip references it (every clip is checked with
USD's validators) and DIR/SONG.json. Calls that find the server UNAVAILABLE are retried
with exponential backoff. A character given as a file (URDF, MJCF or Coactive's JSON,
with its NAME.coactive.json sidecar when there is one) is uploaded first.
"""

from __future__ import annotations

import glob
import json
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import grpc
from pxr import Usd, UsdMedia

from client_plugin.core.performance import FALL_RETRIES, write_atomic
from exporters.validate import validate
from service.api import coactive_pb2 as pb
from service.api import coactive_pb2_grpc as rpc

AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".mp3")
CHUNK = 256 * 1024
CHARACTER_SUFFIXES = (".json", ".urdf", ".xml", ".mjcf")
SIDECAR_SUFFIX = ".coactive.json"


class BatchError(RuntimeError):
    """Nothing to do or nowhere to write; the message says what to fix."""


@dataclass
class Client:
    """The six stubs on one channel, the call metadata and the retry policy."""

    channel: grpc.Channel
    metadata: tuple = ()
    retries: int = 5
    backoff: float = 0.5  # seconds before the first retry; doubles each time

    def __post_init__(self):
        self.server = rpc.ServerStub(self.channel)
        self.characters = rpc.CharactersStub(self.channel)
        self.songs = rpc.SongsStub(self.channel)
        self.choreographies = rpc.ChoreographiesStub(self.channel)
        self.performances = rpc.PerformancesStub(self.channel)
        self.jobs = rpc.JobsStub(self.channel)

    def call(self, method, request, timeout: float = 300.0):
        """`method(request)`, retried with backoff while the server is UNAVAILABLE."""
        for attempt in range(self.retries + 1):
            try:
                return method(request() if callable(request) else request, timeout=timeout, metadata=self.metadata)
            except grpc.RpcError as e:
                if e.code() != grpc.StatusCode.UNAVAILABLE or attempt == self.retries:
                    raise
                time.sleep(self.backoff * 2 ** attempt)


def connect(server: str, token: str | None = None, ca: str | None = None, retries: int = 5) -> Client:
    if ca:
        channel = grpc.secure_channel(server, grpc.ssl_channel_credentials(Path(ca).read_bytes()))
    else:
        channel = grpc.insecure_channel(server)
    metadata = (("authorization", f"Bearer {token}"),) if token else ()
    return Client(channel, metadata, retries)


def find_songs(patterns: list[str]) -> list[Path]:
    """Audio files named directly, found in folders (not recursively) or matched by globs, in order, once each."""
    found: list[Path] = []
    for pattern in patterns:
        path = Path(pattern)
        if path.is_dir():
            found += sorted(p for p in path.iterdir() if p.suffix.lower() in AUDIO_SUFFIXES)
        elif path.is_file():
            found.append(path)
        else:
            found += sorted(Path(p) for p in glob.glob(pattern) if Path(p).suffix.lower() in AUDIO_SUFFIXES)
    unique = list(dict.fromkeys(p.resolve() for p in found))
    if not unique:
        raise BatchError(f"no songs found in {' '.join(patterns)}; give wav, flac, ogg or mp3 files, folders or globs")
    return unique


def upload_requests(path: Path):
    yield pb.UploadSongRequest(header=pb.UploadHeader(filename=path.name, size=path.stat().st_size))
    with open(path, "rb") as f:
        while chunk := f.read(CHUNK):
            yield pb.UploadSongRequest(chunk=chunk)


def upload_character(client: Client, path: Path) -> pb.CharacterInfo:
    """Send a character file (.json, .urdf, .xml, .mjcf) and its NAME.coactive.json sidecar, if any, to the server."""
    stem = path.name[: len(path.name) - len(path.suffix)]
    sidecar = path.with_name(stem + SIDECAR_SUFFIX)
    request = pb.UploadCharacterRequest(filename=path.name, data=path.read_bytes(),
                                        sidecar=sidecar.read_bytes() if sidecar.is_file() else b"")
    return client.call(client.characters.UploadCharacter, request)


def ensure_vocabulary(client: Client, character: str, on_progress=None) -> None:
    """Start a vocabulary job when the character has none and follow its progress to the end."""
    info = client.call(client.characters.DescribeCharacter, pb.DescribeCharacterRequest(name=character))
    if info.vocabulary_ready:
        return
    job = client.call(client.jobs.StartJob, pb.StartJobRequest(kind=pb.JOB_KIND_VOCABULARY, character=character))
    while job.state in (pb.JOB_STATE_QUEUED, pb.JOB_STATE_RUNNING):
        for job in client.call(client.jobs.WatchJob, pb.GetJobRequest(job_id=job.id), timeout=3600):
            if on_progress:
                on_progress(job)
    if job.state != pb.JOB_STATE_SUCCEEDED:
        raise BatchError(f"the vocabulary job {job.id} of {character} ended {pb.JobState.Name(job.state)}: {job.message}")


def place_song(song: Path, clip: Path) -> None:
    """Put the song where the clip's audio prims reference it, then check the clip with USD's validators.

    The clip names its song by a path relative to itself (the server's clip: `./SONG.wav`
    beside it); without the file there every DCC opens the clip silent. The song is
    hard-linked there (copied where the file system refuses links), atomically.

    Raises
    ------
    BatchError
        When the clip references its song outside its own folder, or does not validate.
    """
    stage = Usd.Stage.Open(str(clip))
    folder = clip.parent.resolve()
    for prim in stage.Traverse():
        if not prim.IsA(UsdMedia.SpatialAudio):
            continue
        reference = UsdMedia.SpatialAudio(prim).GetFilePathAttr().Get().path
        target = (folder / reference).resolve()
        if target.parent != folder:
            raise BatchError(f"{clip.name}: its audio references {reference}, outside the clip's folder")
        if target != song.resolve():
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", dir=folder)
            os.close(fd)
            try:
                os.unlink(tmp)
                try:
                    os.link(song, tmp)
                except OSError:
                    shutil.copyfile(song, tmp)
                os.replace(tmp, target)
            finally:
                if os.path.exists(tmp):
                    os.unlink(tmp)
    del stage
    issues = validate(clip)
    if issues:
        raise BatchError(f"{clip.name} does not validate: {'; '.join(issues)}")


def dance_song(client: Client, song: Path, character: str, out: Path,
               fall_retries: int = FALL_RETRIES) -> dict:
    """Upload, analyse, recommend and perform one song; write OUT/SONG.usda, the song beside it (where the clip
    references it) and OUT/SONG.json. Where the character falls, the server chooses the count anew up to
    `fall_retries` times (PerformRequest.fall_retries; `coactive dance --fall-retries`, whose default this is)."""
    uploaded = client.call(client.songs.UploadSong, lambda: upload_requests(song))
    analysis = client.call(client.songs.AnalyzeSong, pb.AnalyzeSongRequest(song_id=uploaded.id))
    chor = client.call(client.choreographies.Recommend,
                       pb.RecommendRequest(song_id=uploaded.id, character=character))
    usda, report = bytearray(), None
    for part in client.call(client.performances.Perform,
                            pb.PerformRequest(choreography_id=chor.id, version=chor.version,
                                              fall_retries=fall_retries), timeout=3600):
        if part.HasField("usda_chunk"):
            usda += part.usda_chunk
        elif part.HasField("report_json"):
            report = json.loads(part.report_json)
    if report is None:
        raise BatchError(f"{song.name}: the performance stream ended without its report")
    write_atomic(out / f"{song.stem}.usda", bytes(usda))  # the .json last: it marks the song done
    place_song(song, out / f"{song.stem}.usda")
    write_atomic(out / f"{song.stem}.json", json.dumps(report, indent=1).encode())
    return {"tempo": analysis.tempo, "counts": len(chor.moves), "bas": report["beat_alignment_score"],
            "fell": report["fell"]}


def done(song: Path, out: Path) -> bool:
    return (out / f"{song.stem}.usda").is_file() and (out / f"{song.stem}.json").is_file()


def summary(rows: list[dict]) -> str:
    head = f"{'song':<28} {'status':<10} {'tempo':>6} {'counts':>6} {'BAS':>6} {'fell':>5} {'seconds':>8}"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['song'][:28]:<28} {r['status']:<10} {r.get('tempo', 0):>6.1f} {r.get('counts', 0):>6} "
                     f"{r.get('bas', 0):>6.3f} {('yes' if r.get('fell') else 'no'):>5} {r.get('seconds', 0):>8.1f}")
        if r.get("error"):
            lines.append(f"  {r['error']}")
    ok = sum(r["status"] in ("done", "skipped") for r in rows)
    lines.append(f"{ok} of {len(rows)} songs done")
    return "\n".join(lines)


def run(args) -> int:
    """`coactive batch`: every song through the service; a summary table; exit 1 if any song failed."""
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    if not os.access(out, os.W_OK):
        raise BatchError(f"cannot write into {out}; choose another -o")
    songs = find_songs(args.songs)
    names = [s.stem for s in songs]
    clash = {n for n in names if names.count(n) > 1}
    if clash:
        raise BatchError(f"songs {', '.join(sorted(clash))} would write the same files; rename them or run twice")
    client = connect(args.server, args.token or os.environ.get("COACTIVE_TOKEN"), args.ca, args.retries)
    from tqdm import tqdm

    bar = tqdm(total=len(songs), unit="song", file=sys.stderr, disable=args.quiet, desc="batch")
    rows = []
    character = args.character
    try:
        if Path(character).suffix.lower() in CHARACTER_SUFFIXES:
            if not Path(character).is_file():
                raise BatchError(f"character file {character} does not exist; give a built-in name or a file")
            try:
                character = upload_character(client, Path(character)).name
            except grpc.RpcError as e:
                raise BatchError(f"{character}: the server refused the character ({e.code().name}): {e.details()}")
        for song in songs:
            row = {"song": song.name, "status": "skipped"}
            bar.set_postfix_str(song.name)
            start = time.monotonic()
            if not (args.resume and done(song, out)):
                try:
                    ensure_vocabulary(client, character,
                                      lambda job: bar.set_postfix_str(f"{character}: {job.stage} "
                                                                      f"{job.done:.0f}/{job.total:.0f}"))
                    row.update(dance_song(client, song, character, out, args.fall_retries), status="done")
                except grpc.RpcError as e:
                    row.update(status="failed", error=f"{e.code().name}: {e.details()}")
                except BatchError as e:
                    row.update(status="failed", error=str(e))
            row["seconds"] = time.monotonic() - start
            rows.append(row)
            bar.update(1)
    finally:
        bar.close()
        client.channel.close()
    print(summary(rows))
    return 0 if all(r["status"] != "failed" for r in rows) else 1
