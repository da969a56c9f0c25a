"""Deliver a simulated dance as a USD clip: one animated Xform per body link, the song, the choreography.

`write_clip(path, character, clip)` writes a `Clip`; `read_layer_data` reads back the
`layer_data` it was given. The USD stage is built in memory and published with an
atomic rename, so a reader never sees a half-written file. Layout (root named after the character, or `name`):

    /<root>                 Xform, kind=component, the stage's defaultPrim
    /<root>/<link>          Xform per body link: time-sampled translate + orient (world frame)
    /<root>/<link>/geom     Capsule, Cube (scaled to the box) or Sphere at link.offset
    /<root>/song            SpatialAudio, nonSpatial, file path relative to the USD file

Links are flat under the root and carry world transforms, so each link's transform is
exactly the simulator's link frame and needs no parent composition. Time code i is
frame i (timeCodesPerSecond = fps); the song's offset into the audio file at frame 0 is
the audio prim's mediaOffset.

Time samples are authored straight into the Sdf layer inside one change block, which is
much faster than the Usd-level `Attribute.Set` per sample (BENCHMARKS.md, *USD export*).
"""

from __future__ import annotations

import contextlib
import json
import math
import numbers
import os
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Gf, Kind, Sdf, Tf, Usd, UsdGeom, UsdMedia, Vt

from exporters.errors import ExportError
from service.body.character import Character, Link
from service.store import durable_replace

FORMATS = (".usda", ".usdc", ".usd")
RESERVED_KEY = "coactive"
GEOM_NAME = "geom"
AUDIO_NAME = "song"


@dataclass
class Clip:
    """World-frame link poses per frame, as pybullet reports them."""

    fps: float
    link_names: list[str]
    positions: np.ndarray  # (F, L, 3) metres, z up
    orientations: np.ndarray  # (F, L, 4) quaternions (x, y, z, w)
    start_time: float = 0.0  # seconds of song at frame 0


def write_clip(
    path: str | os.PathLike,
    character: Character,
    clip: Clip,
    *,
    audio_path: str | os.PathLike | None = None,
    layer_data: dict | None = None,
    name: str | None = None,
) -> Path:
    """Write `clip` of `character` to a .usda/.usdc/.usd file.

    Everything is checked before the disk is touched. A failure while writing removes
    the temporary file and leaves any existing file at `path` as it was.

    Parameters
    ----------
    path : str or os.PathLike
        The USD file, in an existing, writable folder; its ending picks the format.
    character : Character
        The body whose links the clip animates.
    clip : Clip
        World-frame link poses per frame, the frame rate and the song's start.
    audio_path : str or os.PathLike, optional
        The song, an existing file, referenced relative to the USD file.
    layer_data : dict, optional
        Written to the layer's customLayerData (see `encode_layer_data`); the key
        "coactive" is reserved.
    name : str, optional
        Names the root prim (default: the character's name).

    Returns
    -------
    Path
        The absolute path written.

    Raises
    ------
    ExportError
        For a bad clip, character, audio file or layer_data.
    OSError
        For a destination that cannot be written, or when USD fails to write it.
    """
    path = Path(path).absolute()
    _check_destination(path)
    positions, orientations = _clip_arrays(character, clip)
    audio = None
    if audio_path is not None:
        audio = Path(audio_path).absolute()
        if not audio.is_file():
            raise ExportError(f"audio file {audio} does not exist")
    custom = encode_layer_data({} if layer_data is None else layer_data)
    custom[RESERVED_KEY].update(
        character=character.name,
        characterHash=character.source_hash,
        fps=float(clip.fps),
        frames=len(positions),
        songStart=float(clip.start_time),
    )
    stage = _build_stage(character, clip, positions, orientations, name or character.name)
    if audio is not None:
        _add_audio(stage, audio, path.parent, clip, len(positions))
    stage.GetRootLayer().customLayerData = custom
    _publish(stage.GetRootLayer(), path)
    return path


