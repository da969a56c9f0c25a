"""Babble and vocabulary of every built-in character.

Per character: babble poses per second on one worker process and on two (the scaling
ratio), babble's cost against bare physics stepping (the same episodes, same starts and
targets, stepped in one world with nothing read, recorded or checked), and the moves random
exploration found against the physics validations it spent. Baseline for the ratios:
one worker, and bare stepping.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.report import median, write_section  # noqa: E402
from characters.build import BUILTINS  # noqa: E402
from service.motion.babble import BabbleConfig, babble, babble_ranges, episode_rng, sample_target  # noqa: E402
from service.body.character import load  # noqa: E402
from service.motion.moves import ExplorationConfig, ValidityConfig, random_exploration  # noqa: E402
from service.body.physics import DEFAULT_DT, World  # noqa: E402

EPISODES = 96
REPEATS = 3


def bare_steps_per_second(character, config: BabbleConfig) -> float:
    """Physics steps per second of the same episodes (same starts and targets) with nothing read or checked."""
    angle, velocity = babble_ranges(character, config.preferred_axis)
    steps = round(config.duration / DEFAULT_DT)
    with World(character) as w:
        w.set_pose(np.zeros(character.dof_count))
        start = w.save()
        t = time.perf_counter()
        for e in range(config.episodes):
            rng = episode_rng(config.seed, e)
            w.restore(start)
            w.set_pose(rng.uniform(*angle.T), rng.uniform(*velocity.T))
            w.drive(sample_target(character, rng, config.follow_probability, angle))
            w.step(steps)
        return config.episodes * steps / (time.perf_counter() - t)


def babble_rate(character, workers: int) -> tuple[float, float, object]:
    """Median over repeats of (poses per second, physics steps per second) and the last corpus."""
    runs = []
    for _ in range(REPEATS):
        corpus = babble(character, BabbleConfig(episodes=EPISODES, seed=0, workers=workers))
        runs.append((corpus.poses_per_second, corpus.steps / corpus.seconds, corpus))
    return median(r[0] for r in runs), median(r[1] for r in runs), runs[-1][2]


def main() -> None:
    load_before = os.getloadavg()
    rows, vocab_rows = [], []
    for name in BUILTINS:
        ch = load(name)
        one, one_steps, corpus = babble_rate(ch, 1)
        two, _, _ = babble_rate(ch, 2)
        bare = median(bare_steps_per_second(ch, corpus.config) for _ in range(REPEATS))
        rows.append((name, ch.dof_count, corpus.kept, corpus.kept + corpus.discarded, len(corpus.poses),
                     one, two, two / one, bare / one_steps))
        t = time.perf_counter()
        found = random_exploration(ch, ExplorationConfig())
        vocab_rows.append((name, len(found.moves), found.attempts, len(found.moves) / max(1, found.attempts),
                           time.perf_counter() - t, found.failures))
        print(name, rows[-1], vocab_rows[-1], flush=True)
    load_after = os.getloadavg()
    babble_table = "\n".join(
        f"| {n} | {d} | {k}/{e} | {p} | {a:.0f} | {b:.0f} | {r:.2f}x | {o:.2f}x |" for n, d, k, e, p, a, b, r, o in rows
    )
    vocab_table = "\n".join(
        f"| {n} | {m} | {a} | {r:.2f} | {s:.0f} | {', '.join(f'{k}: {v}' for k, v in sorted(f.items())) or '-'} |"
        for n, m, a, r, s, f in vocab_rows
    )
    v = ValidityConfig()
    validation_seconds = v.periods * v.period
    body = f"""
Babble: {EPISODES} episodes of 0.5 s (seed 0), median of {REPEATS} runs; poses are recorded (unmirrored)
poses per wall-clock second, corpus size counts the mirrored poses too. The overhead is babble's wall time
per physics step against bare stepping of the same episodes (same starts and targets, one world, nothing
read, recorded or checked, discarded episodes run to the end); it includes the worlds' start and the checks.
The machine was shared with other engineers' jobs: load average {load_before[0]:.1f} at the start and
{load_after[0]:.1f} at the end on {os.cpu_count()} cores, so the two-worker figures in particular are
what was left over, not what two free cores give.

| character | DOF | episodes kept | corpus poses | poses/s, 1 worker | poses/s, 2 workers | scaling | overhead vs bare physics |
|---|---|---|---|---|---|---|---|
{babble_table}

Vocabulary: random exploration (Algorithm 1) with the pipeline's defaults (24 moves wanted, give up after 40
failures in a row); every attempt is one {validation_seconds:g} s validation in physics.

| character | moves | validation attempts | moves per attempt | seconds | failures |
|---|---|---|---|---|---|
{vocab_table}
"""
    write_section("characters", "Characters: babble and vocabulary", body, command="python -m bench.bench_characters")
    print(body)


if __name__ == "__main__":
    main()
