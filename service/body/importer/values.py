"""Attribute values of URDF and MJCF elements, checked: numbers, names and revolute limits."""

from __future__ import annotations

import math
import re
from xml.etree.ElementTree import Element

from service.body.rules import CharacterError

CONTINUOUS_LIMITS = (-math.pi, math.pi)
SPHERICAL_LIMIT = math.pi / 4
_NAME = re.compile(r"^[A-Za-z0-9_-]+$")


def floats(text: str | None, n: int, where: str, what: str, default=None, at_least=False) -> tuple[float, ...]:
    if text is None:
        if default is None:
            raise CharacterError(f"{where}: missing {what}")
        return tuple(default)
    parts = text.split()
    if len(parts) < n or (len(parts) > n and not at_least):
        raise CharacterError(f"{where}: {what} must be {n} number{'s' if n > 1 else ''}, got {text!r}")
    try:
        values = tuple(float(p) for p in parts[:n])
    except ValueError:
        raise CharacterError(f"{where}: {what} is not a number: {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise CharacterError(f"{where}: {what} is not finite: {text!r}")
    return values


def scalar(text: str | None, where: str, what: str, positive=False, default=None) -> float:
    value = floats(text, 1, where, what, None if default is None else (default,))[0]
    if positive and value <= 0:
        raise CharacterError(f"{where}: {what} must be positive, got {text!r}")
    return value


def revolute_limits(lo: float, hi: float, where: str, warnings: list[str], scale: float = 1.0) -> list[float]:
    """A revolute range in radians (the file's values times `scale`), clamped to [-pi, pi]."""
    if lo > hi:
        raise CharacterError(f"{where}: limit lower {lo:g} is above upper {hi:g}")
    lo, hi = lo * scale, hi * scale
    if lo < -math.pi or hi > math.pi:
        lo, hi = max(lo, -math.pi), min(hi, math.pi)
        if lo > hi:
            raise CharacterError(f"{where}: limits lie outside [-pi, pi]")
        warnings.append(f"{where}: limits wider than [-pi, pi] clamped to [{lo:.4g}, {hi:.4g}]")
    return [lo, hi]


def required(el: Element, attr: str, where: str) -> str:
    value = el.get(attr)
    if value is None or not value.strip():
        raise CharacterError(f"{where}: missing required attribute {attr!r}")
    return value.strip()


def element_name(el: Element, kind: str, index: int, unnamed: str | None = None) -> tuple[str, str]:
    """The element's checked name and how messages name it; `unnamed` (default "KIND #N") names it when it has none."""
    name = required(el, "name", unnamed or f"{kind} #{index + 1}")
    if not _NAME.match(name):
        raise CharacterError(f"{kind} {name!r}: names must be letters, digits, '_' or '-'")
    return name, f"{kind} {name!r}"
