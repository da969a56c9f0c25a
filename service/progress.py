"""The one progress type of every long stage: `progress(stage, done, total)`, and a terminal bar for it.

Library code takes a `Progress` and calls it as work gets done; the CLI passes
`progress_bar`, the server a callback that records the job's progress.
"""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Callable

from tqdm import tqdm

Progress = Callable[[str, float, float], None]  # (stage, done, total)

UNITS = {"performance": "s", "babble": "episodes", "preview": "frames", "gallery": "coactivations", "train": "steps"}


def silent(stage: str, done: float, total: float) -> None:
    """A Progress that shows nothing."""


def progress_bar(quiet: bool = False) -> Progress:
    """A Progress drawing one tqdm bar per stage on stderr, or `silent` when `quiet`.

    Parameters
    ----------
    quiet : bool
        Draw nothing.

    Returns
    -------
    Progress
        Every stage reports its running total.
    """
    if quiet:
        return silent
    bars: dict[str, tqdm] = {}

    def update(stage: str, done: float, total: float) -> None:
        bar = bars.get(stage)
        if bar is None:
            bar = bars[stage] = tqdm(total=round(total, 1), desc=stage, unit=UNITS.get(stage, "moves"), leave=False,
                                     file=sys.stderr,
                                     bar_format="{desc:>12} {bar} {n:.0f}/{total:.0f} {unit} [{elapsed}<{remaining}]")
        if done > bar.total:  # work past its estimate (PPO's last rollout) grows the bar: tqdm fails on n > total
            bar.total = done
        bar.update(done - bar.n)

    return update


@dataclass
class Timings:
    """Wall-clock seconds per named stage of a job, summed when a stage runs more than once."""

    stages: dict[str, float] = field(default_factory=dict)

    @contextmanager
    def stage(self, name: str):
        t = time.perf_counter()
        try:
            yield
        finally:
            self.stages[name] = self.stages.get(name, 0.0) + time.perf_counter() - t


def counter(progress: Progress, stage: str, total: float) -> Callable[[float], None]:
    """A callback taking amounts of newly finished work (items, seconds), reported to `progress` as a
    running total of `stage`."""
    done = [0.0]

    def tick(n: float) -> None:
        done[0] += n
        progress(stage, done[0], total)

    return tick
