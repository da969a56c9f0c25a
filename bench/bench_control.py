"""The dance controller: each trained policy against the open-loop beat clock, and env throughput.

For every character with a committed policy (policies/NAME.pt), on 32-beat practice
episodes with the moves the policy never practised and tempos drawn with seeds it
never saw, and on whole generated songs choreographed by the pipeline: survival
(the episode or song ends without a fall: a flip or a forbidden link on the ground),
mean imitation reward, share of beats at an extreme pose (joint angles at least 70%
of the way to the move's beat pose, projected on it), and the Beat Alignment Score
(σ = 50 ms, kinematic beats as local minima of the body's speed); for a policy with beat
feedback, the feedback alone (its actor silenced) is judged too, so that the verdict
splits the gain between the two. Throughput:
environment steps per second on one process and on two worker processes, and what
the kinematic target costs as a second client against a second body in the same one.

The number of held-out episodes is `EPISODES`, more for the characters in
`MORE_EPISODES`: one performance's BAS is chaotic in the controller, and the kangaroo's
and the cheetah's paired differences spread five times the salamander's, so 30 episodes
could not tell their gains (+0.015 ± 0.012, +0.010 ± 0.013 on the run of 2026-12-14)
from noise. Their counts were fixed from that 30-episode run's spread, before any run
with them, for about 2.5 standard errors at those means. Performances are judged on
the service's local worker processes (`--workers`); each one is deterministic, so the
figures do not depend on how many.

`python -m bench.bench_control [--episodes N] [--songs N] [--workers N] [CHARACTER ...]`
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from bench.report import write_section
from service.body.character import load
from service.dance.choreography import choreograph_song
from service.learning.dance_env import DanceEnv, PracticeStage, practice_score
from service.dance.controller import POLICIES, closed_loop, load_policy, perform_with_policy
from service.executor import LocalExecutor
from service.dance.performance import Score, beat_alignment_score, kinematic_beats
from service.dance.preparation import DanceOptions, artifact_folder, prepare

GOAL = 0.98
EPISODES = 30
MORE_EPISODES = {"kangaroo": 150, "cheetah": 240}
SONGS = [(96.0, 40.0, 21), (138.0, 40.0, 22), (116.0, 60.0, 23)]


def judge(score: Score, perf, log, danced: np.ndarray) -> dict:
    times = np.array([t for t, _, _ in log])
    rewards = np.array([r for _, r, _ in log])
    angles = np.array([a for _, _, a in log])
    extremes = []
    for b in danced:
        target = score.targets([b], 0.0, led=False)[0]
        norm = float(target @ target)
        if norm < 1e-6:
            continue
        i = int(np.argmin(np.abs(times - b)))
        extremes.append(float(angles[i] @ target) / norm >= 0.7)
    bas = beat_alignment_score(danced, kinematic_beats(perf.speed_times, perf.body_speed), sigma=0.05)
    return {"survived": not perf.fell, "reward": float(rewards.mean()), "extreme": float(np.mean(extremes)),
            "bas": bas}


class FeedbackAlone:
    """The policy's own loop (beat feedback, balance guard and reflex when on) with its actor silenced (action 0):
    what that hand-made closed loop gives without the learned actor."""

    def __init__(self, policy):
        self.control, self._zero = policy.control, np.zeros(len(policy.layers[-1][1]))

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self._zero


def run_both(character, score, policy, lead, danced):
    out = {}
    who = [("policy", policy), ("clock", None)]
    if closed_loop(policy.control):
        who.append(("feedback", FeedbackAlone(policy)))
    for name, p in who:
        log = []
        perf = perform_with_policy(character, score, p, lead=lead, control=policy.control, performer=PracticeStage,
                                   on_step=lambda st: log.append((st.t, st.reward()[0], st.sensed["angles"])))
        out[name] = judge(score, perf, log, danced)
    return out


_LOADED: dict = {}


def perform_item(item) -> dict:
    """One (character name, score, danced beats, lead) judged in a worker process, its character and policy kept."""
    name, score, danced, lead = item
    if name not in _LOADED:
        _LOADED.clear()
        _LOADED[name] = load(name), load_policy(POLICIES / f"{name}.pt")
    character, policy = _LOADED[name]
    return run_both(character, score, policy, lead, danced)


def vocabulary_rows(moves: np.ndarray, practised: np.ndarray) -> np.ndarray:
    """Indices in `moves` (the calm vocabulary) of the practised moves found there: a policy that practised
    bold-space moves or the bold vocabulary (`train-dance --energy bold`) numbers its moves its own way."""
    return np.array([i for i, m in enumerate(moves) if any(np.array_equal(m, p) for p in practised)], dtype=int)


def held_out(name, policy, moves, lead, episodes: int, move_leads=None) -> list[tuple]:
    """The held-out practice episodes as work items for `perform_item`."""
    pool = vocabulary_rows(moves, policy.moves[np.array(policy.meta["held_out_moves"], dtype=int)])
    pool = pool if len(pool) else np.arange(len(moves))
    leads = None if move_leads is None else np.asarray(move_leads)[pool]
    items = []
    for e in range(episodes):
        score = practice_score(np.random.default_rng(50_000 + e), moves[pool], 2, policy.control, leads)
        danced = score.beats[score.count_beats[0, 0]:score.count_beats[-1, 1] + 1]
        items.append((name, score, danced, lead))
    return items


def songs(name, vocab, count: int) -> list[tuple]:
    """The generated songs, analysed and choreographed, as work items for `perform_item`."""
    import tempfile
    from pathlib import Path

    import soundfile as sf

    from service.music.analysis import analyze
    from service.music.songgen import SongSpec, synthesize

    items = []
    with tempfile.TemporaryDirectory() as tmp:
        for bpm, seconds, seed in SONGS[:count]:
            song = synthesize(SongSpec(bpm=bpm, duration=seconds), seed=seed)
            path = Path(tmp) / f"song{seed}.wav"
            sf.write(path, song.y, song.sr)
            music = analyze(path)
            chor = choreograph_song(music, vocab.features, vocab.graph, seed=0)
            score = vocab.score(music.beats, music.count_beats, chor.moves, music.duration)
            danced = music.beats[(music.beats >= music.eight_counts[0, 0]) & (music.beats <= music.eight_counts[-1, 1])]
            items.append((name, score, danced, vocab.lag))
    return items


def steps_per_second(character, moves, lead, workers: int, move_leads=None, steps: int = 600) -> float:
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    fns = [lambda i=i: DanceEnv(character, moves, lead=lead, level=2, seed=i, move_leads=move_leads)
           for i in range(workers)]
    venv = DummyVecEnv(fns) if workers == 1 else SubprocVecEnv(fns, start_method="forkserver")
    try:
        venv.reset()
        rng = np.random.default_rng(0)
        act = lambda: rng.uniform(-1, 1, (workers, *venv.action_space.shape))  # noqa: E731
        for _ in range(20):
            venv.step(act())
        t = time.perf_counter()
        for _ in range(steps // workers):
            venv.step(act())
        return (steps // workers) * workers / (time.perf_counter() - t)
    finally:
        venv.close()


def kinematic_cost(character, moves, reps: int = 200) -> tuple[float, float]:
    """ms per control step for the kinematic target: a second client posed by reset, or a second body stepped too."""
    import pybullet

    env = DanceEnv(character, moves, level=2, seed=0)
    st = env.stage
    try:
        t = time.perf_counter()
        for _ in range(reps):
            st._pose_kinematic(st.score.targets([st.t], 0.0, led=False)[0], np.zeros(2), 0.0)
            st._links(st.kinematic, velocity=False)
        separate = (time.perf_counter() - t) / reps * 1000
        w = st.world
        t = time.perf_counter()
        for _ in range(reps // 4):
            w.step(st.substeps)
        alone = (time.perf_counter() - t) / (reps // 4)
        ghost = w.client.loadURDF(_urdf(character), [2, 0, 1], useFixedBase=True)
        for link in range(-1, w.client.getNumJoints(ghost)):
            w.client.setCollisionFilterGroupMask(ghost, link, 0, 0)
        t = time.perf_counter()
        for _ in range(reps // 4):
            w.step(st.substeps)
        with_ghost = (time.perf_counter() - t) / (reps // 4)
        w.client.removeBody(ghost)
        del pybullet
        return separate, (with_ghost - alone) * 1000
    finally:
        env.close()


def _urdf(character) -> str:
    import tempfile

    from service.body.character import to_urdf

    f = tempfile.NamedTemporaryFile("w", suffix=".urdf", delete=False)
    f.write(to_urdf(character))
    f.close()
    return f.name


def goal_wall(meta: dict, clock: float, policy: float) -> str:
    """When training reached the survival goal on held-out moves: before it began, by the exported step, or not."""
    if clock >= GOAL:
        return "0 s (the clock, step 0, meets it)"
    steps, wall, exported = meta.get("steps") or 0, meta.get("wall_seconds") or 0.0, meta.get("exported_steps") or 0
    if policy >= GOAL and steps:
        return f"about {wall * exported / steps:.0f} s (exported step {exported}, wall pro rata)"
    return f"not reached in {wall:.0f} s of training"


def mean_of(rows: list[dict], who: str, key: str) -> float:
    return float(np.mean([r[who][key] for r in rows]))


def judge_character(name: str, executor, episodes: int | None, song_count: int):
    """Its held-out episodes and songs, each performed by the policy, the clock and the actor-silenced loop."""
    ch = load(name)
    policy = load_policy(POLICIES / f"{name}.pt")
    vocab = prepare(ch, DanceOptions()).vocabulary
    if policy.meta.get("vocabulary") != artifact_folder(ch, DanceOptions()).name:
        print(f"{name}: the policy practised another vocabulary; judged on this one anyway")
    t = time.perf_counter()
    episodes = episodes or MORE_EPISODES.get(name, EPISODES)
    sung = songs(name, vocab, song_count)
    items = sung + held_out(name, policy, vocab.moves, vocab.lag, episodes, vocab.move_leads)
    rows = executor.map(perform_item, items)  # the long songs first, so that neither worker is left with one at the end
    print(f"{name}: judged {len(items)} performances in {time.perf_counter() - t:.0f} s", flush=True)
    return ch, policy, vocab, rows[len(sung):], rows[:len(sung)]


def loop_name(control) -> str:
    """The hand-made closed loop a policy's actor rides on, in words."""
    parts = ["beat feedback"] * (control.beat_feedback > 0) + ["balance guard"] * (control.balance_guard > 0) \
        + ["balance reflex"] * (control.balance_reflex != 0)
    return ", ".join(parts[:-1]) + " and " + parts[-1] if len(parts) > 1 else "".join(parts)


