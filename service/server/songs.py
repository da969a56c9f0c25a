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
from service.server.engine import Engine
from service.server.errors import TooLarge, handled

AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".mp3")


def check_audio(path: Path, filename: str) -> None:
    """A quick look at the received file: decodable audio with all the frames its header announces."""
    try:
        info = sf.info(str(path))
    except (sf.LibsndfileError, RuntimeError) as e:
        raise AudioError(f"{filename} is not audio the server can decode ({e}); send a complete wav, flac, ogg "
                         "or mp3 file") from None
    if info.frames == 0:
        raise AudioError(f"{filename} holds no audio samples; export the song again")
    if wav_truncated(path):
        raise AudioError(f"{filename} is truncated: the file ends before the audio its header announces; "
                         "export it again")


def check_header(header, limit: int) -> str:
    """The upload's suffix, once its header names an audio file of a size this server takes."""
    suffix = Path(header.filename).suffix.lower()
    if suffix not in AUDIO_SUFFIXES:
        raise ValueError(f"{header.filename}: songs must be {', '.join(AUDIO_SUFFIXES)} files")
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
        db, limit = self.engine.db, self.engine.cfg.max_upload_bytes
        header, received, digest = None, 0, hashlib.sha256()
        tmp = None
        try:
            for message in request_iterator:
                if header is None:
                    if not message.HasField("header") or not message.header.filename:
                        raise ValueError("the first message of an upload must carry the header (filename and size)")
                    header = message.header
                    tmp = db.temp_file(check_header(header, limit))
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
            check_audio(tmp, header.filename)
            song = db.add_song(Path(header.filename).name, tmp, received, digest.hexdigest())
            tmp = None
            return pb.Song(id=song["id"], filename=song["filename"], size=song["size"], sha256=song["sha256"])
        finally:
            if tmp is not None:
                if not out.closed:
                    out.close()
                tmp.unlink(missing_ok=True)

    @handled
    def AnalyzeSong(self, request, context):
        engine = self.engine
        song = engine.song(request.song_id)
        analysis = engine.db.analysis(song["id"])
        if analysis is None:
            analysis = engine.run(context, "the analysis", worker.analyze_song, song["path"])
            engine.db.save_analysis(song["id"], analysis)
        segments = analysis["count_segments"]
        return pb.Analysis(
            song_id=song["id"], duration=analysis["duration"], tempo=analysis["tempo"], beats=analysis["beats"],
            eight_counts=[pb.EightCount(start=a, end=b, segment=s) for (a, b), s in zip(analysis["eight_counts"], segments)],
            melody_line=analysis["melody_line"], segments=analysis["segments"], json=json.dumps(analysis))
