"""Move discovery: the GAN (seed Algorithm 2) against random exploration, same character, same budget.

Per character and method, the valid unique moves found per 1000 physics validations and
per CPU-minute, medians over seeds, every method given the same validation budget. Each
run is one job in its own worker process with one torch thread, so its CPU time is its
own and `--jobs` changes no figure but the wall time. Two baselines: (a) the tuned
random exploration as the project uses it (Algorithm 1's proposals: a few DOFs active,
variants of found moves), and (b) uniform random moves over the space the generator
covers (each DOF muted with even odds, amplitude uniform within the limits). Also the
GAN discriminator's agreement with the physics oracle after discovery: on held-out uniform
moves (the whole space) and on the trained generator's own unscreened draws that are new
to V+ (the candidates its screening ranks; some may repeat moves of V-).

    python -m bench.bench_discovery [CHARACTER ...] [--budget N] [--seeds K] [--jobs J]
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.report import median, write_section  # noqa: E402

CHARACTERS = ("salamander", "snake", "caterpillar", "cheetah", "kangaroo")
METHODS = ("gan", "random", "exploration", "uniform")
HELD_OUT = 48  # uniform moves the oracle labels after discovery
DRAWN = 24  # the trained generator's unscreened draws the oracle labels after discovery


def generator_draws(state, character, n: int, seed: int):
    """`n` moves the trained generator draws without screening, unique against V+ and each other."""
    import torch

    from service.learning.search import unique_batch
    from service.learning.gan import to_moves

    noise = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        out = state.generator(torch.randn(4 * n, state.config.noise, generator=noise))
    return unique_batch(to_moves(out, state.config.frequency), state.corpora.valid, n)


def run(job: tuple[str, str, int, int]) -> dict:
    """One (character, method, budget, seed) run: moves found, validations, CPU seconds and, for the GAN,
    the discriminator's agreement with the oracle on held-out uniform moves and on the generator's draws."""
    import torch

    from service.body.character import load
    from service.learning.search import InProcess, search, validate
    from service.learning.gan import GanConfig, agreement, gan_discovery
    from service.motion.moves import ExplorationConfig, ValidityConfig, random_exploration

    torch.set_num_threads(1)
    name, method, budget, seed = job
    character, ex = load(name), InProcess()
    t = time.process_time()
    if method == "exploration":
        found = random_exploration(character, ExplorationConfig(count=round(0.7 * budget), seed=seed))
        return {"found": len(found.moves), "validations": found.attempts, "cpu": time.process_time() - t}
    if method == "gan":
        state = gan_discovery(character, 10 ** 6, budget, ex, GanConfig(seed=seed))
        corpora = state.corpora
    else:
        corpora = search(character, method, 10 ** 6, budget, seed, ex)
    result = {"found": len(corpora.valid), "validations": corpora.validations, "cpu": time.process_time() - t}
    if method == "gan":
        held = search(character, "uniform", 10 ** 6, HELD_OUT, 1000 + seed, ex)
        result["uniform"] = agreement(state.discriminator, character, held.valid + held.invalid,
                                      [True] * len(held.valid) + [False] * len(held.invalid))
        drawn = generator_draws(state, character, DRAWN, 2000 + seed)
        labels = [validate((character, m, ValidityConfig())).valid for m in drawn]
        result["drawn"] = agreement(state.discriminator, character, drawn, labels)
    return result


def agreement_text(scores: list[dict], what: str) -> str:
    """Medians over seeds; the AUC over the seeds whose moves were not all of one label."""
    ranked = [a["auc"] for a in scores if not math.isnan(a["auc"])]
    if not ranked:
        auc = "AUC undefined (every seed's moves of one label)"
    else:
        some = f" (the {len(ranked)} seeds with both labels)" if len(ranked) < len(scores) else ""
        auc = f"AUC {median(ranked):.2f}{some}"
    return (f"on {what}: agreement {median(a['agreement'] for a in scores):.2f}, balanced accuracy "
            f"{median(a['balanced'] for a in scores):.2f}, {auc}, valid share {median(a['valid_share'] for a in scores):.2f}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("characters", nargs="*", help=f"built-in characters (default: {', '.join(CHARACTERS)})")
    parser.add_argument("--budget", type=int, default=64)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                        help="worker processes, one run each at a time (default: the CPU count)")
    args = parser.parse_args()
    names = args.characters or list(CHARACTERS)
    jobs = [(name, method, args.budget, s) for name in names for method in METHODS for s in range(args.seeds)]
    results = {}
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        for job, r in zip(jobs, pool.imap(run, jobs)):
            print(*job, r, flush=True)
            results[job] = r
    rows, notes = [], []
    for name in names:
        per = {m: [results[(name, m, args.budget, s)] for s in range(args.seeds)] for m in METHODS}
        y = {m: median(1000 * r["found"] / r["validations"] for r in runs) for m, runs in per.items()}
        c = {m: median(60 * r["found"] / r["cpu"] for r in runs) for m, runs in per.items()}
        for m in METHODS:
            rows.append(f"| {name} | {m} | {args.seeds} | {args.budget} | "
                        f"{', '.join(str(r['found']) for r in per[m])} | {y[m]:.0f} | {c[m]:.1f} |")
        notes.append(
            f"- {name}: GAN / tuned random exploration (a) = {y['gan'] / y['random']:.2f}x per validation, "
            f"{c['gan'] / c['random']:.2f}x per CPU-minute (against `random_exploration` unchanged: "
            f"{y['gan'] / y['exploration']:.2f}x, {c['gan'] / c['exploration']:.2f}x); GAN / uniform random moves (b) = "
            f"{y['gan'] / y['uniform']:.2f}x per validation, {c['gan'] / c['uniform']:.2f}x per CPU-minute. "
            f"Discriminator vs oracle {agreement_text([r['uniform'] for r in per['gan']], f'{HELD_OUT} held-out uniform moves')}; "
            f"{agreement_text([r['drawn'] for r in per['gan']], f'{DRAWN} unscreened draws of the trained generator')}. "
            f"Ceiling (every validation a new valid move): {1000 / y['uniform']:.2f}x uniform's yield. The 3x goal is "
            f"{'met' if y['gan'] >= 3 * y['uniform'] else 'NOT met'} against (b) and "
            f"{'met' if y['gan'] >= 3 * y['random'] else 'NOT met'} against (a)."
        )
    from service.learning.gan import GanConfig

    g = GanConfig()
    body = (
        "Valid unique moves per 1000 physics validations and per CPU-minute (the CPU time of the run's own "
        "worker process, one torch thread: validation, proposals and, for the GAN, training), medians over "
        "seeds; every run has the same validation budget and the GAN's budget includes the validations of its "
        "seeded initial corpora. `random` is Algorithm 1's proposals in the same seeded batches of 8 the GAN "
        "uses (variants only of moves found before the batch); `exploration` is "
        "`service.motion.moves.random_exploration` unchanged, asked for 0.7 x budget moves (it stops at that count, "
        "so its validations only approximate the budget). Baselines: (a) random exploration as the project "
        "tunes it (`random` and `exploration` below), (b) uniform random moves over the generator's space "
        "(every DOF muted with probability 0.5, amplitude uniform within the limits). GanConfig defaults: "
        f"batch {g.batch}, {g.seed_validations} seed validations, c {g.c}, refresh {g.refresh}, {g.updates} "
        "gradient steps per update, "
        + (f"screening (the discriminator's likeliest-valid {g.batch} of {g.batch * g.screen} candidates go to "
           "the oracle)" if g.screen > 1 else "no screening") + ". The discriminator's agreement with the "
        "oracle is measured after discovery, on held-out uniform moves and on the trained generator's "
        "unscreened draws that are new to V+ (some may repeat moves of V-, which it trained on as invalid), at "
        "logit 0 (plain and balanced accuracy) and as a ranking (AUC); chance is 0.50 for balanced accuracy "
        "and AUC.\n\n"
        "| character | method | seeds | budget | found per seed | per 1000 validations | per CPU-minute |\n"
        "|---|---|---|---|---|---|---|\n" + "\n".join(rows) + "\n\n" + "\n".join(notes) + "\n\n"
        "Goal (issue 5): at least 3x the yield of random exploration. Against the tuned exploration (a) it is "
        "not met, and cannot be: that baseline already keeps most of what it validates. The ratio against "
        "uniform moves (b) is the one the seed's claim is about (the same space the generator covers); where "
        "uniform moves already pass the oracle more than a third of the time, the ceiling is under 3x."
    )
    write_section("discovery", "Move discovery: GAN against random exploration", body)


if __name__ == "__main__":
    main()
