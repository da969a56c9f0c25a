"""`coactive walk` and `coactive gait-plot`: a learned gait in coactivation space, and its footfall diagram."""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from dataclasses import replace
from pathlib import Path

from service.body.character import CharacterError
from service.commands import help_line
from service.learning.gait_training import GaitTrainConfig, GaitTrainingError
from service.learning.walking import CHARACTER_GAITS, train_budget, walk
from service.motion.babble import PREFERRED_AXES, BabbleConfig
from service.motion.gait import (
    ALTERNATION_WEIGHT,
    DEFAULT_SPARSITY,
    MAX_JOINT_VELOCITY,
    GaitError,
    Selection,
    parse_indices,
)
from service.progress import progress_bar
from service.seeing.gait_plot import GaitPlotError, gait_plot

ERRORS = (CharacterError, GaitError, GaitTrainingError, GaitPlotError)


def _on_off(text: str) -> bool:
    if text.lower() in ("on", "yes", "true", "1"):
        return True
    if text.lower() in ("off", "no", "false", "0"):
        return False
    raise argparse.ArgumentTypeError(f"expected on or off, got {text!r}")


def _own(setting: str, shown=lambda v: f"{v:g}") -> str:
    """The characters whose gait settings (`CHARACTER_GAITS`) change `setting`, for a help text: "; snake 0.1, caterpillar 0.1"."""
    own = [f"{name} {shown(given[setting])}" for name, given in CHARACTER_GAITS.items() if setting in given]
    return "; " + ", ".join(own) if own else ""


