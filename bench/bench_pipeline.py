"""The main job's speed: `dance` end to end on a 3-minute song, stage by stage, and physics overhead.

Baselines: bare `stepSimulation` on the same character (the physics cost no controller
can avoid) and real time (the song's length). The default controller (`auto`: the
committed policy when it improved on the clock in training by 0.01 validation BAS), the open-loop beat clock
and the committed policy (`--controller policy`) are all timed, since the policy's
sensing and actor cost time the clock does not.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import soundfile as sf

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.report import median, write_section  # noqa: E402
from service.motion.babble import BabbleConfig  # noqa: E402
from service.body.character import load  # noqa: E402
from service.body.physics import World  # noqa: E402
from service.dance.preparation import DanceOptions  # noqa: E402
from service.pipeline import dance  # noqa: E402
from service.music.songgen import SongSpec, synthesize  # noqa: E402

RUNS = int(os.environ.get("BENCH_RUNS", "3"))


def bare_steps_per_second(character, steps=2400) -> float:
    with World(character) as w:
        w.set_pose(np.zeros(character.dof_count))
        w.drive(np.zeros(character.dof_count))
        t = time.perf_counter()
        for _ in range(steps):
            w.client.stepSimulation()
        return steps / (time.perf_counter() - t)


def main() -> None:
    character = load("salamander")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        os.environ["COACTIVE_HOME"] = str(tmp / "home")
        song = synthesize(SongSpec(bpm=122.0, duration=180.0, style="rock", syncopation=0.2), seed=11)
        path = tmp / "song3min.wav"
        sf.write(path, song.y, song.sr)
        workers = os.cpu_count() or 1  # as `coactive dance` runs by default (--workers)
        options = DanceOptions(babble=BabbleConfig(workers=workers))
        t = time.perf_counter()
        first = dance(path, "salamander", tmp / "first.usda", options).to_dict()
        first_total = time.perf_counter() - t
        runs, totals, clock_runs, clock_totals, policy_runs, policy_totals = [], [], [], [], [], []
        for i in range(RUNS):
            for controller, got, took in (("auto", runs, totals), ("clock", clock_runs, clock_totals),
                                          ("policy", policy_runs, policy_totals)):
                t = time.perf_counter()
                got.append(dance(path, "salamander", tmp / f"{controller}{i}.usda", options, controller=controller).to_dict())
                took.append(time.perf_counter() - t)
    bare = median([bare_steps_per_second(character) for _ in range(3)])
    stage = {k: median([r["timings"][k] for r in runs]) for k in runs[0]["timings"]}
    perf_rt = song.duration / stage["performance"]
    steps = song.duration * 240
    perf_sps = steps / stage["performance"]
    clock_perf = median([r["timings"]["performance"] for r in clock_runs])
    clock_sps = steps / clock_perf
    policy_perf = median([r["timings"]["performance"] for r in policy_runs])
    policy_sps = steps / policy_perf
    vocab = first["vocabulary_size"]
    body = f"""
Salamander, a generated 3-minute song (122 BPM), default options (babble
{options.babble.episodes} episodes, {options.exploration.count}-move vocabulary, beam width {options.beam_width}),
artifacts cached after the first run. Median of {RUNS} cached runs. Default controller:
{runs[0]['controller']}.

| stage | median s | goal |
|---|---|---|
| `dance` end to end (cached) | {median(totals):.2f} | < 60 |
| music analysis | {stage['music']:.2f} | < 10 |
| beam search | {stage['choreography'] * 1000:.1f} ms | < 100 ms |
| physics performance, default controller | {stage['performance']:.2f} ({perf_rt:.2f}x real time) | >= 5x real time |
| USD export + PNG | {stage['export']:.2f} | < 2 |
| `dance --controller clock` end to end (cached) | {median(clock_totals):.2f} | < 60 |
| physics performance, open-loop beat clock | {clock_perf:.2f} ({song.duration / clock_perf:.2f}x real time) | >= 5x real time |
| `dance --controller policy` end to end (cached) | {median(policy_totals):.2f} | < 60 |
| physics performance, committed policy | {policy_perf:.2f} ({song.duration / policy_perf:.2f}x real time) | >= 5x real time |

First run (no cache, {workers} worker processes as `coactive dance` uses by default): {first_total:.1f} s in all,
of which babble {first['timings']['babble']:.1f} s and the vocabulary ({vocab} moves, found by random exploration, features and lags) {first['timings']['vocabulary']:.1f} s.
The character stayed on its feet: {not runs[0]['fell']} (clock: {not clock_runs[0]['fell']}, policy:
{not policy_runs[0]['fell']}); Beat Alignment Score {runs[0]['beat_alignment_score']:.3f} (clock:
{clock_runs[0]['beat_alignment_score']:.3f}, policy: {policy_runs[0]['beat_alignment_score']:.3f}; σ = 50 ms).

Physics overhead: bare `stepSimulation` on the salamander steps {bare:.0f} times a second;
the performance (PD targets every step, link frames at 30 Hz, body speed at 120 Hz,
contact checks) steps {perf_sps:.0f} times a second with the default controller, a ratio of {bare / perf_sps:.2f}
against bare stepping, {clock_sps:.0f} times a second with the clock, a ratio of {bare / clock_sps:.2f}, and
{policy_sps:.0f} times a second with the policy, a ratio of {bare / policy_sps:.2f}. The policy's extra cost per
30 Hz control step is the stage's sensing of body and kinematic target, the observation and the actor.
"""
    write_section("pipeline", "The main job (dance)", body, command="python -m bench.bench_pipeline")
    print(body)


if __name__ == "__main__":
    main()
