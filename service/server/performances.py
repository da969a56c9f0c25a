"""Performances: a choreography danced in physics, streamed back as a USD clip and a report.

A performance is kept per choreography version, fps and controller, so asking again streams
the stored files; it is built in a staging folder and renamed into place whole.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from service.api import coactive_pb2 as pb
from service.api import coactive_pb2_grpc as rpc
from service.dance import editing
from service.dance.controller import CONTROLLERS, POLICIES
from service.server import worker
from service.server.choreographies import ChoreographyBook
from service.server.config import CHUNK
from service.server.engine import Engine
from service.server.errors import Precondition, handled
from service.server.worker import ServiceOptions


def progress_parts(following):
    """Each `(stage, done, total)` that `following` yields as a progress part; returns what it returns."""
    while True:
        try:
            stage, done, total = next(following)
        except StopIteration as end:
            return end.value
        yield pb.PerformResponse(progress=pb.PerformProgress(stage=stage, done=done, total=total))


class Performances(rpc.PerformancesServicer):
    def __init__(self, engine: Engine, book: ChoreographyBook):
        self.engine, self.book = engine, book

    def _controller(self, name: str, mode: str) -> tuple[str, str]:
        """The server's policy file for the character's vocabulary ("" for none) and a tag of what may dance:
        the clock, or the policy file (the server's or the committed one) by its digest."""
        if mode not in CONTROLLERS:
            raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)} (empty for auto), got {mode!r}")
        if mode == "clock":
            return "", "clock"
        ch = self.engine.character(name)
        stored = self.engine.policy_path(ch)
        file = stored if stored.is_file() else POLICIES / f"{ch.name}.pt"
        if not file.is_file():
            if mode == "policy":
                raise Precondition(f"{name} has no trained dance policy; start a JOB_KIND_DANCE_POLICY job for it "
                                   "(Jobs.StartJob), or perform with controller 'auto' or 'clock'")
            return "", "clock"
        digest = hashlib.sha256(file.read_bytes()).hexdigest()[:12]
        return (str(stored) if stored.is_file() else ""), f"{mode}-{digest}"

    def _session(self, chor_id: str, version: int) -> tuple[dict, editing.Session]:
        """The choreography and its session at `version` (0 for the latest); StaleVersion for any other."""
        chor = self.book.load(chor_id, session=False)
        if version and version != chor["version"]:
            raise editing.StaleVersion(f"asked to perform version {version} but the choreography is at "
                                       f"version {chor['version']}; fetch it again (or send version 0 for the latest)")
        session = self.book.session(chor["id"], chor["version"])
        if version and version != session.version:  # an edit landed between the two reads
            raise editing.StaleVersion(f"asked to perform version {version} but the choreography is now at "
                                       f"version {session.version}; fetch it again")
        return chor, session

    @handled
    def Perform(self, request, context):
        engine = self.engine
        chor, session = self._session(request.choreography_id, request.version)
        fps = request.fps or engine.options.fps
        if not 1 <= fps <= 240:
            raise ValueError(f"fps must be 1 to 240 (0 for 30), got {fps}")
        song = engine.song(chor["song_id"])
        analysis = engine.analysis(song["id"], chor["options"].get("analysis"))
        energy = chor["options"].get("energy", "calm")
        engine.vocabulary(chor["character"], energy)
        policy, controller = self._controller(chor["character"], request.controller or "auto")
        folder = engine.db.artifact("performances", f"{chor['id']}-v{session.version}-{fps:g}-{controller}")
        usd = folder / f"{Path(song['filename']).stem}.usda"
        report_path = folder / "report.json"
        if not report_path.exists():
            with engine.db.staging() as work:
                audio = engine.db.link(song["path"], work / song["filename"])
                options = ServiceOptions(**{**engine.options.__dict__, "fps": fps})
                following = engine.follow(context, "the performance", worker.perform_dance,
                                          engine.resolve(chor["character"])[1], options, str(audio), analysis,
                                          list(session.state.moves), str(work / usd.name), policy,
                                          request.controller or "auto", energy)
                report = yield from progress_parts(following)
                report.update(song=song["filename"], choreography_id=chor["id"], version=session.version)
                (work / "report.json").write_text(json.dumps(report, indent=1))
                engine.db.publish(work, folder)  # False: another call finished the same performance first
        with open(usd, "rb") as f:
            while chunk := f.read(CHUNK):
                yield pb.PerformResponse(usda_chunk=chunk)
        yield pb.PerformResponse(report_json=report_path.read_text())
