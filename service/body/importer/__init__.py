"""A user's own URDF or MJCF file, checked and turned into Coactive character data.

`import_file(path)` returns an `Imported` whose `data` is the dict
`service.body.character.parse` takes; `sidecar_path` names the JSON sidecar beside the
file that holds Coactive's own data, and `SUFFIXES` the file endings taken. The file is
treated as hostile until it has passed every check (`safe_xml`), then read as URDF
(`urdf`) or MJCF (`mjcf`) and assembled (`assembly`). The rules are in docs/design/body.md.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path

from service.body.importer.assembly import SIDECAR_JOINT_KEYS, SIDECAR_KEYS, assemble, parse_sidecar
from service.body.importer.mjcf import from_mjcf
from service.body.importer.safe_xml import check_reference, check_references, parse_xml, read_limited, refuse_namespaces
from service.body.importer.urdf import from_urdf
from service.body.rules import CharacterError

__all__ = ["SUFFIXES", "SIDECAR_SUFFIX", "SIDECAR_KEYS", "SIDECAR_JOINT_KEYS", "Imported", "sidecar_path",
           "import_file", "parse_xml", "check_references"]

SUFFIXES = (".urdf", ".xml", ".mjcf")
SIDECAR_SUFFIX = ".coactive.json"


@dataclass(frozen=True)
class Imported:
    data: dict
    warnings: tuple[str, ...]
    source_hash: str  # covers the file, its sidecar and the data made of them


def sidecar_path(path: Path) -> Path:
    """Where the sidecar of a character file lies: `NAME.coactive.json` beside `NAME.urdf`."""
    return path.with_name(path.name[: len(path.name) - len(path.suffix)] + SIDECAR_SUFFIX)


def import_file(path) -> Imported:
    """Check a URDF or MJCF file (and its sidecar) and convert it to character data.

    Parameters
    ----------
    path : str or os.PathLike
        A `.urdf`, `.xml` or `.mjcf` file: URDF when its root is `<robot>`, MJCF when it
        is `<mujoco>`. Its sidecar (`sidecar_path`) is read when it exists.

    Returns
    -------
    Imported
        The character data, the warnings about what was changed or dropped, and a source
        hash of the file, the sidecar and the data.

    Raises
    ------
    CharacterError
        For any file or sidecar that breaks a rule; the message names the element.
    """
    path = Path(path)
    folder = path.absolute().parent.resolve()
    raw = read_limited(path, "")
    digest = hashlib.sha256(raw)
    side = sidecar_path(path)
    sidecar = {}
    if side.exists():
        check_reference(side.name, folder, f"sidecar {side.name}")
        side_raw = read_limited(side, f"sidecar {side.name}: ")
        digest.update(b"\0sidecar\0" + side_raw)
        sidecar = parse_sidecar(side_raw, side.name)
    root = parse_xml(raw)
    check_references(root, folder)
    refuse_namespaces(root)
    warnings: list[str] = []
    if root.tag == "robot":
        name, links, joints = from_urdf(root, warnings)
    elif root.tag == "mujoco":
        name, links, joints = from_mjcf(root, warnings)
    else:
        raise CharacterError(f"root element <{root.tag}>: expected <robot> (URDF) or <mujoco> (MJCF)")
    name = re.sub(r"[^A-Za-z0-9_-]", "_", name or path.stem)[:64] or "character"
    data = assemble(name, links, joints, "link" if root.tag == "robot" else "body", sidecar, side.name, warnings)
    data.setdefault("description", f"imported from {path.name}")
    digest.update(b"\0data\0" + json.dumps(data, sort_keys=True).encode())
    return Imported(data, tuple(warnings), digest.hexdigest()[:16])
