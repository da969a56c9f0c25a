"""Characters on the server: what the picker lists, sending one, and making sure it can dance."""

from __future__ import annotations

from dataclasses import dataclass

import grpc

from .api import coactive_pb2 as pb
from .connection import HEAVY_DEADLINE, Cancelled, CoactiveError, Connection, error_of
from .tasks import Work

ENDED = (pb.JOB_STATE_SUCCEEDED, pb.JOB_STATE_FAILED, pb.JOB_STATE_CANCELLED, pb.JOB_STATE_INTERRUPTED)


@dataclass(frozen=True)
class CharacterSummary:
    """A character as the picker shows it."""

    name: str  # what the server takes wherever a character is asked for (an uploaded one's id)
    label: str
    description: str
    dofs: int
    segments: int
    builtin: bool
    vocabulary_ready: bool
    warnings: tuple[str, ...] = ()


def summary_of(info: pb.CharacterInfo) -> CharacterSummary:
    return CharacterSummary(info.id or info.name, info.name, info.description, len(info.dofs), len(info.links),
                            info.builtin, info.vocabulary_ready, tuple(info.warnings))


def list_characters(conn: Connection) -> list[CharacterSummary]:
    answer = conn.call(conn.characters.ListCharacters, pb.ListCharactersRequest(), "listing the characters")
    return [summary_of(c) for c in answer.characters]


def describe(conn: Connection, name: str) -> CharacterSummary:
    request = pb.DescribeCharacterRequest(name=name)
    return summary_of(conn.call(conn.characters.DescribeCharacter, request, f"describing {name}"))


def upload(conn: Connection, filename: str, data: bytes, sidecar: bytes = b"") -> CharacterSummary:
    """Send a character file (URDF, MJCF or Coactive JSON); the importer's refusal comes back as it is."""
    request = pb.UploadCharacterRequest(filename=filename, data=data, sidecar=sidecar)
    return summary_of(conn.call(conn.characters.UploadCharacter, request, f"sending {filename}"))


def ensure_vocabulary(conn: Connection, name: str, work: Work | None = None, energy: str = "calm") -> CharacterSummary:
    """Start the character's vocabulary job when it has none and follow it to the end (progress to `work`).

    For energy lively or bold the job (with that energy) builds the bold vocabulary; the server
    answers at once from its cache when it has it, so the job is always started.
    """
    character = describe(conn, name)
    if character.vocabulary_ready and energy == "calm":
        return character
    request = pb.StartJobRequest(kind=pb.JOB_KIND_VOCABULARY, character=name,
                                 energy="" if energy == "calm" else energy)
    job = conn.call(conn.jobs.StartJob, request, f"starting the vocabulary job of {character.label}")
    while job.state not in ENDED:
        watch = conn.stream(conn.jobs.WatchJob, pb.GetJobRequest(job_id=job.id), timeout=HEAVY_DEADLINE)
        if work is not None:
            work.on_cancel(watch.cancel)  # stops watching; the job goes on for the next request
        try:
            for job in watch:
                if work is not None:
                    work.progress(job.stage or "vocabulary", job.done, job.total)
        except grpc.RpcError as e:
            if work is not None and work.cancelled:
                raise Cancelled(f"waiting for the vocabulary of {character.label}") from None
            raise error_of(e, f"watching the vocabulary job of {character.label}") from None
    if job.state != pb.JOB_STATE_SUCCEEDED:
        raise CoactiveError(f"the vocabulary job of {character.label} ended {pb.JobState.Name(job.state)}: "
                            f"{job.message}", "FAILED_PRECONDITION")
    return describe(conn, name)