def register(sub) -> None:
    t = GaitTrainConfig()
    p = sub.add_parser(
        "walk", help=help_line("walk"),
        description="Make CHARACTER move forward at --speed m/s: PPO learns the excitations of a few of its babble "
                    "coactivations (seed §3.2), the PD targets being u = a·C(k). A committed (policies/gaits/) or "
                    "cached policy for the same character file, control space and gait settings is reused; "
                    "otherwise one is trained (--train-steps) and cached under $COACTIVE_HOME/gaits, an interrupted "
                    "training of the same gait taken up from its last checkpoint. Writes "
                    "OUT.usda (the dance's USD conventions, link contacts in its layer data) and OUT.json.")
    p.add_argument("character", help="built-in name (see `coactive characters`) or path to a character file")
    p.add_argument("--speed", type=float, required=True, metavar="V", help="target forward speed, m/s")
    space = p.add_mutually_exclusive_group()
    space.add_argument("--coactivations", metavar="I,J,...",
                       help="1-based coactivation indices, as `coactive coactivations` numbers them")
    space.add_argument("--top", type=int, metavar="K", help="the top K coactivations by singular value (default: 4)")
    space.add_argument("--random", type=int, metavar="K", help="K coactivations drawn at random with --selection-seed")
    space.add_argument("--joint-space", action="store_true", help="the full joint space (C = identity), the baseline")
    space.add_argument("--auto", type=int, metavar="K",
                       help="let training choose among the top K coactivations: each is gated and each open gate "
                            "costs --sparsity; the report names those it kept")
    p.add_argument("--selection-seed", type=int, default=0, help="seed of --random (default: %(default)s)")
    p.add_argument("--sparsity", type=float, default=DEFAULT_SPARSITY, metavar="L",
                   help="cost of an open gate under --auto (default: %(default)s)")
    p.add_argument("--seconds", type=float, default=20.0, metavar="T", help="length of the clip (default: %(default)s)")
    p.add_argument("--output", "-o", type=Path, default=Path("out/walk.usda"), metavar="OUT.usda",
                   help="the clip; OUT.json goes beside it (default: %(default)s)")
    p.add_argument("--lateral-speed", type=float, default=None, metavar="V", help="target lateral speed, m/s (default: 0)")
    p.add_argument("--acceleration", type=float, default=None, metavar="A",
                   help="initial acceleration, m/s², of the target from rest (default: 1)")
    p.add_argument("--no-acceleration", action="store_true",
                   help="the full target speed from the first step (overrides --acceleration)")
    p.add_argument("--flight-rule", type=_on_off, default=None, metavar="on|off",
                   help="end training episodes after 0.3 s with no ground contact (default: on"
                        + _own("flight_rule", lambda v: "on" if v else "off") + "; the seed trains the salamander "
                        "without it)")
    p.add_argument("--velocity-tolerance", type=float, default=None, metavar="T",
                   help="width of the speed reward: r_v = exp(-(|v - v̂|/σ)²), σ = T·max(speed, 0.5) (default: 1"
                        + _own("velocity_tolerance") + "); under 1 a gait far from its target is rewarded less, "
                        "so that going faster pays more")
    p.add_argument("--axial-friction", type=float, default=None, metavar="S",
                   help="share of each link's friction along its spine axis, belly scales (default: 1"
                        + _own("axial_friction") + ")")
    p.add_argument("--clock-hz", type=float, default=None, metavar="F",
                   help="frequency of the clock in the policy's observation, 0 for none (default: 1"
                        + _own("clock_hz") + ")")
    p.add_argument("--alternate", default=None, metavar="LINK,LINK",
                   help="two links (each with the links below it: a side's foot) that must take turns on the "
                        "ground by the clock, a run's footfalls, e.g. left_heel,right_heel; + joins links into one side, "
                        "e.g. fl_thigh+hr_thigh,fr_thigh+hl_thigh for a trot's diagonal pairs (default: none)")
    p.add_argument("--alternation-weight", type=float, default=None, metavar="W",
                   help="weight of the footfall term that --alternate adds to the reward "
                        f"(default: {ALTERNATION_WEIGHT:g})")
    p.add_argument("--pattern", default=None, metavar="I:A[@P],...",
                   help="a rhythm under the policy: A·sin(2π(clock + P)) added to coactivation I's excitation (A a "
                        "share of the action range, -1 to 1; P a phase in cycles, 0 to 1, default 0; I as "
                        "--coactivations numbers them, one of the selected), e.g. 9:-0.45,12:0.3@0.75 to "
                        "swing the kangaroo's legs in turn and lift each heel a quarter cycle later (default: none)")
    p.add_argument("--max-joint-velocity", type=float, default=None, metavar="R",
                   help="rad/s: a joint faster than this ends the gait as a blown-up simulation (default: "
                        f"{MAX_JOINT_VELOCITY:g}, as in babble" + _own("max_joint_velocity")
                        + "; a light toe's flick on landing can pass it)")
    p.add_argument("--preferred-axis", choices=PREFERRED_AXES, default=BabbleConfig().preferred_axis,
                   help="the babble's preferred axis of motion, which shapes the coactivations (default: %(default)s)")
    p.add_argument("--babble-episodes", type=int, default=BabbleConfig().episodes,
                   help="motor babble episodes (default: %(default)s)")
    p.add_argument("--policy", type=Path, default=None, metavar="FILE", help="play this gait policy file")
    p.add_argument("--start-from", type=Path, default=None, metavar="FILE",
                   help="train starting from this gait policy's actor (same character, its coactivations first, "
                        "another speed: a speed curriculum), e.g. policies/gaits/cheetah-1mps-top8.pt")
    p.add_argument("--train-further", action="store_true",
                   help="train the cached gait further, to --train-steps, from its last checkpoint, instead of "
                        "playing it")
    p.add_argument("--retrain", action="store_true",
                   help="train from scratch even when a committed or cached policy matches or an interrupted "
                        "training of the same gait could be taken up")
    p.add_argument("--train-steps", type=int, default=t.steps, metavar="N",
                   help="PPO environment steps when a policy is trained (default: %(default)s)")
    p.add_argument("--log-std", type=float, default=t.log_std, metavar="L",
                   help="the fixed log standard deviation of PPO's Gaussian policy, per excitation (default: "
                        "%(default)s, σ ≈ 0.6 of the action range); that noise drowns a --pattern's rhythm, which "
                        "wants less (the kangaroo's run: -1.5)")
    p.add_argument("--seed", type=int, default=t.seed, help="seed of PPO and its episodes (default: %(default)s)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bars")
    p.set_defaults(func=run)

    g = sub.add_parser("gait-plot", help=help_line("gait-plot"),
                       description="Draw when each foot (each link, for a chain body) of a `coactive walk` clip "
                                   "touches the ground (seed Figure 3.10).")
    g.add_argument("clip", type=Path, help="a clip written by `coactive walk`")
    g.add_argument("--output", "-o", type=Path, default=None, metavar="OUT.png", help="default: CLIP.png")
    g.add_argument("--links", default=None, metavar="A,B,...", help="rows to draw (default: the feet)")
    g.add_argument("--start", type=float, default=0.0, metavar="S", help="first second drawn (default: 0)")
    g.add_argument("--seconds", type=float, default=None, metavar="T", help="seconds drawn (default: all)")
    g.set_defaults(func=run_plot)


def selection_of(args) -> Selection:
    """The control space the flags ask for."""
    if args.joint_space:
        return Selection("joints")
    if args.coactivations is not None:
        return Selection("manual", indices=parse_indices(args.coactivations))
    if args.random is not None:
        return Selection("random", k=args.random, seed=args.selection_seed)
    if args.auto is not None:
        return Selection("auto", k=args.auto, sparsity=args.sparsity)
    if args.sparsity != DEFAULT_SPARSITY:
        raise GaitError("--sparsity is the cost of an open gate under --auto K; give --auto too, or leave it out")
    return Selection("top", k=4 if args.top is None else args.top)