def _check_destination(path: Path) -> None:
    """Refuse early what USD would do wrongly: Sdf's Export creates missing folders."""
    if path.suffix.lower() not in FORMATS:
        raise ExportError(f"{path}: USD file name must end in one of {FORMATS}")
    folder = path.parent
    if path.is_dir():
        raise IsADirectoryError(f"cannot write {path}: it is a folder")
    if not folder.exists():
        raise FileNotFoundError(f"cannot write {path}: folder {folder} does not exist")
    if not folder.is_dir():
        raise NotADirectoryError(f"cannot write {path}: {folder} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise PermissionError(f"cannot write {path}: folder {folder} is not writable")


def _clip_arrays(character: Character, clip: Clip) -> tuple[np.ndarray, np.ndarray]:
    """Positions (F, L, 3) and unit, sign-continuous quaternions (F, L, 4) in character link order."""
    fps_ok = isinstance(clip.fps, numbers.Real) and not isinstance(clip.fps, bool)
    if not (fps_ok and math.isfinite(clip.fps) and clip.fps > 0):
        raise ExportError(f"clip fps must be a positive number, got {clip.fps!r}")
    if not (isinstance(clip.start_time, numbers.Real) and math.isfinite(clip.start_time)):
        raise ExportError(f"clip start_time must be finite, got {clip.start_time!r}")
    names = list(clip.link_names)
    expected = [l.name for l in character.links]
    if len(set(names)) != len(names):
        raise ExportError(f"clip link_names has duplicates: {names}")
    if set(names) != set(expected):
        missing, extra = sorted(set(expected) - set(names)), sorted(set(names) - set(expected))
        raise ExportError(
            f"clip link_names do not match character {character.name!r}: missing {missing}, unknown {extra}"
        )
    pos = np.asarray(clip.positions, dtype=np.float64)
    rot = np.asarray(clip.orientations, dtype=np.float64)
    n = len(names)
    if pos.ndim != 3 or pos.shape[1:] != (n, 3) or pos.shape[0] < 1:
        raise ExportError(f"clip positions must have shape (frames>=1, {n}, 3), got {pos.shape}")
    if rot.shape != (pos.shape[0], n, 4):
        raise ExportError(f"clip orientations must have shape {(pos.shape[0], n, 4)}, got {rot.shape}")
    if not (np.isfinite(pos).all() and np.isfinite(rot).all()):
        raise ExportError("clip positions and orientations must be finite")
    norm = np.linalg.norm(rot, axis=2, keepdims=True)
    if (norm < 1e-6).any():
        raise ExportError("clip orientations contain a zero quaternion")
    rot = rot / norm
    # q and -q are the same rotation. USD's slerp copes with either, but tools that convert
    # or filter quaternion curves component-wise need consecutive samples in one hemisphere.
    flip = np.where(np.sum(rot[1:] * rot[:-1], axis=2) < 0, -1.0, 1.0)
    rot[1:] *= np.cumprod(flip, axis=0)[..., None]
    order = [names.index(e) for e in expected]
    return np.ascontiguousarray(pos[:, order]), np.ascontiguousarray(rot[:, order])


def _build_stage(character: Character, clip: Clip, positions, orientations, root_name: str) -> Usd.Stage:
    stage = Usd.Stage.CreateInMemory()
    layer = stage.GetRootLayer()
    frames = len(positions)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.LinearUnits.meters)
    stage.SetTimeCodesPerSecond(float(clip.fps))
    stage.SetFramesPerSecond(float(clip.fps))
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(frames - 1)
    layer.documentation = f"Coactive dance of {character.name}: {frames} frames at {clip.fps:g} fps"

    root = UsdGeom.Xform.Define(stage, Sdf.Path.absoluteRootPath.AppendChild(_identifier(root_name)))
    Usd.ModelAPI(root.GetPrim()).SetKind(Kind.Tokens.component)
    stage.SetDefaultPrim(root.GetPrim())

    samples = []
    for link, prim_name in zip(character.links, _prim_names(character.links)):
        xform = UsdGeom.Xform.Define(stage, root.GetPath().AppendChild(prim_name))
        xform.GetPrim().SetCustomDataByKey("coactive:link", link.name)
        translate = xform.AddTranslateOp()
        orient = xform.AddOrientOp()
        samples.append((translate.GetAttr().GetPath(), orient.GetAttr().GetPath()))
        _add_geometry(stage, xform.GetPath().AppendChild(GEOM_NAME), link)

    times = [float(i) for i in range(frames)]
    set_sample = layer.SetTimeSample
    with Sdf.ChangeBlock():
        for k, (translate_path, orient_path) in enumerate(samples):
            for t, v in zip(times, Vt.Vec3dArray.FromNumpy(positions[:, k])):
                set_sample(translate_path, t, v)
            # Gf quaternions are laid out (x, y, z, w) in memory, pybullet's order, so the
            # rows convert without reordering.
            for t, q in zip(times, Vt.QuatfArray.FromNumpy(orientations[:, k].astype(np.float32))):
                set_sample(orient_path, t, q)
    return stage


