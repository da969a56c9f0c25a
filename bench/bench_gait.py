"""Gaits: PPO in the coactivation space against the same PPO in the full joint space (issue 29, seed §3.2).

For each gait (character, target speed, coactivation selection), PPO trains one policy
per seed in the coactivation space and one in the full joint space (the same
environment with C = identity), with the same budget of environment steps and the same
PPO settings. Each trained (best-judged) policy is then played deterministically from
rest for 20 s, longer than any training episode (5 s, the kangaroo's 10 s): the mean absolute
error of the forward speed to the target (1 s windows, once the initial acceleration's
ramp is over), the energy per metre (the joints' work over the forward distance), the
mean squared joint jerk, the seconds survived (a termination rule ends the run), and
the footfall pattern (each foot's duty factor, for a chain body the share of its links
on the ground). Training wall time and environment steps per second come from the
training runs. Figures are medians over the seeds, ratios coactivation / joint space.

The physics rate: environment steps per second, the share of random-action episodes
that blow up, and whether the body holds itself up at rest for 2 s, at 240 Hz with 20
solver iterations (the dance's world), 120 Hz with 10 (the gait default), 120 Hz with 20
and 60 Hz with 10.

`python -m bench.bench_gait [--steps N] [--seeds N] [--seconds T] [GAIT ...]`, GAIT one of `GAITS`.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.report import median, write_section
from service.body.character import load
from service.dance.coactivation_cache import prepared_coactivations
from service.learning.gait_training import GaitTrainConfig, policy_from_model, train_gait
from service.learning.walking import CHARACTER_GAITS, CHARACTER_TRAINING, character_training, gait_settings
from service.motion.gait import MAX_JOINT_VELOCITY, GaitBody, Selection, control_space, feet, gait_measures, play_gait, select_rows

GAITS = {
    "snake": ("snake", 1.0, Selection("top", k=4)),
    "salamander": ("salamander", 2.0, Selection("top", k=6)),
    "caterpillar": ("caterpillar", 0.15, Selection("top", k=8)),
    # the committed hop's in-phase hind-limb coactivations (policies/README.md)
    "kangaroo": ("kangaroo", 0.5, Selection("manual", indices=[1, 10, 11, 13, 15])),
    # the committed 1 m/s shuffle's control space (policies/README.md)
    "cheetah": ("cheetah", 1.0, Selection("top", k=8)),
}
RATES = [(240.0, 20), (120.0, 10), (120.0, 20), (60.0, 10)]


def train_and_play(name: str, speed: float, selection: Selection, steps: int, seed: int, seconds: float) -> dict:
    ch = load(name)
    gait = gait_settings(ch, speed)
    coacts = None if selection.kind == "joints" else prepared_coactivations(ch)[0]
    basis, gains = control_space(ch, coacts, selection)
    config = character_training(ch, GaitTrainConfig(steps=steps, seed=seed,
                                                    checkpoint_every=max(GaitTrainConfig().n_steps, steps // 4)))
    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        state = train_gait(ch, basis, gains, Path(tmp) / "run", gait, config,
                           gate_sparsity=selection.sparsity if selection.kind == "auto" else None)
        wall = time.perf_counter() - started
    policy = policy_from_model(state["best_model"], state["best_normalizer"], basis, gains,
                               {"config": gait.__dict__, "source_hash": ch.source_hash})
    m = gait_measures(play_gait(ch, policy, seconds, gait), gait, feet(ch))
    rows = select_rows(selection, coacts, ch.dof_count)
    used = rows[policy.meta["gate_kept"]] if "gate_kept" in policy.meta else rows
    return {**m, "wall": wall, "steps_per_second": state["steps"] / wall,
            "coactivations": [int(r) + 1 for r in used], "gates": policy.meta.get("gates")}


def physics_rates(name: str, episodes: int = 20) -> list[dict]:
    ch = load(name)
    basis, gains = control_space(ch, None, Selection("joints"))
    out = []
    for hz, iterations in RATES:
        body = GaitBody(ch, basis, gains, gait_settings(ch, 1.0, physics_hz=hz, solver_iterations=iterations))
        rng = np.random.default_rng(0)
        steps, blew, started = 0, 0, time.perf_counter()
        for _ in range(episodes):
            body.reset(rng)
            for _ in range(int(body.config.episode_seconds / body.dt)):
                body.advance(rng.uniform(-1, 1, body.k))
                body.observation()
                steps += 1
                if body.failure() == "the simulation blew up":
                    blew += 1
                    break
        rate = steps / (time.perf_counter() - started)
        body.reset()
        rest = ""  # does the body hold itself up at rest (zero action) for 2 s?
        for _ in range(int(2.0 / body.dt)):
            body.advance(np.zeros(body.k))
            rest = body.failure()
            if rest and "rho" not in rest:  # the reward rule needs the env's running sum; not a fall
                break
            rest = ""
        out.append({"hz": hz, "iterations": iterations, "steps_per_second": rate, "blew_up": blew / episodes,
                    "rest": rest or "stands"})
        body.close()
    return out


def _footfalls(m: dict) -> str:
    duty = m["duty_factor"]
    if len(duty) > 6:  # a chain: the share of links on the ground
        return f"{np.mean(list(duty.values())):.2f} of links down"
    return ", ".join(f"{k.split('_')[0]} {v:.2f}" for k, v in duty.items())


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("gaits", nargs="*", default=list(GAITS))
    p.add_argument("--steps", type=int, default=30_000)
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--seconds", type=float, default=20.0)
    args = p.parse_args()
    rows, rate_rows, raw = [], [], []
    for gait in args.gaits:
        name, speed, selection = GAITS[gait]
        results = {}
        for space, sel in (("coactivations", selection), ("joints", Selection("joints"))):
            results[space] = [train_and_play(name, speed, sel, args.steps, s, args.seconds) for s in range(args.seeds)]
            for s, r in enumerate(results[space]):
                raw.append(f"| {name} | {space} | {s} | {r['mean_speed']:.3f} | {r['mean_abs_speed_error']:.3f} | "
                           f"{r['seconds']:.1f}{'' if r['survived'] else ' (' + r['fall_reason'] + ')'} | "
                           f"{_footfalls(r)} | {' '.join(r['touchdown_order'][-4:]) or '-'} |")
        for space, rs in results.items():
            epm = [r["energy_per_metre"] for r in rs if r["energy_per_metre"] is not None]
            rows.append((name, speed, selection.label() if space == "coactivations" else "joints", rs, epm))
        rate_rows += [(name, r) for r in physics_rates(name)]

    def med(rs, key):
        return median([r[key] for r in rs])

    lines = ["| gait | target m/s | space | mean speed m/s | mean abs speed error m/s | energy per metre J/m | "
             "mean squared jerk rad²/s⁶ | survived of 20 s | env steps/s | training wall s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, speed, label, rs, epm in rows:
        lines.append(f"| {name} | {speed:g} | {label} | {med(rs, 'mean_speed'):.3f} | {med(rs, 'mean_abs_speed_error'):.3f} | "
                     f"{median(epm) if epm else float('nan'):.3g}{'' if len(epm) == len(rs) else ' (' + str(len(rs) - len(epm)) + ' went nowhere)'} | "
                     f"{med(rs, 'mean_squared_jerk'):.3g} | {med(rs, 'seconds'):.1f} s ({sum(r['survived'] for r in rs)}/{len(rs)}) | "
                     f"{med(rs, 'steps_per_second'):.0f} | {med(rs, 'wall'):.0f} |")
    ratio = ["| gait | speed error | energy per metre | jerk | env steps/s |", "|---|---|---|---|---|"]
    for (name, _, _, co, co_e), (_, _, _, jo, jo_e) in zip(rows[::2], rows[1::2]):
        e = f"{median(co_e) / median(jo_e):.2f}" if co_e and jo_e else "n/a"
        speed = f"{med(co, 'mean_abs_speed_error') / med(jo, 'mean_abs_speed_error'):.2f}"
        if not any(r["survived"] for r in co + jo):  # seconds of lurching before a fall: no gait to compare
            last = max(r["seconds"] for r in co + jo)
            speed, e = f"n/a: every run fell within {last:.1f} s", "n/a"
        ratio.append(f"| {name} | {speed} | {e} | "
                     f"{med(co, 'mean_squared_jerk') / med(jo, 'mean_squared_jerk'):.2f} | "
                     f"{med(co, 'steps_per_second') / med(jo, 'steps_per_second'):.2f} |")
    rates = ["| character | physics Hz | solver iterations | env steps/s (30 Hz control, random actions) | "
             "random episodes that blew up | at rest for 2 s |", "|---|---|---|---|---|---|"]
    rates += [f"| {n} | {r['hz']:.0f} | {r['iterations']} | {r['steps_per_second']:.0f} | {r['blew_up']:.0%} | "
              f"{r['rest']} |" for n, r in rate_rows]
    names = sorted({GAITS[g][0] for g in args.gaits})
    settings = "; ".join(f"the {name}: " + ", ".join(f"{k} {v:g}" if not isinstance(v, bool) else f"{k} {v}"
                                                     for k, v in CHARACTER_GAITS[name].items())
                         for name in names if name in CHARACTER_GAITS)
    training = "; ".join(f"the {name}: " + ", ".join(f"{k} {v:g}" for k, v in CHARACTER_TRAINING[name].items()
                                                     if k != "checkpoint_every")
                         for name in names if name in CHARACTER_TRAINING)
    body = f"""
