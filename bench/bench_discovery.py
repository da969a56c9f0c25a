"""Move discovery: the GAN (seed Algorithm 2) against random exploration, same character, same budget.

Per character and method, the valid unique moves found per 1000 physics validations and
per CPU-minute, medians over seeds, every method given the same validation budget and
run in this one process (so CPU time is this process's). Two baselines: (a) the tuned
random exploration as the project uses it (Algorithm 1's proposals: a few DOFs active,
variants of found moves), and (b) uniform random moves over the space the generator
covers (each DOF muted with even odds, amplitude uniform within the limits). Also the
GAN discriminator's agreement with the physics oracle on held-out uniform moves.

    python -m bench.bench_discovery [--others] [--budget N] [--seeds K]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.report import median, write_section  # noqa: E402
from service.character import load  # noqa: E402
from service.discovery import InProcess, search  # noqa: E402
from service.gan import GanConfig, agreement, gan_discovery  # noqa: E402
from service.moves import ExplorationConfig, random_exploration  # noqa: E402

METHODS = ("gan", "random", "exploration", "uniform")
HELD_OUT = 24


def run(character, method: str, budget: int, seed: int):
    """(valid unique moves, validations, CPU seconds, discriminator agreement or None) of one run."""
    ex = InProcess()
    t = time.process_time()
    score = None
    if method == "gan":
        state = gan_discovery(character, 10 ** 6, budget, ex, GanConfig(seed=seed))
        corpora = state.corpora
    elif method == "exploration":
        found = random_exploration(character, ExplorationConfig(count=round(0.7 * budget), seed=seed))
        return len(found.moves), found.attempts, time.process_time() - t, None
    else:
        corpora = search(character, method, 10 ** 6, budget, seed, ex)
    cpu = time.process_time() - t
    if method == "gan":
        held = search(character, "uniform", 10 ** 6, HELD_OUT, 1000 + seed, ex)
        labels = [True] * len(held.valid) + [False] * len(held.invalid)
        score = agreement(state.discriminator, character, held.valid + held.invalid, labels)
    return len(corpora.valid), corpora.validations, cpu, score


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--others", action="store_true",
                        help="the other built-in characters, one seed each, in a section of their own")
    parser.add_argument("--budget", type=int, default=64)
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()
    names = ["snake", "caterpillar", "cheetah", "kangaroo"] if args.others else ["salamander"]
    rows, notes = [], []
    for name in names:
        ch = load(name)
        seeds = range(1 if args.others else args.seeds)
        per = {}
        for method in METHODS:
            runs = [run(ch, method, args.budget, s) for s in seeds]
            for s, r in zip(seeds, runs):
                print(name, method, s, r, flush=True)
            per[method] = runs
        y = {m: median(1000 * r[0] / r[1] for r in runs) for m, runs in per.items()}
        c = {m: median(60 * r[0] / r[2] for r in runs) for m, runs in per.items()}
        agree = [r[3] for r in per["gan"]]
        for m in METHODS:
            rows.append(f"| {name} | {m} | {len(seeds)} | {args.budget} | "
                        f"{', '.join(str(r[0]) for r in per[m])} | {y[m]:.0f} | {c[m]:.1f} |")
        notes.append(
            f"- {name}: GAN / tuned random exploration (a) = {y['gan'] / y['random']:.2f}x per validation, "
            f"{c['gan'] / c['random']:.2f}x per CPU-minute (against `random_exploration` unchanged: "
            f"{y['gan'] / y['exploration']:.2f}x, {c['gan'] / c['exploration']:.2f}x); GAN / uniform random moves (b) = "
            f"{y['gan'] / y['uniform']:.2f}x per validation, {c['gan'] / c['uniform']:.2f}x per CPU-minute. "
            f"Discriminator vs oracle on {HELD_OUT} held-out uniform moves: agreement "
            f"{median(a['agreement'] for a in agree):.2f}, balanced accuracy {median(a['balanced'] for a in agree):.2f}, "
            f"AUC {median(a['auc'] for a in agree):.2f} (chance 0.50 for both; valid share {median(a['valid_share'] for a in agree):.2f}). "
            f"Ceiling (every validation a new valid move): {1000 / y['uniform']:.2f}x uniform's yield. The 3x goal is "
            f"{'met' if y['gan'] >= 3 * y['uniform'] else 'NOT met'} against (b) and "
            f"{'met' if y['gan'] >= 3 * y['random'] else 'NOT met'} against (a)."
        )
    g = GanConfig()
    body = (
        "Valid unique moves per 1000 physics validations and per CPU-minute (this process's CPU time: "
        "validation, proposals and, for the GAN, training), medians over seeds; every run has the same "
        "validation budget and the GAN's budget includes the validations of its seeded initial corpora. "
        "`random` is Algorithm 1's proposals in the same seeded batches of 8 the GAN uses (variants only of moves "
        "found before the batch); `exploration` is `service.moves.random_exploration` unchanged, asked for "
        "0.7 x budget moves (it stops at that count, so its validations only approximate the budget). "
        "Baselines: (a) random exploration as the project tunes it (`random` and `exploration` below), "
        "(b) uniform random moves over the generator's space (every DOF muted with probability 0.5, amplitude "
        f"uniform within the limits). GanConfig defaults: batch {g.batch}, {g.seed_validations} seed validations, "
        f"c {g.c}, refresh {g.refresh}, {g.updates} gradient steps per update, "
        + (f"screening (the discriminator's likeliest-valid {g.batch} of {g.batch * g.screen} candidates go to the "
           "oracle)" if g.screen > 1 else "no screening") + ".\n\n"
        "| character | method | seeds | budget | found per seed | per 1000 validations | per CPU-minute |\n"
        "|---|---|---|---|---|---|---|\n" + "\n".join(rows) + "\n\n" + "\n".join(notes) + "\n\n"
        "Goal (issue 5): at least 3x the yield of random exploration. Against the tuned exploration (a) it is "
        "not met, and cannot be: that baseline already keeps most of what it validates. The ratio against "
        "uniform moves (b) is the one the seed's claim is about (the same space the generator covers)."
    )
    if args.others:
        write_section("discovery-others", "Move discovery on the other characters (one seed each)", body)
    else:
        write_section("discovery", "Move discovery: GAN against random exploration", body)


if __name__ == "__main__":
    main()