def _identifier(text: str) -> str:
    return Tf.MakeValidIdentifier(text) if text else "clip"


def _prim_names(links: tuple[Link, ...]) -> list[str]:
    """Valid, unique prim names: link names may hold '-', which USD names may not."""
    used, out = {GEOM_NAME, AUDIO_NAME}, []
    for link in links:
        base = _identifier(link.name)
        candidate, i = base, 1
        while candidate in used:
            i += 1
            candidate = f"{base}_{i}"
        used.add(candidate)
        out.append(candidate)
    return out


def _add_geometry(stage: Usd.Stage, path: Sdf.Path, link: Link) -> UsdGeom.Gprim:
    if link.shape == "capsule":
        geom = UsdGeom.Capsule.Define(stage, path)
        geom.CreateRadiusAttr(link.size[0])
        geom.CreateHeightAttr(link.size[1])
        geom.CreateAxisAttr(link.axis.upper())
    elif link.shape == "sphere":
        geom = UsdGeom.Sphere.Define(stage, path)
        geom.CreateRadiusAttr(link.size[0])
    elif link.shape == "box":
        geom = UsdGeom.Cube.Define(stage, path)
        geom.CreateSizeAttr(1.0)
    else:
        raise ExportError(f"link {link.name!r}: unsupported shape {link.shape!r}")
    if any(link.offset):
        geom.AddTranslateOp().Set(Gf.Vec3d(*link.offset))
    if link.shape == "box":
        geom.AddScaleOp().Set(Gf.Vec3f(*link.size))
    geom.CreateExtentAttr(UsdGeom.Boundable.ComputeExtentFromPlugins(geom, Usd.TimeCode.Default()))
    return geom


def _add_audio(stage: Usd.Stage, audio: Path, folder: Path, clip: Clip, frames: int) -> None:
    """The song plays from frame 0 to the last frame, starting clip.start_time seconds into the file."""
    rel = Path(os.path.relpath(audio, folder)).as_posix()
    if not rel.startswith("../"):
        rel = "./" + rel
    prim = UsdMedia.SpatialAudio.Define(stage, stage.GetDefaultPrim().GetPath().AppendChild(AUDIO_NAME))
    prim.CreateFilePathAttr(Sdf.AssetPath(rel))
    prim.CreateAuralModeAttr(UsdMedia.Tokens.nonSpatial)
    prim.CreatePlaybackModeAttr(UsdMedia.Tokens.onceFromStartToEnd)
    prim.CreateStartTimeAttr(Sdf.TimeCode(0))
    prim.CreateEndTimeAttr(Sdf.TimeCode(frames - 1))
    prim.CreateMediaOffsetAttr(float(clip.start_time))


