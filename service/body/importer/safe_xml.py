"""The hostile file's first gate: bounded reads, defusedxml parsing, and file references kept inside the folder.

Entry points: `read_limited`, `parse_xml`, `check_references`, `refuse_namespaces`; `walk`
names every element the way the importer's messages do. See docs/design/body.md.
"""

from __future__ import annotations

import re
from pathlib import Path, PureWindowsPath
from xml.etree.ElementTree import Element, ParseError

import defusedxml.ElementTree as defused
from defusedxml import DefusedXmlException, DTDForbidden, EntitiesForbidden, ExternalReferenceForbidden

from service.body.rules import MAX_FILE_BYTES, CharacterError

REFERENCE_ATTRIBUTES = ("filename", "file", "href", "meshdir", "texturedir", "assetdir")
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")


def read_limited(path: Path, label: str) -> bytes:
    """At most MAX_FILE_BYTES of a regular file; `label` starts the messages."""
    try:
        if not path.is_file():
            raise CharacterError(f"{label}not a regular file")
        if path.stat().st_size > MAX_FILE_BYTES:
            raise CharacterError(f"{label}file is larger than {MAX_FILE_BYTES} bytes")
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as e:
        raise CharacterError(f"{label}cannot read it ({e.strerror})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise CharacterError(f"{label}file is larger than {MAX_FILE_BYTES} bytes")
    return raw


def parse_xml(raw: bytes) -> Element:
    """The document's root element; DTDs and entities of any kind are refused."""
    if not raw.strip():
        raise CharacterError("file is empty")
    try:
        # entities first, so the message names the entity; then no DTD at all
        root = defused.fromstring(raw, forbid_dtd=False, forbid_entities=True, forbid_external=True)
        defused.fromstring(raw, forbid_dtd=True, forbid_entities=True, forbid_external=True)
    except EntitiesForbidden as e:
        kind = f"external entity {e.name!r} (SYSTEM {e.sysid!r})" if e.sysid else f"entity {e.name!r}"
        raise CharacterError(
            f"<!ENTITY> {kind} is forbidden: a character file may declare no entities "
            "(no external entities, no entity expansion)"
        ) from None
    except ExternalReferenceForbidden as e:
        raise CharacterError(f"external reference {e.sysid!r} is forbidden") from None
    except DTDForbidden as e:
        raise CharacterError(f"<!DOCTYPE {e.name}> is forbidden: a character file may not have a DTD") from None
    except DefusedXmlException as e:
        raise CharacterError(f"forbidden XML construct: {e}") from None
    except ParseError as e:
        raise CharacterError(f"not well-formed XML ({e})") from None
    return root


def describe(el: Element) -> str:
    """How messages name an element: its tag and name, or `<tag>` when it has none."""
    name = el.get("name")
    return f"{el.tag} {name!r}" if name else f"<{el.tag}>"


def walk(root: Element):
    """Every element with how messages name it: its own name, or its tag inside its nearest named ancestor.

    Iterative, so a deeply nested file cannot exhaust the recursion limit.
    """
    stack = [(root, "")]
    while stack:
        el, context = stack.pop()
        where = describe(el) if el.get("name") else f"{context} <{el.tag}>".strip()
        yield el, where
        inner = describe(el) if el.get("name") else context
        stack += [(child, inner) for child in reversed(list(el))]


def check_references(root: Element, folder: Path) -> None:
    """Every file reference, alone and joined to MJCF's asset folders, must stay inside the character's folder."""
    compiler = {}
    if root.tag == "mujoco":
        compiler = {k: v for c in root.findall("compiler") for k, v in c.attrib.items()}
    for el, where in walk(root):
        for attr in REFERENCE_ATTRIBUTES:
            value = el.get(attr)
            if value is not None:
                check_reference(value, folder, f"{where} {attr}={value!r}")
        if compiler and el.get("file") and el.tag in ("mesh", "skin", "texture", "hfield"):
            key = "meshdir" if el.tag in ("mesh", "skin") else "texturedir"
            base = compiler.get(key) or compiler.get("assetdir")
            if base:
                check_reference(f"{base}/{el.get('file')}", folder, f"{where} file={el.get('file')!r} under {base!r}")


def check_reference(value: str, folder: Path, where: str) -> None:
    """A file reference must be relative, schemeless, free of '..' and, links followed, inside `folder`."""
    if not value.strip() or "\0" in value:
        raise CharacterError(f"{where}: not a usable file reference")
    if _SCHEME.match(value):
        raise CharacterError(f"{where}: URLs and drive letters are not allowed; use a path relative to the character's folder")
    if value.startswith(("/", "\\", "~")) or PureWindowsPath(value).is_absolute():
        raise CharacterError(f"{where}: absolute paths are not allowed; use a path relative to the character's folder")
    if ".." in re.split(r"[\\/]+", value):
        raise CharacterError(f"{where}: '..' is not allowed; files must lie inside the character's folder")
    try:
        target = (folder / value).resolve()
    except (OSError, RuntimeError):
        raise CharacterError(f"{where}: cannot be resolved (a symbolic link loop?)") from None
    if not target.is_relative_to(folder):
        raise CharacterError(f"{where}: leads outside the character's folder (through a symbolic link)")


def refuse_namespaces(root: Element) -> None:
    """Namespaced elements (unexpanded xacro, XInclude) are refused: the file must be expanded first."""
    for el, where in walk(root):
        if el.tag.startswith("{"):
            raise CharacterError(f"{where}: namespaced elements (xacro? xinclude?) are not supported; expand the file first")
