"""Bold dances (issue 28): calm against bold vocabulary, open-loop clock against trained policy, per character.

For every built-in character: its calm vocabulary (the cached default one) and a small bold
vocabulary built on it (`energy.bold_vocabulary`: the calm moves judged again by the
controller, and `--bold` new moves from the bold move space, each judged by the open-loop
clock and, where the clock falls, the committed policy, at 120, 80 and 160 BPM). Then, on
practice episodes with unseen seeds (tempo 80-160 BPM, one random move per count, 4 counts) and
on whole generated songs choreographed by the pipeline's beam search:

- survival (no flip, no forbidden link on the ground),
- Beat Alignment Score against the beats the counts cover (sigma 50 ms),
- each body's RMS excursion about its mean position in body lengths: the median over the
  bodies and the 90th percentile, each the median over the performances,
- the share of each active DOF's range used (max - min of its angle over the range), the
  median over the DOFs the vocabulary moves,
- of the bold-space moves the clock drops (lets fall, or dances off the beat: `energy.judge_move`),
  the share the policy held.

"calm" dances the calm vocabulary; "bold" draws its practice moves from the lively and bold
tiers only (the moves the calm vocabulary lacks) and choreographs songs with energy bold. The
clock dances only the moves it holds (as `energy_vocabulary` gives them to it); the policy
all. The bold vocabularies are cached under ~/.cache/coactive-bench/bold (`cached_bold`), shared
with `bench.bold_frames`; the build column gives the build's own time either way. One
process, deterministic: `nice -n 10 python -m bench.bench_bold [--bold N] [--episodes N]
[--songs N] [--coordinated SHARE] [CHARACTER ...]`.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import soundfile as sf

from bench.report import write_section
from service import store
from service.body.character import load
from service.dance.choreography import choreograph_song
from service.dance.controller import committed_policy, load_policy, perform_with_policy
from service.dance.energy import JUDGE_RULE, bold_vocabulary, energy_vocabulary, judging_policy, retier
from service.dance.performance import Score, beat_alignment_score, kinematic_beats
from service.dance.preparation import DanceOptions, prepare
from service.dance.vocabulary import Vocabulary
from service.motion.babble import BabbleConfig
from service.motion.moves import MOVE_SPACES, ExplorationConfig, active_dofs, body_length_cache
from service.music.analysis import analyze
from service.music.songgen import SongSpec, synthesize
from service.store import read_json, write_json

CHARACTERS = ("salamander", "snake", "caterpillar", "kangaroo", "cheetah")
SONGS = [(108.0, 30.0, 31), (132.0, 30.0, 32)]
EPISODE_SEED = 9000  # practice episodes' seeds start here: none of training's or the vocabulary's
CACHE = Path.home() / ".cache" / "coactive-bench" / "bold"
BOLD_SEED = 1  # the bold exploration's seed


def try_coordinated(share: float | None) -> None:
    """Explore this process's bold space (and the dance workers it forks) with `share` of its fresh moves along the
    babble's coordinations (`MoveSpace.coordinated`; docs/bold.md *Bold moves along the babble's coordinations*);
    None leaves the space as the product has it. The space keys the cached vocabularies, so neither run reads the
    other's."""
    if share is not None:
        if not 0.0 <= share <= 1.0:
            raise SystemExit(f"--coordinated takes a share from 0 to 1, got {share:g}")
        MOVE_SPACES["bold"] = replace(MOVE_SPACES["bold"], coordinated=share)


def bold_folder(ch, calm_artifacts, count: int) -> Path:
    """Where `cached_bold` keeps the bold vocabulary of `count` bold-space moves on the calm one."""
    key = store.key(ch.source_hash, calm_artifacts.folder.name, count, BOLD_SEED, judging_policy(ch)[1], JUDGE_RULE,
                    asdict(MOVE_SPACES["bold"]))
    return CACHE / f"{ch.name}-{key}"


def cached_bold(ch, calm_artifacts, count: int) -> tuple[Vocabulary, float, bool]:
    """The bold vocabulary of `count` bold-space moves on the calm one, the seconds its build took and whether it
    came from the cache (~/.cache/coactive-bench/bold, keyed by the character file, the calm vocabulary, the count,
    the seed, the judging policy's hash and the judge's rule, so a retrained policy or a new rule builds it again)."""
    folder = bold_folder(ch, calm_artifacts, count)
    if (folder / "vocabulary.json").exists():
        built = read_json(folder / "build.json")["seconds"] if (folder / "build.json").exists() else float("nan")
        return retier(ch, Vocabulary.load(folder)), built, True
    t0 = time.perf_counter()
    config = replace(ExplorationConfig(), count=count, seed=BOLD_SEED)
    vocab = bold_vocabulary(ch, calm_artifacts.vocabulary, config, judge=judging_policy(ch),
                            coactivations=calm_artifacts.coactivations.matrix(config.coactivations))
    built = time.perf_counter() - t0
    vocab.save(folder)
    write_json(folder / "build.json", {"seconds": built})
    return vocab, built, False


