"""Characters: the built-ins and uploaded character files, checked as the CLI checks them."""

from __future__ import annotations

import hashlib
from pathlib import Path

from service.api import coactive_pb2 as pb
from service.api import coactive_pb2_grpc as rpc
from service.body import character
from service.body.importer import SUFFIXES, sidecar_path
from service.server.engine import Engine
from service.server.errors import NotFound, Precondition, TooLarge, handled
from service.server.names import check_filename, check_name, shown

RENAME = "rename it (the URDF robot name, the MJCF model, or the JSON's name)"


def _range(pair) -> pb.Range:
    return pb.Range(low=float(pair[0]), high=float(pair[1]))


def check_upload(filename: str, data: bytes, sidecar: bytes) -> None:
    """A file name by the one name rule (service/server/names.py) with a character file's suffix, sizes
    within the limit."""
    check_filename(filename, (".json", *SUFFIXES), "name the file as it is on disk, without folders")
    for label, blob in (("the file", data), ("the sidecar", sidecar)):
        if len(blob) > character.MAX_FILE_BYTES:
            raise TooLarge(f"{filename}: {label} is {len(blob)} bytes; this server takes character files up to "
                           f"{character.MAX_FILE_BYTES} bytes")
    if sidecar and Path(filename).suffix.lower() == ".json":
        raise ValueError(f"{filename}: a sidecar goes with a URDF or MJCF file; put Coactive's extras in the "
                         "JSON itself")


class Characters(rpc.CharactersServicer):
    def __init__(self, engine: Engine):
        self.engine = engine

    def _info(self, ch, char_id: str = "") -> pb.CharacterInfo:
        dofs = []
        for j in ch.joints:
            for k, name in enumerate(j.dof_names):
                dofs.append(pb.Dof(name=name, joint=j.name, limit=_range((j.lower[k], j.upper[k])),
                                   babble_angle=_range(j.babble_angle[k]), babble_velocity=_range(j.babble_velocity[k])))
        return pb.CharacterInfo(name=ch.name, description=ch.description, links=[l.name for l in ch.links],
                                joints=[j.name for j in ch.joints], dofs=dofs, total_mass=ch.total_mass,
                                vocabulary_ready=self.engine.vocabulary_ready(ch),
                                id=char_id, builtin=not char_id, warnings=ch.warnings)

    def _described(self, ref: str) -> pb.CharacterInfo:
        row = self.engine.db.character(ref) if ref else None
        return self._info(self.engine.character(ref), row["id"] if row else "")

    @handled
    def ListCharacters(self, request, context):
        names = character.builtin_names() + [row["name"] for row in self.engine.db.characters()]
        return pb.ListCharactersResponse(characters=[self._described(n) for n in names])

    @handled
    def DescribeCharacter(self, request, context):
        return self._described(request.name)

    @handled
    def UploadCharacter(self, request, context):
        """Check the file as the CLI does, in a folder of its own, then store that folder whole."""
        filename, data, sidecar = request.filename, request.data, request.sidecar
        check_upload(filename, data, sidecar)
        db = self.engine.db
        with db.staging() as folder:
            path = folder / filename
            path.write_bytes(data)
            if sidecar:
                sidecar_path(path).write_bytes(sidecar)
            try:
                ch = character.load(path)
            except character.CharacterError as e:
                raise character.CharacterError(str(e).replace(str(path), filename)) from None
            except RecursionError:
                raise character.CharacterError(f"{filename}: the file (or its sidecar) is nested too deep to read; "
                                               "flatten it") from None
            check_name(ch.name, f"{filename}: the character's name", RENAME)
            if ch.name in character.builtin_names():
                raise ValueError(f"{filename}: {ch.name!r} is a built-in character's name; give yours another "
                                 "(URDF robot name, MJCF model, or the JSON's name)")
            info = self._info(ch)  # everything that can fail, before the row is written
            digest = hashlib.sha256(data + b"\0sidecar\0" + sidecar).hexdigest()
            row = db.add_character(ch.name, filename, folder, digest, self.engine.cfg.max_store_bytes)
        info.id, info.builtin = row["id"], False
        return info

    @handled
    def DeleteCharacter(self, request, context):
        ref = request.name
        if ref in character.builtin_names():
            raise Precondition(f"{ref} is a built-in character; only uploaded characters can be deleted")
        row = self.engine.db.character(ref) if ref else None
        if row is None:
            raise NotFound(f"no uploaded character {shown(ref)}; list them with Characters.ListCharacters")
        freed = self.engine.db.delete_character(row["id"])
        if freed is None:
            raise NotFound(f"character {shown(ref)} was deleted by another call")
        self.engine.forget_character(row["name"])
        return pb.Deleted(id=row["id"], freed_bytes=freed)
