"""Coactivation selection for a gait: top k, a seeded random k, and the automatic selection learned in training
(issue 29, seed §3.2).

For one gait (default: the snake at 1 m/s, `coactive walk`'s settings for it), PPO trains one policy per
seed and selection with the same budget and settings as `bench_gait`: the top 4 by singular value, 4 drawn
at random, and the automatic selection from a pool of the top 8 (`--auto 8`) at each sparsity cost asked
for, its gates learned beside the policy and the coactivations under the open threshold dropped before the
policy is judged. Each best-judged policy is played from rest for 20 s: mean speed, mean absolute speed
error, survival, and the coactivations it acted through (for the automatic selection, those it kept, and
its final gates). Figures are medians over the seeds.

`python -m bench.bench_gait_select [--gait snake] [--steps N] [--seeds N] [--sparsity L ...]`
"""

from __future__ import annotations

import argparse
import os

from bench.bench_gait import GAITS, train_and_play
from bench.report import median, write_section
from service.learning.gait_gates import GATE_OPEN
from service.motion.gait import Selection


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--gait", choices=list(GAITS), default="snake")
    p.add_argument("--steps", type=int, default=30_000)
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--pool", type=int, default=8)
    p.add_argument("--sparsity", type=float, nargs="+", default=[0.05, 0.02, 0.005, 0.002])
    args = p.parse_args()
    name, speed, top = GAITS[args.gait]
    selections = [top, Selection("random", k=top.k, seed=0)]
    selections += [Selection("auto", k=args.pool, sparsity=s) for s in args.sparsity]
    rows, raw = [], []
    for sel in selections:
        rs = [train_and_play(name, speed, sel, args.steps, seed, args.seconds) for seed in range(args.seeds)]
        for seed, r in enumerate(rs):
            gates = " ".join(f"{g:.2f}" for g in r["gates"]) if r["gates"] else "-"
            raw.append(f"| {sel.label()} | {seed} | {','.join(map(str, r['coactivations']))} | {gates} | "
                       f"{r['mean_speed']:.3f} | {r['mean_abs_speed_error']:.3f} | {r['seconds']:.1f}"
                       f"{'' if r['survived'] else ' (' + r['fall_reason'] + ')'} | {r['wall']:.0f} |")
        rows.append(f"| {sel.label()} | {median([len(r['coactivations']) for r in rs]):g} | "
                    f"{median([r['mean_speed'] for r in rs]):.3f} | {median([r['mean_abs_speed_error'] for r in rs]):.3f} | "
                    f"{sum(r['survived'] for r in rs)}/{len(rs)} | {median([r['wall'] for r in rs]):.0f} |")
    body = f"""
The {name} at {speed:g} m/s: PPO, {args.steps} environment steps per run, {args.seeds} seeds, `bench_gait`'s settings.
Selections: the top {top.k}, {top.k} at random (selection seed 0), and the automatic selection from the top
{args.pool} (`coactive walk --auto {args.pool} --sparsity L`: a gate per coactivation on the policy's mean, each open
gate costing L per optimiser step; those under {GATE_OPEN} after training dropped before judging). Medians over the
seeds; each policy played from rest for {args.seconds:g} s.

| selection | coactivations used | mean speed m/s | mean abs speed error m/s | survived {args.seconds:g} s | training wall s |
|---|---|---|---|---|---|
{chr(10).join(rows)}

Per seed (coactivations 1-based, as the gallery numbers them; gates as training left them, pool order):

| selection | seed | coactivations | gates | mean speed m/s | mean abs speed error m/s | survived s | wall s |
|---|---|---|---|---|---|---|---|
{chr(10).join(raw)}
"""
    write_section("gait_select", "Gaits: choosing the coactivations (top k, random, learned)", body)
    print(body)
    return 0


if __name__ == "__main__":
    os.nice(0)
    raise SystemExit(main())