def episode(rng: np.random.Generator, moves: np.ndarray, leads: np.ndarray, counts: int = 4) -> Score:
    interval = 60.0 / rng.uniform(80.0, 160.0)
    beats = interval * np.arange(1, 4 * counts + 4)
    picks = rng.integers(0, len(moves), counts)
    count_beats = np.array([[1 + 4 * i, 1 + 4 * (i + 1)] for i in range(counts)])
    return Score(beats=beats, count_beats=count_beats, moves=[moves[i] for i in picks],
                 duration=float(beats[4 * counts + 2]), leads=leads[picks])


def measure(character, score: Score, policy, lead: float, danced: np.ndarray, moving: np.ndarray) -> dict:
    angles = []
    perf = perform_with_policy(character, score, policy, lead=lead,
                               on_step=lambda s: angles.append(s.sensed["angles"].copy()))
    p = perf.link_positions
    d = p - p.mean(axis=0, keepdims=True)
    rms = np.sqrt((d * d).sum(axis=2).mean(axis=0)) / body_length_cache(character)
    a = np.array(angles)
    span = np.maximum(character.upper - character.lower, 1e-9)
    share = (a.max(axis=0) - a.min(axis=0)) / span
    bas = beat_alignment_score(danced, kinematic_beats(perf.speed_times, perf.body_speed), sigma=0.05)
    return {"survived": not perf.fell, "bas": bas if not perf.fell else 0.0, "p50": float(np.median(rms)),
            "p90": float(np.percentile(rms, 90)), "range": float(np.median(share[moving])) if moving.any() else 0.0}


def songs(count: int, tmp: Path) -> list:
    out = []
    for bpm, seconds, seed in SONGS[:count]:
        song = synthesize(SongSpec(bpm=bpm, duration=seconds), seed=seed)
        path = tmp / f"song{seed}.wav"
        sf.write(path, song.y, song.sr)
        out.append(analyze(path))
    return out


def judge_character(name: str, bold_count: int, episodes: int, music: list) -> dict:
    ch = load(name)
    t0 = time.perf_counter()
    artifacts = prepare(ch, DanceOptions(babble=BabbleConfig(workers=1)))
    calm = artifacts.vocabulary
    policy_path = committed_policy(ch)
    policy = load_policy(policy_path) if policy_path else None
    stats: dict = {}
    bold, build, cached = cached_bold(ch, artifacts, bold_count)
    # the bold-space moves: those not among the calm vocabulary's (a tier of calm among them is calm by motion)
    new = [i for i, m in enumerate(bold.moves) if not any(np.array_equal(m, c) for c in calm.moves)]
    held_by_policy = sum(bold.holders[i] == "policy" for i in new)
    calm_dropped = len(calm) - (len(bold) - len(new))
    attempts = bold.attempts - calm.attempts
    stats.update(name=name, calm=len(calm), bold_new=len(new), lively=sum(bold.tiers[i] == "lively" for i in new),
                 boldtier=sum(bold.tiers[i] == "bold" for i in new),
                 calmtier=sum(bold.tiers[i] == "calm" for i in new),
                 attempts=attempts,
                 clock_dropped=attempts - (len(new) - held_by_policy), policy_held=held_by_policy,
                 calm_dropped=calm_dropped, build=build, cached=cached,
                 half=sum(bool(np.all(bold.moves[i][active_dofs(bold.moves[i]), 1] == 0.5)) for i in new))
    rows = {}
    for vocab_name in ("calm", "bold"):
        for who in ("clock", "policy"):
            if who == "policy" and policy is None:
                continue
            if vocab_name == "calm":
                v, pick = calm, np.arange(len(calm))
            else:
                v, _ = energy_vocabulary(bold, "bold", clock=who == "clock")
                pick = np.array([i for i, t in enumerate(v.tiers) if t != "calm"], dtype=int)
            moving = np.any([active_dofs(m) for m in v.moves], axis=0)
            rng = np.random.default_rng(EPISODE_SEED)
            res = []
            if len(pick):
                for _ in range(episodes):
                    score = episode(rng, v.moves[pick], v.move_leads[pick])
                    danced = score.beats[score.count_beats[0, 0]:score.count_beats[-1, 1] + 1]
                    res.append(("episode", measure(ch, score, policy if who == "policy" else None, v.lag, danced,
                                                   moving)))
            energy_v = v
            for m in music:
                chor = choreograph_song(m, energy_v.features, energy_v.graph, seed=0)
                score = energy_v.score(m.beats, m.count_beats, chor.moves, m.duration)
                danced = m.beats[(m.beats >= m.eight_counts[0, 0]) & (m.beats <= m.eight_counts[-1, 1])]
                res.append(("song", measure(ch, score, policy if who == "policy" else None, v.lag, danced, moving)))
            rows[(vocab_name, who)] = res
    stats["rows"] = rows
    stats["seconds"] = time.perf_counter() - t0
    return stats