def verdict(name: str, policy, both: list[dict]) -> str:
    """Survival and the paired BAS difference against the clock, with the actor-silenced loop's share of it."""
    diff = np.array([r["policy"]["bas"] - r["clock"]["bas"] for r in both])
    se = diff.std(ddof=1) / np.sqrt(len(diff))
    if "feedback" in both[0]:
        alone = np.array([r["feedback"]["bas"] - r["clock"]["bas"] for r in both])
        actor = diff - alone
        loop = loop_name(policy.control)
        ablation = (f"; of which the {loop} alone (actor silenced) {alone.mean():+.3f} ± "
                    f"{alone.std(ddof=1) / np.sqrt(len(alone)):.3f}, surviving "
                    f"{100 * mean_of(both, 'feedback', 'survived'):.0f}%, and the actor on top of it "
                    f"{actor.mean():+.3f} ± {actor.std(ddof=1) / np.sqrt(len(actor)):.3f}")
    else:
        ablation = "; no beat feedback, balance guard nor reflex"
    beats = ("beats it" if diff.mean() > 2 * se else
             "ahead of it by less than two standard errors, within the noise" if diff.mean() > 0 else "does NOT beat it")
    survives = mean_of(both, "policy", "survived") >= mean_of(both, "clock", "survived")
    return (f"- {name}: survives {'at least as often as' if survives else 'LESS often than'} "
            f"the clock; BAS {mean_of(both, 'policy', 'bas'):.3f} against {mean_of(both, 'clock', 'bas'):.3f} "
            f"({beats}; paired difference {diff.mean():+.3f}, standard error {se:.3f} over {len(diff)} performances"
            f"{ablation})")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("characters", nargs="*")
    ap.add_argument("--episodes", type=int, help=f"held-out episodes for every character (default {EPISODES}, "
                    f"and {', '.join(f'{k} {v}' for k, v in MORE_EPISODES.items())})")
    ap.add_argument("--songs", type=int, default=len(SONGS))
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--print-only", action="store_true", help="print the section instead of writing BENCHMARKS.md "
                    "(a check of some characters, which would otherwise replace the table of all five)")
    args = ap.parse_args()
    names = args.characters or sorted(p.stem for p in POLICIES.glob("*.pt"))
    load_average = os.getloadavg()[0]
    table = ["| character | set | survival policy | survival clock | reward policy | reward clock | "
             "extreme beats policy | extreme beats clock | BAS policy | BAS clock |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    speed = ["| character | env steps/s, 1 process | env steps/s, 2 workers | kinematic target, 2nd client (ms/step) | "
             "2nd body stepped in the same client (ms/step) | training steps | training wall (s) | "
             "held-out survival, clock (step 0) | held-out survival, policy | wall time to the 98% survival goal | "
             "beat weight | beat feedback | balance guard | balance reflex |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    verdicts = []
    judged = {}
    executor = LocalExecutor(args.workers)
    try:
        for name in names:
            judged[name] = judge_character(name, executor, args.episodes, args.songs)
    finally:
        executor.shutdown()  # before the throughput figures, so that no worker process competes with them
    for name in names:
        ch, policy, vocab, h, s = judged[name]
        for label, rows in (("held-out moves, 32 beats", h), ("full songs", s)):
            cells = [f"{mean_of(rows, w, k):.3f}" if k != "survived" else f"{100 * mean_of(rows, w, k):.0f}%"
                     for k in ("survived", "reward", "extreme", "bas") for w in ("policy", "clock")]
            table.append(f"| {name} | {label} ({len(rows)}) | " + " | ".join(cells) + " |")
        verdicts.append(verdict(name, policy, h + s))
        train_idx = vocabulary_rows(vocab.moves, policy.moves[np.array(policy.meta["train_moves"], dtype=int)])
        train_moves, train_leads = vocab.moves[train_idx], vocab.move_leads[train_idx]
        one = steps_per_second(ch, train_moves, vocab.lag, 1, train_leads)
        two = steps_per_second(ch, train_moves, vocab.lag, 2, train_leads)
        separate, ghost = kinematic_cost(ch, train_moves)
        clock_survival, policy_survival = mean_of(h, "clock", "survived"), mean_of(h, "policy", "survived")
        speed.append(f"| {name} | {one:.0f} | {two:.0f} | {separate:.2f} | {ghost:.2f} | {policy.meta.get('steps')} | "
                     f"{policy.meta.get('wall_seconds')} | {100 * clock_survival:.0f}% | {100 * policy_survival:.0f}% | "
                     f"{goal_wall(policy.meta, clock_survival, policy_survival)} | {policy.control.beat_weight:g} | "
                     f"{policy.control.beat_feedback:g} | {policy.control.balance_guard or 'off'} | "
                     f"{policy.control.balance_reflex or 'off'} |")
    counts = "" if args.episodes else (
        f"; held-out episodes: {EPISODES} per character, "
        + ", ".join(f"{v} for the {k}" for k, v in MORE_EPISODES.items())
        + " (their differences spread most; the counts were fixed from the spread of the last 30-episode run, "
        "for about 2.5 standard errors at its means)")
    body = (
        "Each policy (its actor, its beat feedback when it has one: each of a move's two beat poses led by a "
        "share of its last judged timing error, its balance guard when on: the move shrunk toward rest while "
        "the root tips, and its balance reflex when on: the midline joints rolled against a sideways tilt) "
        "against the open-loop beat clock it corrects (action 0 without any of them; each move led by "
        "its own measured lag), on 32-beat practice episodes with the "
        "vocabulary moves the policy never practised (every fourth) at tempos drawn with unseen seeds (80-160 BPM), "
        "and on whole generated songs choreographed by the pipeline. Survival: no flip and no forbidden link on the "
        "ground (goal >= 98%). Reward: the environment's reward per control step (imitation and beat timing), "
        "in [0, 1], both columns weighted as the policy was trained (its beat weight is in the table below). "
        "Extreme beats: "
        "share of beats on which the joint angles, projected on the move's beat pose, reach 70% of it. BAS: Beat "
        "Alignment Score, sigma 50 ms, kinematic beats as local minima of the body's speed. One performance's BAS "
        "is chaotic in the controller: the clock nudged by a constant action of 0.002 (its clocks half a "
        "millisecond ahead) moved single episodes' BAS by up to 0.12 on the kangaroo, so the verdicts give the "
        "paired difference and its standard error" + counts + ".\n\n"
        + "\n".join(table) + "\n\n" + "\n".join(verdicts) + "\n\n"
        "Throughput: environment steps per second (30 Hz control, 8 physics substeps) with random actions, one "
        f"process, and two SubprocVecEnv workers (load average {load_average:.2f} when the benchmark started). "
        "The kinematic target as a second pybullet client posed by resetting its joints costs the "
        "first figure per control step; a second body in the same client costs the second for its extra stepping "
        "alone (its own pose reset not counted).\n\n" + "\n".join(speed)
    )
    if not args.print_only:
        write_section("control", "Dance controller: trained policy against the open-loop beat clock", body)
    print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