def footfalls_of(args) -> tuple[tuple[str, ...] | None, float | None]:
    """The sides --alternate names and the weight of their term (None: not asked for)."""
    if args.alternate is None:
        if args.alternation_weight is not None:
            raise GaitError("--alternation-weight weighs the footfalls of --alternate; give --alternate too")
        return None, None
    sides = tuple(s.strip() for s in args.alternate.split(","))
    if len(sides) != 2 or not all(sides):
        raise GaitError(f"--alternate takes two link names, e.g. left_heel,right_heel; got {args.alternate!r}")
    return sides, ALTERNATION_WEIGHT if args.alternation_weight is None else args.alternation_weight


def pattern_of(args) -> dict[int, tuple[float, float]] | None:
    """The (amplitude, phase) --pattern gives, by 1-based coactivation (None: not asked for)."""
    if args.pattern is None:
        return None
    out: dict[int, tuple[float, float]] = {}
    for part in args.pattern.split(","):
        index, _, term = part.partition(":")
        amplitude, _, phase = term.partition("@")
        try:
            i, a, p = int(index), float(amplitude), float(phase or 0.0)
        except ValueError:
            raise GaitError(f"--pattern takes INDEX:AMPLITUDE or INDEX:AMPLITUDE@PHASE terms, e.g. 9:-0.45,12:0.3@0.75; "
                            f"got {part.strip()!r}") from None
        if i < 1 or i in out:
            raise GaitError(f"--pattern names each coactivation once, by its 1-based index; got {args.pattern!r}")
        out[i] = (a, p)
    return out


def run(args) -> int:
    if args.train_steps < 1:
        raise GaitTrainingError(f"--train-steps must be at least 1, got {args.train_steps}")
    if not (math.isfinite(args.log_std) and -5 <= args.log_std <= 1):
        raise GaitTrainingError(f"--log-std must be from -5 to 1 (σ from 0.007 to 2.7), got {args.log_std}")
    train = replace(train_budget(args.train_steps, args.seed), log_std=args.log_std)
    if args.babble_episodes < 2:
        raise GaitError(f"--babble-episodes must be at least 2, got {args.babble_episodes}")
    selection = selection_of(args)
    alternate, weight = footfalls_of(args)
    babble = BabbleConfig(episodes=args.babble_episodes, preferred_axis=args.preferred_axis)
    report = walk(args.character, args.speed, args.output, selection, seconds=args.seconds, policy=args.policy,
                  retrain=args.retrain, further=args.train_further, train=train, babble=babble, progress=progress_bar(args.quiet),
                  command="coactive " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
                  lateral_speed=args.lateral_speed, flight_rule=args.flight_rule,
                  axial_friction=args.axial_friction, clock_hz=args.clock_hz,
                  velocity_tolerance=args.velocity_tolerance,
                  alternate=alternate, alternation_weight=weight, pattern=pattern_of(args),
                  max_joint_velocity=args.max_joint_velocity, start_from=args.start_from,
                  acceleration=args.acceleration, ramp=not args.no_acceleration)
    m = report.measures
    space = "the joint space" if not report.coactivations else "coactivations " + ",".join(map(str, report.coactivations))
    resumed = report.policy.get("resumed_from")
    print(f"{report.character}: {report.policy['origin']} gait in {space} ({report.policy['path']})"
          + (f", its training taken up from the checkpoint of step {resumed}" if resumed else ""))
    print(f"  target {report.speed:g} m/s, mean {m['mean_speed']:.2f} m/s (mean abs error {m['mean_abs_speed_error']:.2f}); "
          + ("stayed up" if m["survived"] else f"ended at {m['fall_time']:.1f} s: {m['fall_reason']}")
          + f" over {report.seconds:.1f} s; " + ("no forward progress" if m['energy_per_metre'] is None else f"{m['energy_per_metre']:.3g} J/m"))
    if "sides" in m:
        sides, turns = m["sides"], m["turns"]
        print(f"  feet: one side down {sides['one_down']:.0%}, both {sides['both_down']:.0%}, "
              f"neither {sides['neither_down']:.0%}; down in their stance / swing half of the clock: "
              + ", ".join(f"{name} {t['stance']:.0%} / {t['swing']:.0%}" for name, t in zip(report.gait["alternate"], turns)))
    print(f"  wrote {report.outputs['usd']} and {report.outputs['json']}")
    return 0


def run_plot(args) -> int:
    links = [s.strip() for s in args.links.split(",") if s.strip()] if args.links else None
    out = gait_plot(args.clip, args.output or args.clip.with_suffix(".png"), links, args.start, args.seconds)
    print(f"wrote {out}")
    return 0
