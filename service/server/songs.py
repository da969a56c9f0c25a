"""Songs: streamed uploads, checked as audio before they are stored, and their analysis."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import soundfile as sf

from service.api import coactive_pb2 as pb
from service.api import coactive_pb2_grpc as rpc
from service.music.analysis import AudioError, wav_truncated
from service.server import worker
from service.server.admission import paced
from service.server.engine import Engine
from service.server.errors import NotFound, TooLarge, handled
from service.server.names import check_filename

AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".mp3")


def check_audio(path: Path, filename: str, max_seconds: float) -> None:
    """A quick look at the received file: decodable audio with all the frames its header announces, no
    longer than `max_seconds` (the analysis of a long song takes memory and time in proportion)."""
    try:
        info = sf.info(str(path))
    except (sf.LibsndfileError, RuntimeError) as e:
        raise AudioError(f"{filename} is not audio the server can decode ({str(e).replace(str(path), filename)}); "
                         "send a complete wav, flac, ogg or mp3 file") from None
    if info.frames == 0:
        raise AudioError(f"{filename} holds no audio samples; export the song again")
    if info.frames / info.samplerate > max_seconds:
        raise TooLarge(f"{filename} lasts {info.frames / info.samplerate / 60:.1f} minutes; this server takes songs "
                       f"up to {max_seconds / 60:g} minutes (cut it shorter)")
    if wav_truncated(path):
        raise AudioError(f"{filename} is truncated: the file ends before the audio its header announces; "
                         "export it again")


def check_header(header, limit: int) -> str:
    """The upload's suffix, once its header names an audio file (by the one name rule,
    service/server/names.py) of a size this server takes."""
    check_filename(header.filename, AUDIO_SUFFIXES, "send the song's file name without folders, e.g. groove.wav")
    suffix = Path(header.filename).suffix.lower()
    if header.size <= 0:
        raise ValueError(f"{header.filename}: the header's size must be the file's size in bytes")
    if header.size > limit:
        raise TooLarge(f"{header.filename} is {header.size} bytes; this server takes songs up to "
                       f"{limit} bytes (shorten or compress it, e.g. to ogg)")
    return suffix


class Songs(rpc.SongsServicer):
    def __init__(self, engine: Engine):
        self.engine = engine

    @handled
    def UploadSong(self, request_iterator, context):
        cfg = self.engine.cfg
        db, limit = self.engine.db, cfg.max_upload_bytes
        header, received, digest = None, 0, hashlib.sha256()
        tmp = None
        messages = paced(request_iterator, cfg.upload_idle_s, cfg.upload_total_s, "the upload")
        try:
            for message in messages:
                if header is None:
                    if not message.HasField("header") or not message.header.filename:
                        raise ValueError("the first message of an upload must carry the header (filename and size)")
                    header = message.header
                    suffix = check_header(header, limit)
                    db.check_quota(header.size, cfg.max_store_bytes, header.filename)
                    tmp = db.temp_file(suffix)
                    out = open(tmp, "wb")
                elif message.HasField("header"):
                    raise ValueError("only the first message of an upload may carry a header")
                received += len(message.chunk)
                if received > limit:
                    raise TooLarge(f"{header.filename}: more than {limit} bytes arrived; this server takes songs up "
                                   "to that size (shorten or compress it)")
                if received > header.size:
                    raise ValueError(f"{header.filename}: more bytes arrived than the {header.size} the header "
                                     "announced; send the file's true size")
                digest.update(message.chunk)
                out.write(message.chunk)
            if header is None:
                raise ValueError("the upload was empty; send a header, then the file in chunks")
            out.close()
            if received != header.size:
                raise ValueError(f"{header.filename}: the upload ended after {received} of {header.size} bytes; "
                                 "send the whole file")
            check_audio(tmp, header.filename, cfg.max_song_seconds)
            song = db.add_song(header.filename, tmp, received, digest.hexdigest(), cfg.max_store_bytes)
            tmp = None
            return pb.Song(id=song["id"], filename=song["filename"], size=song["size"], sha256=song["sha256"])
        finally:
            messages.close()
            if tmp is not None:
                if not out.closed:
                    out.close()
                tmp.unlink(missing_ok=True)

    @handled
    def AnalyzeSong(self, request, context):
        engine = self.engine
        song = engine.song(request.song_id)
        engine.warm_searches()  # a Recommend of this song comes next
        analysis = engine.db.analysis(song["id"])
        if analysis is None:  # callers asking for the same song's analysis at once wait on one task
            analysis = engine.shared(("analysis", song["id"]), context, "the analysis", worker.analyze_song,
                                     song["path"])
            if engine.db.analysis_path(song["id"]) is None:
                engine.db.save_analysis(song["id"], analysis)
        segments = analysis["count_segments"]
        return pb.Analysis(
            song_id=song["id"], duration=analysis["duration"], tempo=analysis["tempo"], beats=analysis["beats"],
            eight_counts=[pb.EightCount(start=a, end=b, segment=s) for (a, b), s in zip(analysis["eight_counts"], segments)],
            melody_line=analysis["melody_line"], segments=analysis["segments"], json=json.dumps(analysis))

    @handled
    def DeleteSong(self, request, context):
        song = self.engine.song(request.song_id)
        freed = self.engine.db.delete_song(song["id"])
        if freed is None:
            raise NotFound(f"song {song['id']} was deleted by another call")
        return pb.Deleted(id=song["id"], freed_bytes=freed)
