"""The foot-contact diagram of a gait (seed Figure 3.10): when each foot touches the ground.

`gait_plot(clip, out)` reads the contacts `coactive walk` stores in a gait clip's layer
data and draws one row per foot (or per link of a chain body), a bar wherever it
touches the ground, so a walk, a canter and a bound show their different footfall patterns.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from exporters.usd import ExportError, read_layer_data
from service.seeing.plots import plt, save_figure


class GaitPlotError(ValueError):
    """A file that holds no gait, or a link it does not have; the message says what to do."""


def read_contacts(clip: str | os.PathLike) -> tuple[dict, list[str], np.ndarray, float]:
    """(gait info, link names, (F, L) contacts, fps) from a clip `coactive walk` wrote."""
    path = Path(clip)
    if not path.is_file():
        raise GaitPlotError(f"no gait clip at {path}; write one with `coactive walk`")
    try:
        data = read_layer_data(path)
    except (ExportError, ValueError, RuntimeError) as e:
        raise GaitPlotError(f"cannot read {path} as a USD clip ({e})") from None
    if "contacts" not in data or "gait" not in data:
        raise GaitPlotError(f"{path} holds no gait contacts (a dance clip?); write a gait clip with `coactive walk`")
    c = data["contacts"]
    frames = np.array([[ch == "1" for ch in row] for row in c["frames"]], dtype=bool).T
    return {**data["gait"], "feet": list(c.get("feet", []))}, list(c["links"]), frames, float(c["fps"])


def gait_plot(clip: str | os.PathLike, out: str | os.PathLike, links: list[str] | None = None,
              start: float = 0.0, seconds: float | None = None) -> Path:
    """Write the foot-contact diagram of a gait clip as a PNG.

    Parameters
    ----------
    clip : path
        A .usda/.usdc/.usd written by `coactive walk`.
    out : path
        The PNG (written atomically).
    links : list of str, optional
        Rows to draw, top to bottom; default the clip's feet (every link for a chain body).
    start, seconds : float
        The stretch of the gait to draw (default: all of it).

    Returns
    -------
    Path
    """
    info, names, contacts, fps = read_contacts(clip)
    out = Path(out)
    if out.suffix.lower() != ".png":
        raise GaitPlotError(f"the diagram {out} must end in .png")
    if not out.parent.is_dir():
        raise GaitPlotError(f"cannot write {out}: folder {out.parent} does not exist")
    rows = links or _feet(names, info)
    unknown = [n for n in rows if n not in names]
    if unknown:
        raise GaitPlotError(f"{Path(clip).name} has no links {unknown}; it has {names}")
    first = int(round(start * fps))
    last = len(contacts) if seconds is None else min(len(contacts), first + int(round(seconds * fps)))
    if first >= last:
        raise GaitPlotError(f"the gait lasts {len(contacts) / fps:.2f} s; start {start} s is past it")
    fig, ax = plt.subplots(figsize=(10, 0.45 * len(rows) + 1.4), dpi=100)
    for r, name in enumerate(rows):
        on = contacts[first:last, names.index(name)]
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
        spans = [((first + a) / fps, (b - a) / fps) for a, b in zip(edges[::2], edges[1::2])]
        ax.broken_barh(spans, (r - 0.35, 0.7), color="black")
    ax.set_yticks(range(len(rows)), rows)
    ax.invert_yaxis()
    ax.set_xlim(first / fps, last / fps)
    ax.set_xlabel("time (s)")
    m = info.get("measures", {})
    title = (f"{info.get('character', '')} at {info.get('speed', 0):g} m/s target: mean "
             f"{m.get('mean_speed', float('nan')):.2f} m/s" + ("" if m.get("survived", True) else
                                                               f", ended at {m.get('fall_time') or 0:.1f} s"))
    save_figure(fig, out, title=title)
    return out


def _feet(names: list[str], info: dict) -> list[str]:
    return [n for n in info.get("feet", []) if n in names] or names