PPO ({args.steps} environment steps per run, {args.seeds} seeds, one process; `GaitTrainConfig` defaults otherwise:
fixed log σ {GaitTrainConfig().log_std}, 2 x 64 tanh, rollouts of {GaitTrainConfig().n_steps}, except a character's
own PPO settings (`CHARACTER_TRAINING`: {training or "none"})) in the coactivation space against the full joint
space. Each policy is the best-judged checkpoint (a deterministic play of `judge_seconds`, 10 s unless the
character's settings say otherwise, at each quarter of the budget), then played from rest for {args.seconds:g} s
(training episodes last `episode_seconds`, 5 s unless the character's gait settings say otherwise). Medians over
the seeds; the gait settings are `coactive walk`'s for the character (`CHARACTER_GAITS`: {settings}).

{chr(10).join(lines)}

Ratios, coactivation space / joint space (below 1: the coactivation space is lower):

{chr(10).join(ratio)}

Reading these: a policy that hardly moves has little jerk, so the jerk ratio says little where the joint-space
policies stood still. "Blew up" is the termination rule (a joint past {MAX_JOINT_VELOCITY:g} rad/s, or the character's own
`max_joint_velocity` in `CHARACTER_GAITS`), which counts a stiff PD's fast swing
as well as an explosion: under random full-range targets it ends most 240 Hz episodes, few at 120 Hz.

Per seed (footfalls: each foot's duty factor, or for the snake the share of its links on the ground; the last four
touchdowns in order):

| character | space | seed | mean speed m/s | mean abs speed error m/s | survived s | footfalls | last touchdowns |
|---|---|---|---|---|---|---|---|
{chr(10).join(raw)}

Physics rate of the gait world (the reason for the gait default of 120 Hz, 10 iterations, and for the salamander's
240 Hz, 20 iterations):

{chr(10).join(rates)}
"""
    write_section("gait", "Gaits: coactivation space against the full joint space", body)
    print(body)
    return 0


if __name__ == "__main__":
    os.nice(0)
    raise SystemExit(main())
