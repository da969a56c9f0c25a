"""The walk job: a character and a target speed in, a USD clip of its learned gait and a report out.

`walk` is what `coactive walk` and the service's gait job run: it resolves the
control space (the babble's coactivations, cached), reuses a gait policy for the same
character file, control space and gait settings (committed under `policies/gaits/`,
else cached under $COACTIVE_HOME/gaits), or trains one with PPO and caches it, plays
it in physics with the run-time player and exports the clip with the dance's USD
conventions, the link contacts in its layer data for `coactive gait-plot`.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from exporters.usd import Clip, write_clip
from service import store
from service.body import character as character_files
from service.body.character import Character
from service.dance.coactivation_cache import prepared_coactivations
from service.learning.gait_training import (
    GaitTrainConfig,
    GaitTrainingError,
    export_gait_policy,
    resumable_steps,
    start_problem,
    train_gait,
)
from service.motion.babble import BabbleConfig
from service.motion.gait import (
    MAX_JOINT_VELOCITY,
    GaitConfig,
    GaitError,
    GaitPolicy,
    Selection,
    control_space,
    feet,
    gait_measures,
    load_gait_policy,
    play_gait,
    select_rows,
    side_links,
)
from service.progress import Progress, silent

GAITS = Path(__file__).resolve().parents[2] / "policies" / "gaits"

# What a body needs beyond the defaults to move as the seed's gaits do: the snake and the
# caterpillar slither on belly scales (friction along the spine a tenth of across it), with
# the reward weighted toward the target speed (at a fifth and equal weights every snake gait
# levelled off well under 1 m/s, policies/README.md); the caterpillar's slow inching also gets
# a tighter speed tolerance, since the tolerance's floor of 0.5 m/s left standing still nearly
# as well rewarded as its target; the salamander trains without the flight rule (seed §3.3)
# and in the dance's 240 Hz world with 20 solver iterations, since at 120 Hz its limbs give
# way at rest and its head, a forbidden link, lands (BENCHMARKS.md, *Gaits*); the cheetah's
# blow-up rule is 200 rad/s, as the kangaroo's run's is, since under babble's 80 the rule
# ended its training's later judgements and the gait went slower (docs/design/gait.md has
# the paired trainings).
CHARACTER_GAITS = {
    "snake": {"axial_friction": 0.1, "clock_hz": 1.5, "velocity_weight": 0.8, "energy_weight": 0.2},
    "caterpillar": {"axial_friction": 0.1, "clock_hz": 1.5, "velocity_weight": 0.8, "energy_weight": 0.2,
                    "velocity_tolerance": 0.5},
    "salamander": {"flight_rule": False, "physics_hz": 240.0, "solver_iterations": 20},
    "kangaroo": {"physics_hz": 240.0, "solver_iterations": 20, "min_up": 0.6, "velocity_weight": 0.8,
                 "energy_weight": 0.2, "episode_seconds": 10.0},
    "cheetah": {"velocity_weight": 0.8, "energy_weight": 0.2, "max_joint_velocity": 200.0},
}
# PPO settings a character's gaits train with beyond `train_budget`'s (docs/design/gait.md says why)
CHARACTER_TRAINING = {
    "kangaroo": {"gamma": 0.99, "learning_rate": 3e-4, "judge_seconds": 20.0, "checkpoint_every": 50_000},
    "cheetah": {"gamma": 0.99, "learning_rate": 3e-4, "judge_seconds": 20.0, "checkpoint_every": 50_000},
}
# decimals of C(k) and its gains in a gait's key: coarse enough that another LAPACK build's last bits
# (a babble's SVD differs in them) leave the key as it was, fine enough that another babble changes it
KEY_DECIMALS = 6
# GaitConfig fields added after the first gaits were committed, with the defaults a key leaves out
UNKEYED_DEFAULTS = {"alternate": (), "alternation_weight": 0.0, "pattern": (), "pattern_phase": (),
                    "max_joint_velocity": MAX_JOINT_VELOCITY}


def character_training(character: Character, train: GaitTrainConfig) -> GaitTrainConfig:
    """`train` with the character's own PPO settings (`CHARACTER_TRAINING`); its checkpoint interval only
    where the budget holds five of them, so that a short budget keeps `train_budget`'s."""
    own = dict(CHARACTER_TRAINING.get(character.name, {}))
    if "checkpoint_every" in own:
        own["checkpoint_every"] = max(train.checkpoint_every, min(own["checkpoint_every"], train.steps // 5))
    return replace(train, **own)


@dataclass
class WalkReport:
    """What a walk did, as OUT.json holds it: the gait asked for, the policy that walked, and its measures."""

    character: str
    speed: float
    selection: dict
    coactivations: list[int]  # 1-based rows of C(k), empty for the full joint space
    gait: dict
    policy: dict  # where it came from: "committed", "cached", "trained" or "file", its path and training
    measures: dict
    seconds: float
    frames: int
    fps: float
    outputs: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


def gait_settings(character: Character, speed: float, ramp: bool = True, **overrides) -> GaitConfig:
    """The gait config of a character at a speed: defaults, then `CHARACTER_GAITS`, then what the caller set
    (None: not set); `ramp` False gives the full target from the first step (no initial acceleration)."""
    given = {k: v for k, v in overrides.items() if v is not None}
    unknown = sorted(set(given) - set(GaitConfig.__dataclass_fields__))
    if unknown:
        raise GaitError(f"unknown gait settings {unknown}")
    config = {**CHARACTER_GAITS.get(character.name, {}), **given, "speed": float(speed)}
    if not ramp:
        config["acceleration"] = None
    return GaitConfig(**config)


def gait_key(character: Character, basis: np.ndarray, gains: np.ndarray, gait: GaitConfig,
             selection: Selection | None = None) -> str:
    """What a reusable gait policy must match: the character file, the control space and the gait settings
    (and, for an automatic selection, its sparsity cost: the pool alone does not say what was kept).
    Settings added after gaits were committed (`UNKEYED_DEFAULTS`) count only away from their defaults,
    so that those gaits keep their keys."""
    settings = {k: v for k, v in asdict(gait).items() if not (k in UNKEYED_DEFAULTS and v == UNKEYED_DEFAULTS[k])}
    parts = [character.source_hash, _key_rounded(basis), _key_rounded(gains), settings]
    if selection is not None and selection.kind == "auto":
        parts.append({"auto_sparsity": selection.sparsity})
    return store.key(*parts)


def _key_rounded(a: np.ndarray) -> list:
    """`a` rounded to `KEY_DECIMALS`, as a list; + 0.0 so that an entry zero up to the last bits never keys as -0.0."""
    return (np.round(np.asarray(a, dtype=float), KEY_DECIMALS) + 0.0).tolist()


def find_policy(character: Character, key: str) -> tuple[Path, str] | None:
    """A committed (policies/gaits/) or cached gait policy with this key, with where it came from."""
    for path in sorted(GAITS.glob(f"{character.name}-*.pt")):
        try:
            if load_gait_policy(path).meta.get("key") == key:
                return path, "committed"
        except GaitError:
            continue
    cached = store.entry("gaits", character.name, key) / "policy.pt"
    return (cached, "cached") if cached.is_file() else None


def _check_output(out: Path) -> None:
    if out.suffix.lower() not in (".usda", ".usdc", ".usd"):
        raise GaitError(f"output {out} must end in .usda, .usdc or .usd")
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise GaitError(f"cannot write {out}: folder {folder} does not exist (create it or choose another -o)")
    if not os.access(folder, os.W_OK):
        raise GaitError(f"cannot write {out}: folder {folder} is not writable (choose another -o)")


def walk(character: str | os.PathLike | Character, speed: float, out: str | os.PathLike,
         selection: Selection = Selection(), seconds: float = 20.0, policy: str | os.PathLike | None = None,
         retrain: bool = False, train: GaitTrainConfig = GaitTrainConfig(), babble: BabbleConfig = BabbleConfig(),
         progress: Progress = silent, command: str = "", ramp: bool = True, further: bool = False,
         pattern: Mapping[int, tuple[float, float]] | None = None, start_from: str | os.PathLike | None = None,
         **gait_overrides) -> WalkReport:
    """Make a character walk (slither, crawl) at `speed` m/s for `seconds`, and write OUT.usda and OUT.json.

    Parameters
    ----------
    character : str, path or Character
        A built-in name or a character file.
    speed : float
        Target forward speed, m/s (> 0).
    out : path
        The USD clip; the report goes beside it as OUT.json.
    selection : Selection
        The control space: manual 1-based indices, top k, a seeded random k, or the joints.
    seconds : float
        Length of the played clip (the gait may end earlier by a termination rule; the report says so).
    policy : path, optional
        A gait policy file to play instead of finding or training one; its own control space and settings
        (its target speed among them) rule, and the report gives them.
    retrain : bool
        Train even when a committed or cached policy matches.
    train : GaitTrainConfig
        PPO's budget and settings when a policy is trained.
    babble : BabbleConfig
        The babble whose coactivations make the control space (its preferred axis among them).
    progress : Progress
        Gets ("babble", done, total) and ("train", steps, total).
    command : str
        The command line, kept in a trained policy's provenance.
    ramp : bool
        Ramp the target up from rest (the initial acceleration); False: the full target at once.
    further : bool
        Take the cached gait's finished training further, to `train.steps`, from its last checkpoint,
        instead of playing it (GaitError when there is none, or it has trained that far already).
    pattern : mapping of int to (float, float), optional
        A rhythm under the policy: coactivation (1-based, of the selection; a DOF in the joint space) to
        the amplitude A, a share of the action range, and the phase φ, in cycles, of A·sin(2π(f·t + φ))
        on the clock, added to its excitation (`GaitConfig.pattern`). Not with an automatic selection.
    start_from : path, optional
        A gait policy file of the same character (another speed, say), on this control space or on its
        first rows, whose actor a training starts from (`gait_training.warm_start`), a speed curriculum.
        A policy is then reused only when it was trained from the same file.
    **gait_overrides
        GaitConfig fields (None: the character's default, see `gait_settings`).

    Returns
    -------
    WalkReport
        Also written to OUT.json. Both files are written, or none.
    """
    out = Path(out)
    if not (isinstance(speed, (int, float)) and np.isfinite(speed) and speed > 0):
        raise GaitError(f"--speed must be a positive number of m/s, got {speed}")
    if not (np.isfinite(seconds) and seconds > 0):
        raise GaitError(f"--seconds must be positive, got {seconds}")
    _check_output(out)
    ch = character if isinstance(character, Character) else character_files.load(character)
    if policy is not None and start_from is not None:
        raise GaitError("--start-from starts a training, and --policy plays a file without one: give one of them")
    if policy is not None:
        chosen = load_gait_policy(policy)
        if chosen.meta.get("source_hash") != ch.source_hash:
            raise GaitError(f"gait policy {policy} was trained on another character file "
                            f"({chosen.meta.get('character')}); train one for {ch.name} without --policy")
        gait, origin, path, rows = chosen.config, "file", Path(policy), chosen.meta.get("coactivations", [])
        selection = Selection(**chosen.meta["selection"]) if "selection" in chosen.meta else selection
    else:
        gait = gait_settings(ch, speed, ramp, **gait_overrides)
        problems = gait.problems()
        if problems:
            raise GaitError("; ".join(problems))
        for name in gait.alternate:
            side_links(ch, name)  # names the links there are when one is not the character's
        coacts = None
        if selection.kind != "joints":
            coacts, _ = prepared_coactivations(ch, babble, progress)
        basis, gains = control_space(ch, coacts, selection)
        rows = [] if selection.kind == "joints" else [int(r) + 1 for r in select_rows(selection, coacts, ch.dof_count)]
        if pattern:
            gait = _with_pattern(gait, pattern, selection, rows or list(range(1, ch.dof_count + 1)))
        key = gait_key(ch, basis, gains, gait, selection)
        start = None
        if start_from is not None:
            start, train = _starting_gait(start_from, ch, basis, gains, gait, selection, train)
        found = None if retrain else find_policy(ch, key)
        chosen = None if found is None else load_gait_policy(found[0])
        if chosen is not None and start is not None \
                and chosen.meta.get("train", {}).get("start_from", "") != train.start_from:
            found = None  # trained another way: train this one from the start asked for
        if further and not retrain:
            _check_further(ch, key, gait, character_training(ch, train), selection, found)
            found = None
        if found is not None:
            path, origin = found
        else:
            chosen, path = _train(ch, basis, gains, gait, character_training(ch, train), selection, rows, key, babble,
                                  progress, command, fresh=retrain, start=start)
            origin = "trained"
        if selection.kind == "auto":  # the pool's coactivations that training kept, as `_train` recorded them
            rows = list(chosen.meta["coactivations"])
    run = play_gait(ch, chosen, seconds, gait)
    foot_links = feet(ch)
    measures = gait_measures(run, gait, foot_links, [side_links(ch, n) for n in gait.alternate])
    contacts = {"links": run.link_names, "feet": foot_links, "fps": run.fps,
                "frames": ["".join("1" if c else "0" for c in run.contacts[:, j]) for j in range(len(run.link_names))]}
    info = {"character": ch.name, "speed": float(gait.speed), "selection": asdict(selection), "coactivations": rows,
            "gait": asdict(gait), "policy": {"origin": origin, "path": str(path), **_provenance(chosen)}}
    clip = Clip(fps=run.fps, link_names=run.link_names, positions=run.link_positions,
                orientations=run.link_orientations)
    write_clip(out, ch, clip, layer_data={"gait": {**info, "measures": measures}, "contacts": contacts})
    report = WalkReport(**info, measures=measures, seconds=float(len(run.com) - 1) / run.fps, frames=len(run.com),
                        fps=run.fps, outputs={"usd": str(out), "json": str(out.with_suffix(".json"))})
    try:
        store.write_json(out.with_suffix(".json"), report.to_dict())
    except BaseException:
        out.unlink(missing_ok=True)
        raise
    return report


def _with_pattern(gait: GaitConfig, pattern: Mapping[int, tuple[float, float]], selection: Selection,
                  rows: list[int]) -> GaitConfig:
    """`gait` with the pattern's amplitudes and phases laid on the control space's rows; GaitError naming a bad one."""
    if selection.kind == "auto":
        raise GaitError("a pattern plays on chosen coactivations; an automatic selection (--auto) chooses them "
                        "only in training, so give --coactivations instead")
    outside = sorted(set(pattern) - set(rows))
    if outside:
        space = "DOFs 1.." + str(len(rows)) if selection.kind == "joints" else "coactivations " + ",".join(map(str, rows))
        raise GaitError(f"the pattern names {outside}, outside the control space ({space}); "
                        "a pattern plays on the selected ones")
    terms = [pattern.get(r, (0.0, 0.0)) for r in rows]
    phases = tuple(float(p) for _, p in terms)
    gait = replace(gait, pattern=tuple(float(a) for a, _ in terms), pattern_phase=phases if any(phases) else ())
    problems = gait.problems()
    if problems:
        raise GaitError("; ".join(problems))
    return gait


def _starting_gait(path: str | os.PathLike, ch: Character, basis, gains, gait: GaitConfig, selection: Selection,
                   train: GaitTrainConfig) -> tuple[GaitPolicy, GaitTrainConfig]:
    """The gait policy a training starts from, and `train` naming it ("FILE@SHA"); GaitError when it cannot be."""
    if selection.kind == "auto":
        raise GaitError("--start-from gives a gated training (--auto) nothing to start its gates from; "
                        "give the coactivations the starting gait was trained on (--coactivations or --top)")
    start = load_gait_policy(path)
    problem = start_problem(start, ch, basis, gains, gait, train.net)
    if problem:
        raise GaitError(f"cannot start from {path}: {problem}")
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]
    return start, replace(train, start_from=f"{Path(path).name}@{digest}")


def _check_further(ch: Character, key: str, gait: GaitConfig, train: GaitTrainConfig, selection: Selection,
                   found: tuple[Path, str] | None) -> None:
    """GaitError unless the cache holds a training of this gait that can go on to `train.steps`."""
    if found is not None and found[1] == "committed":
        raise GaitError(f"this gait is the committed {found[0].name}, which has no training here to take further; "
                        "give --retrain to train one afresh")
    gates = selection.sparsity if selection.kind == "auto" else None
    # asked with an unbounded budget, so that a training already at or past train.steps is found and named
    steps = resumable_steps(store.entry("gaits", ch.name, key) / "training", ch, gait, replace(train, steps=2**62), gates)
    if steps is None:
        raise GaitError("no cached training of this gait with these PPO settings to take further; "
                        "leave out --train-further to train one")
    if steps >= train.steps:
        raise GaitError(f"the cached training of this gait has run {steps} steps; give --train-steps above that "
                        "to train it further")


def _provenance(policy: GaitPolicy) -> dict:
    start = policy.meta.get("train", {}).get("start_from", "")
    return {**{k: policy.meta.get(k) for k in ("steps", "exported_steps", "wall_seconds", "seed", "command",
                                               "validation", "resumed_from")
               if k in policy.meta}, **({"start_from": start} if start else {})}


def _train(ch: Character, basis, gains, gait: GaitConfig, train: GaitTrainConfig, selection: Selection, rows: list,
           key: str, babble: BabbleConfig, progress: Progress, command: str,
           fresh: bool = False, start: GaitPolicy | None = None) -> tuple[GaitPolicy, Path]:
    """Train a gait policy in the cache's folder for this key, export it there, and load it back.

    An interrupted training of the same gait and PPO settings in that folder is taken up from its
    latest checkpoint (`resumable_steps`; the policy's meta says from which step) unless `fresh`.
    """
    folder = store.entry("gaits", ch.name, key)
    bar: Callable[[int, int], None] = lambda done, total: progress("train", done, total)
    gates = selection.sparsity if selection.kind == "auto" else None
    with training_lock(folder):
        resumed = None if fresh else resumable_steps(folder / "training", ch, gait, train, gates)
        state = train_gait(ch, basis, gains, folder / "training", gait, train, resume=resumed is not None,
                           progress=bar, gate_sparsity=gates, start=start)
        return _export(ch, basis, gains, gait, train, selection, rows, key, babble, command, folder, state, resumed,
                       gates)


def _export(ch: Character, basis: np.ndarray, gains: np.ndarray, gait: GaitConfig, train: GaitTrainConfig,
            selection: Selection, rows: list, key: str, babble: BabbleConfig, command: str, folder: Path, state: dict,
            resumed: int | None, gates: float | None) -> tuple[GaitPolicy, Path]:
    """The finished training's best policy, written to the folder's policy.pt with its meta, loaded back."""
    if gates is not None:  # the pool's coactivations that the exported policy kept
        rows = [rows[i] for i in state["best"]["kept"]]
    meta = {"character": ch.name, "source_hash": ch.source_hash, "key": key, "config": asdict(gait),
            "selection": asdict(selection), "coactivations": rows, "babble": asdict(babble), "train": asdict(train),
            "steps": state["steps"], "exported_steps": state["best"]["steps"], "seed": train.seed,
            "wall_seconds": round(state["wall_seconds"], 1), "validation": state["validations"],
            "command": command, **({"resumed_from": resumed} if resumed is not None else {})}
    path = export_gait_policy(folder / "policy.pt", state["best_model"], state["best_normalizer"], basis, gains, meta)
    return load_gait_policy(path), path


@contextlib.contextmanager
def training_lock(folder: Path):
    """Hold the gait folder's training lock for the block, or raise GaitTrainingError at once.

    One training per gait key: a second one (another seed, another process or server job) would
    start by clearing the folder and the two would then write each other's checkpoints. The lock
    is an flock on FOLDER/training.lock, so the system frees it when its holder dies.
    """
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "training.lock"
    with open(path, "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "another process"
            raise GaitTrainingError(
                f"this gait is being trained already (by {holder}, in {folder}): wait for that training to "
                f"finish, then ask again to play its policy; for a second training of the same gait at once "
                f"(another --seed) give it another COACTIVE_HOME") from None
        try:
            f.seek(0)
            f.truncate()
            f.write(f"process {os.getpid()}")
            f.flush()
            yield
        finally:
            f.truncate(0)
            fcntl.flock(f, fcntl.LOCK_UN)


def train_budget(steps: int, seed: int = 0) -> GaitTrainConfig:
    """PPO's settings for a budget of `steps`: a short run is not padded to a whole default rollout, and
    keeps about five checkpoints. What `coactive walk --train-steps` and the service's gait job train with.
    """
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise GaitTrainingError(f"the training budget must be at least 1 step, got {steps}")
    d = GaitTrainConfig()
    rollout = min(d.n_steps, max(64, int(steps)))
    return GaitTrainConfig(steps=int(steps), seed=seed, n_steps=rollout, batch_size=min(d.batch_size, rollout),
                           checkpoint_every=max(rollout, min(d.checkpoint_every, int(steps) // 5)))


def selection_command(selection: Selection) -> str:
    """The walk flags that ask for a selection."""
    if selection.kind == "manual":
        return "--coactivations " + ",".join(str(i) for i in selection.indices)
    if selection.kind == "top":
        return f"--top {selection.k}"
    if selection.kind == "random":
        return f"--random {selection.k} --selection-seed {selection.seed}"
    if selection.kind == "auto":
        return f"--auto {selection.k} --sparsity {selection.sparsity:g}"
    return "--joint-space"