def cell(res: list, kind: str, key: str) -> str:
    xs = [r[key] for k, r in res if k == kind]
    if not xs:
        return "-"
    if key == "survived":
        return f"{100 * np.mean(xs):.0f}% ({len(xs)})"
    return f"{np.median(xs):.3f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("characters", nargs="*", default=list(CHARACTERS))
    ap.add_argument("--bold", type=int, default=8, help="bold-space moves to find per character (default: 8)")
    ap.add_argument("--episodes", type=int, default=6, help="practice episodes per vocabulary and controller")
    ap.add_argument("--songs", type=int, default=len(SONGS), help=f"whole songs (default: {len(SONGS)})")
    ap.add_argument("--print-only", action="store_true", help="print the section instead of writing BENCHMARKS.md")
    ap.add_argument("--coordinated", type=float, metavar="SHARE",
                    help="draw this share of the fresh bold moves along the babble's coordinations (an experiment: "
                         "implies --print-only)")
    args = ap.parse_args()
    try_coordinated(args.coordinated)
    with tempfile.TemporaryDirectory() as tmp:
        music = songs(args.songs, Path(tmp))
        judged = []
        for name in args.characters:
            judged.append(judge_character(name, args.bold, args.episodes, music))
            print(name, f"{judged[-1]['seconds']:.0f} s", flush=True)
    table = ["| character | vocabulary | controller | on | survival (n) | BAS | excursion median (body lengths) | "
             "excursion p90 | share of range used |", "|---|---|---|---|---|---|---|---|---|"]
    found = ["| character | calm moves | calm moves no controller held | bold-space moves found: calm by motion / "
             "lively / bold (half time) | judged | the clock dropped (fell or off the beat) | of those, policy held | "
             "build (s) |",
             "|---|---|---|---|---|---|---|---|"]
    for s in judged:
        for (vocab_name, who), res in s["rows"].items():
            for kind, label in (("episode", "practice episodes"), ("song", "whole songs")):
                if any(k == kind for k, _ in res):
                    table.append(f"| {s['name']} | {vocab_name} | {who} | {label} | {cell(res, kind, 'survived')} | "
                                 f"{cell(res, kind, 'bas')} | {cell(res, kind, 'p50')} | {cell(res, kind, 'p90')} | "
                                 f"{cell(res, kind, 'range')} |")
        dropped = s["clock_dropped"]
        share = f"{s['policy_held']} ({100 * s['policy_held'] / dropped:.0f}%)" if dropped else "0"
        found.append(f"| {s['name']} | {s['calm']} | {s['calm_dropped']} | {s['calmtier']} / {s['lively']} / "
                     f"{s['boldtier']} ({s['half']}) | {s['attempts']} | {dropped} | {share} | "
                     + ("not recorded" if np.isnan(s["build"]) else f"{s['build']:.0f}")
                     + (" (cached)" if s["cached"] else "") + " |")
    body = (
        f"Sizes: {args.bold} bold-space moves per character beside its 24 calm ones (Algorithm 1 in the bold "
        f"space, seed 1; each move judged at 120, 80 and 160 BPM for a lead-in and a whole count), {args.episodes} "
        f"practice episodes (4 counts, 80-160 BPM, seeds from {EPISODE_SEED}: never seen by training or "
        f"exploration) and {args.songs} generated songs of 30 s ({', '.join(f'{b:g} BPM' for b, _, _ in SONGS[:args.songs])}) "
        "per vocabulary and controller; one process at nice 10 on the shared cores. 'bold' practice episodes dance "
        "only the lively and bold tiers; its songs are choreographed from the whole energy-bold vocabulary. The "
        "clock dances only the moves it holds; the policy is the committed one (trained on the calm vocabulary), "
        "dancing every held move. BAS: sigma 50 ms against the beats the counts cover, a fall scoring 0. "
        "Excursion: each body's RMS distance from its mean position over the performance, in body lengths; "
        "the median and 90th percentile over the bodies, each the median over the performances. Range used: "
        "(max - min) of each DOF the vocabulary moves over its joint range, the median over those DOFs.\n\n"
        + "\n".join(found) + "\n\n" + "\n".join(table)
    )
    if not args.print_only and args.coordinated is None:
        write_section("bold", "Bold dances: calm against bold vocabulary, clock against policy", body)
    print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