def _export(layer: Sdf.Layer, target: Path) -> None:
    """Write the layer to `target` (format from the extension); USD's errors become OSError.

    The crate writer warns each time it upgrades a .usdc to version 0.9.0, which the
    SpatialAudio start/end timecode values require; that upgrade is expected, so the
    warning is dropped and any other diagnostic passes through.
    """
    with Tf.DiagnosticTrap() as trap:
        try:
            ok = layer.Export(str(target))
        except Tf.ErrorException as e:
            reasons = "; ".join(getattr(a, "commentary", str(a)) for a in e.args)
            raise OSError(f"USD could not write {target}: {reasons}") from None
        finally:
            trap.EraseMatching(lambda d: isinstance(d, Tf.Warning) and "Upgrading crate file" in d.commentary)
    if not ok:
        raise OSError(f"USD could not write {target}")


def _publish(layer: Sdf.Layer, path: Path) -> None:
    """Export next to `path` under a temporary name, flush it to disk, then rename over `path`."""
    tmp = path.with_name(f".{path.stem}.{uuid.uuid4().hex[:12]}.tmp{path.suffix}")
    try:
        _export(layer, tmp)
        durable_replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):  # keep the original error, not a failed clean-up
            tmp.unlink()
        raise


def encode_layer_data(data: dict) -> dict:
    """customLayerData holding `data`: values USD can type exactly are stored as they are,
    others (None, lists of dictionaries, mixed or empty lists) as JSON text, their keys
    listed under customLayerData["coactive"]["jsonKeys"] so that `read_layer_data` can undo it.
    """
    if not isinstance(data, dict):
        raise ExportError(f"layer_data must be a dict, got {type(data).__name__}")
    out, json_keys = {}, []
    for key, value in data.items():
        if not isinstance(key, str):
            raise ExportError(f"layer_data keys must be strings, got {key!r}")
        if key == RESERVED_KEY:
            raise ExportError(f"layer_data key {RESERVED_KEY!r} is reserved for the exporter")
        native = _usd_value(value)
        if native is None:
            try:
                native = json.dumps(value, default=_json_default)
            except (TypeError, ValueError) as e:
                raise ExportError(f"layer_data[{key!r}] is not JSON-like: {e}") from None
            json_keys.append(key)
        out[key] = native
    out[RESERVED_KEY] = {"jsonKeys": Vt.StringArray(json_keys)}
    return out


_ARRAYS = ((bool, Vt.BoolArray), (int, Vt.Int64Array), (float, Vt.DoubleArray), (str, Vt.StringArray))


def _usd_value(value):
    """`value` as a USD-typed value that reads back equal and of the same Python type, else None."""
    if isinstance(value, np.generic | np.ndarray):
        value = value.tolist()
    if isinstance(value, bool | float | str):
        return value
    if isinstance(value, int):
        return value if -(2**63) <= value < 2**63 else None
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            native = _usd_value(v) if isinstance(k, str) else None
            if native is None:
                return None
            out[k] = native
        return out
    if isinstance(value, list) and value:
        items = [v.item() if isinstance(v, np.generic) else v for v in value]
        for kind, array in _ARRAYS:
            if all(type(v) is kind for v in items):
                if kind is int and not all(-(2**63) <= v < 2**63 for v in items):
                    return None
                return array(items)
    return None


def _json_default(value):
    if isinstance(value, np.generic | np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serializable")


def read_layer_data(path_or_layer: str | os.PathLike | Sdf.Layer) -> dict:
    """The `layer_data` given to write_clip, read back from a written file (JSON-encoded values decoded)."""
    layer = path_or_layer if isinstance(path_or_layer, Sdf.Layer) else Sdf.Layer.FindOrOpen(str(path_or_layer))
    if layer is None:
        raise ExportError(f"cannot open {path_or_layer}")
    custom = dict(layer.customLayerData)
    json_keys = set(custom.pop(RESERVED_KEY, {}).get("jsonKeys", ()))
    return {k: json.loads(v) if k in json_keys else _plain(v) for k, v in custom.items()}


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if hasattr(value, "__len__") and not isinstance(value, str):
        return list(value)
    return value
