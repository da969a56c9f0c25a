"""`coactive train-dance`: train a character's dance controller with PPO, with checkpoints and resume."""

from __future__ import annotations

import shlex
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

from tqdm import tqdm

from service.body import character as characters
from service.commands import help_line
from service.dance.controller import POLICIES, ControlConfig, balance_problems
from service.dance.energy import ENERGIES, bold_practice, energy_practice, retier, space_of
from service.dance.preparation import DanceOptions, artifact_folder, prepare
from service.learning.dance_policy import (
    TRAINED_BEAT_FEEDBACK,
    TrainConfig,
    TrainingError,
    export_policy,
    latest_checkpoint,
    train,
)
from service.progress import progress_bar
from service.store import home

ERRORS = (TrainingError,)


def register(sub) -> None:
    d = TrainConfig()
    p = sub.add_parser(
        "train-dance", help=help_line("train-dance"),
        description="Train the dance controller of CHARACTER with PPO on its move vocabulary (the one `coactive "
                    "dance` builds and caches with the default options), checkpointing every K steps under "
                    "$COACTIVE_HOME/train-dance; --resume carries on from the last checkpoint. The policy file "
                    "(default policies/CHARACTER.pt, which `coactive dance` uses) holds the actor, the observation "
                    "normaliser and the moves it practised.")
    p.add_argument("character", help="built-in name or path to a character file")
    p.add_argument("--steps", type=int, default=d.steps, help="environment steps in all (default: %(default)s)")
    p.add_argument("--workers", type=int, default=d.workers, help="worker processes stepping environments (default: %(default)s)")
    p.add_argument("--seed", type=int, default=d.seed, help="seed of PPO and the practice episodes (default: %(default)s)")
    p.add_argument("--checkpoint-every", type=int, default=d.checkpoint_every, metavar="K",
                   help="steps between checkpoints (default: %(default)s)")
    p.add_argument("--learning-rate", type=float, default=d.learning_rate, metavar="LR",
                   help="PPO's Adam step size; a resumed run keeps its own (default: %(default)s)")
    p.add_argument("--rollout", type=int, default=d.n_steps, metavar="N",
                   help="steps each worker collects per PPO update; a resumed run keeps its own (default: %(default)s)")
    p.add_argument("--beat-weight", type=float, default=ControlConfig().beat_weight, metavar="W",
                   help="weight of the beat-timing reward term against the imitation terms' 0.85-1.05; the policy "
                        "keeps it (default: %(default)s)")
    p.add_argument("--beat-feedback", type=float, default=TRAINED_BEAT_FEEDBACK, metavar="G",
                   help="share of each danced beat's timing error that leads the move's next beat of that pose, "
                        "0 to 1; 0 leaves the actor alone on the open-loop clock; the policy keeps it "
                        "(default: %(default)s)")
    p.add_argument("--balance-guard", type=float, default=ControlConfig().balance_guard, metavar="U",
                   help="root up-axis z (0.1 to 1) under which the move shrinks toward rest while the body tips; "
                        "0 is off; the policy keeps it (default: %(default)s)")
    p.add_argument("--balance-reflex", type=float, default=ControlConfig().balance_reflex, metavar="R",
                   help="radians (0 to 2) every midline joint's roll turns per unit of the root's sideways tilt, "
                        "against a topple to the side; 0 is off; the policy keeps it (default: %(default)s)")
    p.add_argument("--residual", type=float, default=ControlConfig().residual, metavar="R",
                   help="radians (0 to 1) by which the actor may correct each DOF's PD target beside leading the "
                        "joint clocks, so that it can hold a move the clock lets fall; 0 leaves it the clocks "
                        "alone; the policy keeps it (default: %(default)s)")
    p.add_argument("--bold-practice", type=int, default=0, metavar="N",
                   help="also practise N random moves of the bold move space, those the open-loop clock lets fall "
                        "among them, so that the policy learns to hold what the clock cannot (default: 0)")
    p.add_argument("--energy", choices=ENERGIES, default="calm",
                   help="practise the moves `coactive dance --energy E` dances: calm, the calm vocabulary; lively "
                        "and bold, the character's bold vocabulary cut to those tiers (built first if missing) "
                        "(default: %(default)s)")
    p.add_argument("--amplitude-curriculum", action="store_true",
                   help="with --bold-practice, practise the calm moves first, then the bold-space moves the clock "
                        "holds, then those it drops; with --energy lively or bold, the calm moves first, then the "
                        "lively, then the bold ones; each as the curriculum's survival allows")
    p.add_argument("--validation-episodes", type=int, default=d.validation_episodes, metavar="N",
                   help="fixed practice scores each checkpoint is judged on (default: %(default)s)")
    p.add_argument("--validation-moves", type=int, default=d.validation_moves, metavar="N",
                   help="practice moves kept from PPO for the judge alone, so that it judges moves the actor never "
                        "practised; 0 judges on the practised moves (default: %(default)s)")
    p.add_argument("--resume", action="store_true", help="carry on from the last checkpoint in the checkpoint folder")
    p.add_argument("--checkpoints", type=Path, default=None, metavar="FOLDER",
                   help="checkpoint folder (default: $COACTIVE_HOME/train-dance/CHARACTER-VOCABULARY)")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="step the environments on Ray actors: a local Ray without ADDRESS, or `auto` or a cluster address")
    p.add_argument("--output", "-o", type=Path, default=None, metavar="FILE",
                   help="policy file to write (default: policies/CHARACTER.pt in the source tree)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args) -> int:
    for flag in ("steps", "workers", "checkpoint_every", "rollout", "validation_episodes"):
        if getattr(args, flag) < 1:
            raise TrainingError(f"--{flag.replace('_', '-')} must be at least 1, got {getattr(args, flag)}")
    if not args.beat_weight >= 0:
        raise TrainingError(f"--beat-weight must be 0 or more, got {args.beat_weight}")
    if not 0 <= args.beat_feedback <= 1:
        raise TrainingError(f"--beat-feedback must be from 0 to 1, got {args.beat_feedback}")
    for name, value, rule in balance_problems(args.balance_guard, args.balance_reflex, args.residual):
        raise TrainingError(f"--{name.replace('_', '-')} must be {rule}, got {value}")
    if args.bold_practice < 0:
        raise TrainingError(f"--bold-practice must be 0 or more, got {args.bold_practice}")
    if args.bold_practice and args.energy != "calm":
        raise TrainingError(f"--bold-practice adds random bold-space moves to the calm vocabulary; --energy "
                            f"{args.energy} practises the bold vocabulary instead: give one of them")
    if args.amplitude_curriculum and args.bold_practice == 0 and args.energy == "calm":
        raise TrainingError("--amplitude-curriculum needs bold moves to practise: add --bold-practice N "
                            "or --energy lively|bold")
    if args.validation_moves < 0:
        raise TrainingError(f"--validation-moves must be 0 or more, got {args.validation_moves}")
    if not args.learning_rate > 0:
        raise TrainingError(f"--learning-rate must be above 0, got {args.learning_rate}")
    out = args.output or POLICIES / f"{Path(str(args.character)).stem}.pt"
    if out.suffix != ".pt":
        raise TrainingError(f"policy file {out} must end in .pt")
    if not out.parent.is_dir():
        raise TrainingError(f"cannot write {out}: folder {out.parent} does not exist")
    ch = characters.load(args.character)
    for warning in ch.warnings:
        print(f"coactive: warning: {warning}", file=sys.stderr)
    options = DanceOptions()
    vocab_key = artifact_folder(ch, options).name  # calm dances find the policy by it, whatever it practised
    practised = replace(options, exploration=replace(options.exploration, space=space_of(args.energy)))
    folder = args.checkpoints or home() / "train-dance" / (
        vocab_key if args.energy == "calm" else f"{artifact_folder(ch, practised).name}-{args.energy}")
    if args.resume and latest_checkpoint(folder) is None:
        raise TrainingError(f"nothing to resume in {folder}: no checkpoint there yet (train without --resume)")
    vocab = prepare(ch, options, progress_bar(args.quiet)).vocabulary
    moves, ranks, leads = vocab.moves, None, vocab.move_leads
    if args.bold_practice:
        moves, ranks, leads = bold_practice(ch, vocab, args.bold_practice, args.seed)
        print(f"{ch.name}: practising {args.bold_practice} bold-space moves beside {len(vocab)} calm ones; "
              f"the open-loop clock lets {int((ranks == 2).sum())} of them fall", file=sys.stderr)
    elif args.energy != "calm":
        bold = prepare(ch, practised, progress_bar(args.quiet)).vocabulary
        moves, ranks, leads = energy_practice(retier(ch, bold), args.energy)
        print(f"{ch.name}: practising the {args.energy} vocabulary's {len(moves)} moves: "
              + ", ".join(f"{int((ranks == r).sum())} {t}" for r, t in enumerate(ENERGIES)), file=sys.stderr)
    config = TrainConfig(steps=args.steps, workers=args.workers, seed=args.seed, checkpoint_every=args.checkpoint_every,
                         learning_rate=args.learning_rate, n_steps=args.rollout,
                         validation_episodes=args.validation_episodes, validation_moves=args.validation_moves,
                         control=ControlConfig(beat_weight=args.beat_weight, beat_feedback=args.beat_feedback,
                                               balance_guard=args.balance_guard,
                                               balance_reflex=args.balance_reflex, residual=args.residual))
    bar = _train_bar(args.quiet, args.steps)
    started = time.perf_counter()
    state = train(ch, moves, vocab.lag, folder, config, resume=args.resume, vocabulary_key=vocab_key,
                  ray=args.ray, progress=bar, move_leads=leads,
                  move_tiers=ranks if args.amplitude_curriculum else None)
    if not args.quiet:
        bar.close()
    meta = {
        "character": ch.name, "source_hash": ch.source_hash, "vocabulary": vocab_key, "moves": moves,
        **({} if ranks is None else {"bold_practice": args.bold_practice, "practice_tiers": ranks,
                                     "amplitude_curriculum": args.amplitude_curriculum}),
        "energy": args.energy,
        "train_moves": state["train_moves"], "held_out_moves": state["held_out_moves"],
        "judged_moves": state["judged_moves"], "lead": vocab.lag,
        "control": _control_dict(config), "steps": state["steps"], "level": state["level"], "seed": args.seed,
        "workers": args.workers, "wall_seconds": round(state["wall_seconds"], 1),
        "exported_steps": state["best"]["steps"], "validation": state["validations"],
        **({"clock_validation": state["clock_validation"]} if "clock_validation" in state else {}),
        "command": "coactive " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["train-dance"]
        else f"coactive train-dance {args.character} --steps {args.steps} --workers {args.workers} --seed {args.seed}",
    }
    export_policy(out, state["best_model"], state["best_normalizer"], meta)
    best, first = state["best"], state["validations"][0]
    clock = state.get("clock_validation")
    print(f"{ch.name}: exported the checkpoint of step {best['steps']}, validation BAS {best['bas']:.3f} with "
          f"{best['falls']} falls (" + (f"the open-loop clock: {clock['bas']:.3f}, {clock['falls']} falls; step 0, "
          f"the clock with beat feedback: " if clock else "step 0, the clock: ")
          + f"{first['bas']:.3f}, {first['falls']} falls)")
    print(f"{ch.name}: {state['steps']} steps, curriculum level {state['level']}, "
          f"{state['wall_seconds']:.0f} s of PPO over all runs (resumed ones too), this command "
          f"{time.perf_counter() - started:.0f} s with set-up and validation; "
          f"wrote {out}; checkpoints in {folder}")
    return 0


def _control_dict(config) -> dict:
    return asdict(config.control)


class _Bar:
    def __init__(self, total: int):
        self.bar = tqdm(total=total, desc="train-dance", unit="steps", file=sys.stderr, leave=False)

    def __call__(self, done: int, total: int) -> None:
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        self.bar.close()


def _train_bar(quiet: bool, total: int):
    if quiet:
        return None
    return _Bar(total)
