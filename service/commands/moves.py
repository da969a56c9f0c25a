"""`coactive moves`: build a character's move vocabulary by the GAN or by random exploration, and save it."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from tqdm import tqdm

from service.body.character import load
from service.commands import help_line
from service.dance.energy import ENERGIES
from service.executor import ExecutorError, make_executor
from service.learning.search import DiscoveryError
from service.store import write_json

ERRORS = (DiscoveryError, ExecutorError)


def default_folder(character_name: str, method: str) -> Path:
    return Path("out") / "moves" / f"{character_name}-{method}"


def register(sub) -> None:
    p = sub.add_parser(
        "moves", help=help_line("moves"),
        description="Find COUNT valid, unique dance moves for CHARACTER, validating each in physics on worker "
                    "processes (or a Ray cluster), and save the vocabulary (moves.npy, vocabulary.json) in the "
                    "output folder with discovery.json (method, seed, validations spent); the GAN also writes "
                    "gan.pt (generator and discriminator state and both corpora). Dance with it through "
                    "`coactive dance SONG --character CHARACTER --vocabulary FOLDER`.")
    p.add_argument("character", help="built-in name (see `coactive characters`) or path to a character file")
    p.add_argument("--method", choices=("gan", "random"), default="gan",
                   help="gan: seed Algorithm 2; random: Algorithm 1's random exploration (default: gan)")
    p.add_argument("--count", type=int, default=24, help="moves to find (default: %(default)s, what `dance` uses)")
    p.add_argument("--budget", type=int, default=None,
                   help="most physics validations to spend (default: 20 per move); fewer moves come back when it runs out")
    p.add_argument("--seed", type=int, default=0, help="seed of the exploration and the networks (default: 0)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="processes validating moves; the vocabulary is the same for any count (default: %(default)s)")
    p.add_argument("--ray", metavar="ADDRESS", default=None,
                   help="validate on a Ray cluster instead: HOST:PORT, ray://HOST:PORT, 'auto' for the running "
                        "cluster, or 'local' to start one on this machine")
    p.add_argument("--output-dir", "-o", type=Path, default=None, metavar="FOLDER",
                   help="folder to write, created if missing (default: out/moves/CHARACTER-METHOD)")
    p.add_argument("--energy", choices=ENERGIES, default="calm",
                   help="calm: the calm move space (today's); lively or bold: the calm moves, then --count more by "
                        "the same method in the bold move space, each validated by the controller that will dance "
                        "it and labelled calm, lively or bold (`coactive dance --vocabulary FOLDER --energy` cuts it) "
                        "(default: calm)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _bar(args, count: int):
    if args.quiet:
        return None, lambda found, spent: None

    bar = tqdm(total=count, desc="moves", unit="moves", leave=False, file=sys.stderr)

    def update(found: int, spent: int) -> None:
        bar.update(found - bar.n)
        bar.set_postfix_str(f"{spent} validations")

    return bar, update


def run(args) -> int:
    from service.learning.discovery import discover_moves  # loads torch (the GAN), wanted by this command alone

    if args.count < 1:
        raise DiscoveryError(f"--count must be at least 1, got {args.count}")
    if args.workers < 1:
        raise DiscoveryError(f"--workers must be at least 1, got {args.workers}")
    if args.budget is not None and args.budget < 1:
        raise DiscoveryError(f"--budget must be at least 1, got {args.budget}")
    ch = load(args.character)
    folder = args.output_dir or default_folder(ch.name, args.method)
    if folder.exists() and not folder.is_dir():
        raise DiscoveryError(f"output {folder} exists and is not a folder; choose another -o")
    executor = make_executor(args.workers, ray=args.ray)
    bar, progress = _bar(args, args.count)
    t = time.perf_counter()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        checkpoint = folder / "gan.pt" if args.method == "gan" else None
        vocab, validations = discover_moves(ch, args.method, args.count, args.seed, executor, progress,
                                            budget=args.budget, checkpoint=checkpoint, energy=args.energy)
    finally:
        executor.shutdown()
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - t
    vocab.save(folder)
    write_json(folder / "discovery.json", {
        "character": ch.name, "source_hash": ch.source_hash, "method": args.method, "count": args.count,
        "found": len(vocab), "validations": validations, "seed": args.seed, "seconds": round(seconds, 2),
        "energy": args.energy,
    })
    for warning in ch.warnings:
        print(f"coactive: warning: {warning}", file=sys.stderr)
    short = "" if len(vocab) == args.count else f" (of {args.count} asked; raise --budget for more)"
    if vocab.tiers is not None:
        tiers = {t: vocab.tiers.count(t) for t in ("calm", "lively", "bold")}
        short = " (" + ", ".join(f"{n} {t}" for t, n in tiers.items()) + f"; {vocab.holders.count('policy')} " \
                "held only by the policy)"
    print(f"{ch.name}: {len(vocab)} moves{short} by {args.method} in {validations} physics validations "
          f"({len(vocab) / validations:.2f} per validation, {seconds:.1f} s); wrote {folder}")
    return 0
