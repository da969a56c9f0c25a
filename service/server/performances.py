"""Performances: a choreography danced in physics, streamed back as a USD clip and a report.

A performance is kept per choreography version, fps, controller and fall retries, so asking again
streams the stored files; it is built in a staging folder and renamed into place whole. A
performance with fall retries that chose counts anew (`steadying`) commits the dance it danced as
the choreography's next version.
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
from service.server.choreographies import ChoreographyBook, Tastes, search_spec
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


MAX_RETRIES = 10  # counts a performance may choose anew where the body falls


class Performances(rpc.PerformancesServicer):
    def __init__(self, engine: Engine, book: ChoreographyBook, tastes: Tastes | None = None):
        self.engine, self.book = engine, book
        self.tastes = tastes or Tastes(engine)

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

    def _steadied(self, chor: dict, session: editing.Session, report: dict) -> int:
        """Commit the dance a performance danced after choosing counts anew (or searching it again without the
        beat marks' cut) as the version after the one performed; its number. StaleVersion where another edit of
        that version was accepted first."""
        new = editing.steadied(session, session.version, [c["move"] for c in report["eight_counts"]])
        args = {"version": session.version, "rechosen": report["rechosen"]}
        if not self.engine.db.commit_edit(chor["id"], "steady", args, session.version, new.to_dict()):
            raise editing.StaleVersion(f"another edit of version {session.version} was accepted while it was "
                                       "performed; fetch the choreography again and perform it")
        self.book.remember(chor["id"], new)
        return new.version

    @handled
    def Perform(self, request, context):
        engine = self.engine
        chor, session = self._session(request.choreography_id, request.version)
        fps = request.fps or engine.options.fps
        if not 1 <= fps <= 240:
            raise ValueError(f"fps must be 1 to 240 (0 for 30), got {fps}")
        retries = request.fall_retries
        if not 0 <= retries <= MAX_RETRIES:
            raise ValueError(f"fall_retries must be 0 to {MAX_RETRIES} (0 performs the choreography as it is), got {retries}")
        song = engine.song(chor["song_id"])
        analysis = engine.analysis(song["id"], chor["options"].get("analysis"))
        energy = chor["options"].get("energy", "calm")
        engine.vocabulary(chor["character"], energy)
        policy, controller = self._controller(chor["character"], request.controller or "auto")
        folder = engine.db.artifact("performances", f"{chor['id']}-v{session.version}-{fps:g}-{controller}"
                                    + (f"-r{retries}" if retries else ""))
        usd = folder / f"{Path(song['filename']).stem}.usda"
        report_path = folder / "report.json"
        if not report_path.exists():
            with engine.db.staging() as work:
                audio = engine.db.link(song["path"], work / song["filename"])
                options = ServiceOptions(**{**engine.options.__dict__, "fps": fps})
                locked = {c: session.state.moves[c] for c in session.state.locked}
                search = search_spec(engine, self.tastes, chor, chor["options"]["beam_width"],
                                     chor["options"]["seed"], locked) if retries else None
                following = engine.follow(context, "the performance", worker.perform_dance,
                                          engine.resolve(chor["character"])[1], options, str(audio), analysis,
                                          list(session.state.moves), str(work / usd.name), policy,
                                          request.controller or "auto", energy, search, retries)
                report = yield from progress_parts(following)
                danced = [c["move"] for c in report["eight_counts"]] != list(session.state.moves)
                version = self._steadied(chor, session, report) if danced else session.version
                report.update(song=song["filename"], choreography_id=chor["id"], version=version)
                (work / "report.json").write_text(json.dumps(report, indent=1))
                engine.db.publish(work, folder)  # False: another call finished the same performance first
        with open(usd, "rb") as f:
            while chunk := f.read(CHUNK):
                yield pb.PerformResponse(usda_chunk=chunk)
        yield pb.PerformResponse(report_json=report_path.read_text())
