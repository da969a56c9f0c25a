"""Rotations of URDF and MJCF frames, and the one primitive shape of a character link (`primitive_link`)."""

from __future__ import annotations

import math

import numpy as np

from service.body.rules import MAX_LENGTH, MAX_MASS, MIN_MASS, MIN_SIZE, CharacterError

MIN_CAPSULE_LENGTH = 1e-3
# sane physical ranges: finite values far outside them still break the simulation


def rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def axis_angle_matrix(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    norm = np.linalg.norm(a)
    if norm < 1e-12:
        return np.eye(3)
    x, y, z = a / norm
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def quat_matrix(w: float, x: float, y: float, z: float, where: str) -> np.ndarray:
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if norm < 1e-12:
        raise CharacterError(f"{where}: quat must not be zero")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _aligned_axis(v: np.ndarray) -> int | None:
    """Index of the link axis that v lies along (either direction), or None."""
    v = np.asarray(v, dtype=float) / max(np.linalg.norm(v), 1e-12)
    i = int(np.argmax(np.abs(v)))
    return i if abs(abs(v[i]) - 1) < 1e-6 else None


def primitive_link(kind: str, dims: tuple[float, ...], rotation: np.ndarray, offset, mass: float,
           where: str, warnings: list[str]) -> dict:
    """A character link from a primitive: box full extents, sphere (r,), capsule/cylinder (r, length) along the geometry's z."""
    if not all(MIN_SIZE <= d <= MAX_LENGTH for d in dims):
        raise CharacterError(f"{where}: {kind} sizes must lie between {MIN_SIZE:g} and {MAX_LENGTH:g} m, "
                             f"got {', '.join(f'{d:g}' for d in dims)}")
    if any(abs(v) > MAX_LENGTH for v in offset):
        raise CharacterError(f"{where}: origin lies more than {MAX_LENGTH:g} m from the link frame")
    if not MIN_MASS <= mass <= MAX_MASS:
        raise CharacterError(f"{where}: mass {mass:g} kg must lie between {MIN_MASS:g} and {MAX_MASS:g} kg")
    link = {"mass": mass, "offset": [float(v) for v in offset]}
    if kind == "sphere":
        return {"shape": "sphere", "size": [dims[0]], **link}
    if kind == "box":
        axes = [_aligned_axis(rotation[:, k]) for k in range(3)]
        if None in axes:
            raise CharacterError(f"{where}: box is rotated off the link's axes; the character model holds axis-aligned boxes")
        size = [0.0, 0.0, 0.0]
        for k, i in enumerate(axes):
            size[i] = dims[k]
        return {"shape": "box", "size": size, **link}
    axis = _aligned_axis(rotation[:, 2])
    if axis is None:
        raise CharacterError(f"{where}: {kind} is rotated off the link's axes; it must lie along x, y or z")
    radius, length = dims
    if kind == "cylinder":
        capsule = max(length - 2 * radius, MIN_CAPSULE_LENGTH)
        warnings.append(f"{where}: cylinder imported as a capsule of radius {radius:g} and overall length {capsule + 2 * radius:g}")
        length = capsule
    return {"shape": "capsule", "axis": "xyz"[axis], "size": [radius, length], **link}
