"""Can a policy with residual PD targets hold bold moves the open-loop clock lets fall? (issue 28)

For one character: `--candidates` random moves of the bold move space (seed 2024), each judged
by the open-loop clock as the bold vocabulary judges it (`energy.bold_practice`, what
`train-dance --bold-practice` practises: a lead-in count and a judged count at 120, 80 and
160 BPM). PPO then trains a policy with residual targets
(`--residual` radians) on the character's calm vocabulary and the first half of the
candidates, every move from the start (or with `--curriculum`, the amplitude curriculum over
their ranks: calm, held by the clock, dropped by it); `train`'s every-fourth rule keeps some
of that half from practice too. The last checkpoint (not the validation's pick: its judge
scores nearly every episode 0 here, since most candidates fall) is then judged on:

- 20 calm practice episodes (one calm move, 8 beats; seeds 0-19): how many it survives,
- every candidate of each half the clock let fall: how many the policy holds, as
  `judge_move` would let it into a bold vocabulary.

One run, deterministic for the seeds (`--seed`):

    nice -n 5 python -m bench.bench_residual [CHARACTER] [--steps N] [--residual R] [--log-std S] [--gamma G]
"""

from __future__ import annotations

import argparse
import collections
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

from bench.report import write_section
from service.body.character import load
from service.dance.controller import ControlConfig
from service.dance.energy import bold_practice, judge_move
from service.dance.preparation import DanceOptions, prepare
from service.learning.dance_env import DanceEnv
from service.learning.dance_policy import TRAINED_BEAT_FEEDBACK, TrainConfig, policy_from_model, train

CANDIDATE_SEED = 2024
# the committed policies' own settings (policies/README.md), the residual added
CONTROLS = {"kangaroo": {"beat_weight": 1.5, "balance_reflex": 0.5},
            "cheetah": {"beat_weight": 1.5, "balance_guard": 0.95}}


def calm_survival(ch, vocab, control: ControlConfig, policy, episodes: int = 20) -> dict:
    env = DanceEnv(ch, vocab.moves, lead=vocab.lag, level=0, config=control, seed=1, move_leads=vocab.move_leads)
    why = collections.Counter()
    try:
        for ep in range(episodes):
            obs, _ = env.reset(seed=ep)
            while True:
                obs, _, term, trunc, info = env.step(policy.act(obs))
                if term or trunc:
                    why[info["failure"] or "survived"] += 1
                    break
    finally:
        env.close()
    return dict(why)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("character", nargs="?", default="kangaroo")
    ap.add_argument("--candidates", type=int, default=40)
    ap.add_argument("--steps", type=int, default=50_000)
    ap.add_argument("--residual", type=float, default=0.5)
    ap.add_argument("--log-std", type=float, default=-2.0, help="gSDE's initial log std (train-dance's: -3)")
    ap.add_argument("--gamma", type=float, default=TrainConfig().gamma)
    ap.add_argument("--curriculum", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--print-only", action="store_true")
    args = ap.parse_args()
    ch = load(args.character)
    vocab = prepare(ch, DanceOptions()).vocabulary
    t0 = time.perf_counter()
    practice, ranks, leads = bold_practice(ch, vocab, args.candidates, seed=CANDIDATE_SEED)
    judged_s = time.perf_counter() - t0
    cands, clock_ok = list(practice[len(vocab):]), list(ranks[len(vocab):] == 1)
    half = len(cands) // 2
    moves, ranks, leads = practice[:len(vocab) + half], ranks[:len(vocab) + half], leads[:len(vocab) + half]
    control = ControlConfig(beat_feedback=TRAINED_BEAT_FEEDBACK, residual=args.residual,
                            **CONTROLS.get(ch.name, {}))
    config = TrainConfig(steps=args.steps, workers=1, seed=args.seed, checkpoint_every=args.steps,
                         learning_rate=1e-4, n_steps=512, validation_episodes=4, control=control,
                         log_std_init=args.log_std, gamma=args.gamma)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        state = train(ch, moves, vocab.lag, Path(tmp) / "run", config, move_leads=leads,
                      move_tiers=ranks if args.curriculum else None)
        wall = time.perf_counter() - t0
        policy = policy_from_model(state["model"], state["normalizer"], {"control": asdict(control)})
    practised = set(state["train_moves"].tolist())
    survival = calm_survival(ch, vocab, control, policy)
    rows = []
    for label, idx in (("first half (PPO's)", range(half)), ("second half (never seen)", range(half, len(cands)))):
        dropped = [i for i in idx if not clock_ok[i]]
        held = [i for i in dropped if judge_move(ch, cands[i], policy, vocab.lag).valid]
        seen = sum(len(vocab) + i in practised for i in dropped)
        rows.append(f"| {label} | {len(idx)} | {len(dropped)} ({seen} practised) | {len(held)} |")
        print(label, "dropped", len(dropped), "held", held, flush=True)
    body = (
        f"Character {ch.name}; {len(cands)} random bold-space moves (seed {CANDIDATE_SEED}), the clock holding "
        f"{sum(clock_ok)} of them (judged in {judged_s:.0f} s); PPO with residual targets of {args.residual:g} rad, "
        f"{state['steps']} steps on one worker ({wall:.0f} s), gSDE log std {args.log_std:g}, gamma {args.gamma:g}, "
        + (f"the amplitude curriculum (level reached: {state['level']}), " if args.curriculum
           else "every move from the start, ")
        + f"the committed policy's other settings ({control.beat_feedback:g} beat feedback"
        + "".join(f", {k.replace('_', ' ')} {v:g}" for k, v in CONTROLS.get(ch.name, {}).items())
        + f"). The last checkpoint survives {survival.get('survived', 0)} of 20 calm practice episodes"
        + ("" if len(survival) == 1 else f" ({', '.join(f'{k}: {v}' for k, v in survival.items() if k != 'survived')})")
        + ". Goal (issue 28): the policy holds at least a third of the moves the clock lets fall.\n\n"
        "| candidates | moves | the clock let fall | the policy held |\n|---|---|---|---|\n" + "\n".join(rows)
    )
    if not args.print_only:
        write_section("residual", "Holding bold moves with residual targets", body)
    print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
