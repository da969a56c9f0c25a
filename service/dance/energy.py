"""Energy: bold moves judged by the controller that will dance them, their tiers, and the vocabulary an energy allows.

The bold vocabulary of a character is its calm vocabulary (today's moves) and the moves
that random exploration finds in the bold move space (`moves.MOVE_SPACES["bold"]`). Every
move of it is judged as it will be danced: a practice score of the move at each tempo of
`HOLD_TEMPOS`, played from rest by the open-loop beat clock and, where the clock lets the
body fall or moves it off the beat, by the character's trained policy. A move enters when one
of them keeps the body up and on the beat for the whole judged count at every tempo; `holders`
says which (a move only the policy holds is never given to the clock). `energy_vocabulary` is
the one way the CLI and the service cut a vocabulary down to an energy (docs/move-discovery.md
has the rules).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Callable

import numpy as np

from service.body.character import Character
from service.body.physics import rotate
from service.dance.controller import (
    ControlConfig,
    Performer,
    committed_policy,
    load_policy,
    perform_with_policy,
    policy_hash,
)
from service.dance.performance import Score, beat_alignment_score, kinematic_beats, measure_lags
from service.dance.vocabulary import Vocabulary, VocabularyError, vocabulary_of
from service.motion.move_graph import TIERS, build_move_graph
from service.motion.moves import (
    ExplorationConfig,
    Trajectory,
    body_length_cache,
    in_calm_space,
    random_exploration,
    random_move,
)
from service.music.analysis import BEATS_PER_COUNT

ENERGIES = TIERS  # an energy allows the moves of its tier and the calmer ones
# the reference tempo first (its run gives the move's features, as the calm oracle's 1 s period does),
# then the practice range's ends: a song is danced anywhere between them
HOLD_TEMPOS = (120.0, 80.0, 160.0)
# the root's up axis must keep this much of world z throughout a judged practice (about 45 degrees of tilt),
# where a dance calls a fall only under ControlConfig.min_up: a whole dance enters each move from states a
# practice from rest never shows, so a move held only near the point of rolling over falls there (docs/bold.md)
HOLD_MIN_UP = 0.7
# and its judged count must mark the beat: a Beat Alignment Score of at least this at every tempo, its body-speed
# minima shifted by the best constant lead within HOLD_BEAT_SHIFT (each move is danced with its own measured lag),
# since a move that stays up but moves off the beat takes a dance off it wherever the energy term sends it
HOLD_MIN_BEAT = 0.6
HOLD_BEAT_SHIFT = 0.1
JUDGE_RULE = {"tempos": list(HOLD_TEMPOS), "min_up": HOLD_MIN_UP,  # keys the caches of judged vocabularies
              "min_beat": HOLD_MIN_BEAT, "beat_shift": HOLD_BEAT_SHIFT}
BOLD_FACTOR = 2.0  # a bold move moves the bodies at least this many times as far as the character's typical calm move


class EnergyError(VocabularyError):
    """An energy that cannot be danced (unknown, or no move of the vocabulary allowed); the message says what to do."""


def check_energy(energy: str) -> str:
    """The energy itself, or EnergyError naming the allowed ones."""
    if energy not in ENERGIES:
        raise EnergyError(f"unknown energy {energy!r}: choose one of {', '.join(ENERGIES)}")
    return energy


def space_of(energy: str) -> str:
    """The move space whose vocabulary an energy dances: calm dances today's, lively and bold the bold vocabulary."""
    return "calm" if check_energy(energy) == "calm" else "bold"


def practice_score(move: np.ndarray, tempo: float) -> Score:
    """The move for two counts from rest at `tempo`: the first to set the body dancing, the second judged whole."""
    interval = 60.0 / tempo
    beats = interval * np.arange(1, 3 * BEATS_PER_COUNT)
    counts = np.array([[0, BEATS_PER_COUNT], [BEATS_PER_COUNT, 2 * BEATS_PER_COUNT]])
    return Score(beats=beats, count_beats=counts, moves=[move, move], duration=float(beats[2 * BEATS_PER_COUNT + 1]))


def excursions(link_positions: np.ndarray, body_length: float) -> np.ndarray:
    """(L,) each body's RMS distance from its mean position over the frames, in body lengths."""
    p = np.asarray(link_positions, dtype=float)
    d = p - p.mean(axis=0, keepdims=True)
    return np.sqrt((d * d).sum(axis=2).mean(axis=0)) / body_length


def play(character: Character, move: np.ndarray, tempo: float, policy=None, lead: float = 0.0,
         min_up: float = HOLD_MIN_UP) -> Trajectory:
    """One practice score of the move under the open-loop clock (`policy` None) or a policy, as a Trajectory.

    The trajectory is sampled at the controller's rate over the whole score; `excursion` and
    `beat_alignment` (`best_lead_alignment`) are measured over the judged (second) count, and
    `valid` is whether the body stayed up with its root's up axis above `min_up` of world z and
    no forbidden link on the ground.
    """
    score = practice_score(move, tempo)
    vels, links = [], []
    times = []

    def record(stage: Performer) -> None:
        times.append(stage.t)
        vels.append(stage.sensed["ang_vel"].copy())
        links.append(stage.sensed["pos"].copy())

    perf = perform_with_policy(character, score, policy, lead=lead, on_step=record, min_up=min_up)
    judged_beats = score.beats[BEATS_PER_COUNT:2 * BEATS_PER_COUNT + 1]
    links_a, times_a = np.array(links), np.array(times)
    judged = (times_a >= score.beats[BEATS_PER_COUNT]) & (times_a <= score.beats[2 * BEATS_PER_COUNT])
    moved = excursions(links_a[judged], body_length_cache(character)) if judged.sum() > 1 else np.zeros(1)
    forward = rotate(perf.link_orientations[0, 0], np.array([1.0, 0.0, 0.0]))
    return Trajectory(dt=1.0 / 30.0 if len(times_a) < 2 else float(np.median(np.diff(times_a))),
                      joint_velocities=np.array(vels), link_positions=links_a, root_positions=links_a[:, 0],
                      forward=forward, valid=not perf.fell,
                      reason="" if not perf.fell else f"{tipped(perf.fall_reason, min_up)} at {tempo:g} BPM",
                      holder="policy" if policy is not None else "clock", excursion=float(np.median(moved)),
                      beat_alignment=best_lead_alignment(judged_beats,
                                                         kinematic_beats(perf.speed_times, perf.body_speed)))


def best_lead_alignment(beats: np.ndarray, motion_beats: np.ndarray, shift: float = HOLD_BEAT_SHIFT) -> float:
    """The Beat Alignment Score of `motion_beats` against `beats` under the best constant lead from -`shift`
    to +`shift` s (5 ms steps): how well a move marks the beat once it is led by its own lag, which a judge
    does not know yet."""
    motion_beats = np.asarray(motion_beats, dtype=float)
    shifts = np.linspace(-shift, shift, 2 * round(shift / 0.005) + 1)
    return max(beat_alignment_score(beats, motion_beats - d) for d in shifts)


def tipped(reason: str, min_up: float) -> str:
    """A fall's reason as a judge with a margin says it: a body under `min_up` (above a dance's own fall line)
    has tipped too far rather than flipped over."""
    if reason == "the body flipped over" and min_up > ControlConfig.min_up:
        return f"the body tipped past the judge's margin (its root's up axis under {min_up:g} of world z)"
    return reason


def judge_move(character: Character, move: np.ndarray, policy=None, lead: float = 0.0,
               tempos: tuple[float, ...] = HOLD_TEMPOS, min_beat: float = HOLD_MIN_BEAT) -> Trajectory:
    """Does the controller that will dance the move keep the body up, on the beat, for a whole count at every tempo?

    Up means with a margin: the root's up axis above `HOLD_MIN_UP` throughout, and no
    forbidden link on the ground. On the beat means a judged count's `beat_alignment` of at
    least `min_beat`.

    The open-loop clock is tried first; where it lets the body fall or moves it off the beat at
    any tempo and a policy is given, the policy is tried at every tempo. The Trajectory returned
    is the holder's run at the first tempo (`holder` "clock" or "policy"), or the clock's failed
    run (`valid` False) when neither holds.
    """
    failed = None
    for who in (None, policy) if policy is not None else (None,):
        runs = []
        for tempo in tempos:
            run = play(character, move, tempo, who, lead)
            if run.valid and run.beat_alignment < min_beat:
                run = replace(run, valid=False, reason=f"the move is off the beat (Beat Alignment Score "
                                                       f"{run.beat_alignment:.2f}, under {min_beat:g}) at {tempo:g} BPM")
            if not run.valid:
                failed = failed or run
                break
            runs.append(run)
        if len(runs) == len(tempos):
            return runs[0]
    return failed


def bold_practice(character: Character, calm: Vocabulary, count: int, seed: int = 0
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What a controller practises to hold bold moves: the calm moves, then `count` random bold-space moves.

    The bold vocabulary keeps only moves some controller already holds, so practising it
    would never show PPO a move the clock lets fall; these are drawn from the bold space
    whatever the clock makes of them. Returns the moves (n, d, 2), each one's tier rank for the
    amplitude curriculum (`dance_env.practice_pool`: 0 calm, 1 a bold-space move the clock
    holds, on the beat, at every tempo of `HOLD_TEMPOS` (`judge_move`), 2 one it does not) and
    each one's lead beyond the calm vocabulary's lag (a bold-space move's is 0: its own lag is unmeasured).
    """
    rng = np.random.default_rng(seed)
    config = replace(ExplorationConfig(), space="bold", seed=seed)
    drawn = [random_move(character, rng, config) for _ in range(count)]
    ranks = [1 if judge_move(character, m, None, calm.lag).valid else 2 for m in drawn]
    moves = np.concatenate([calm.moves, np.array(drawn).reshape(count, *calm.moves.shape[1:])])
    return moves, np.r_[np.zeros(len(calm), int), ranks].astype(int), np.r_[calm.move_leads, np.zeros(count)]


def energy_practice(vocab: Vocabulary, energy: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What a controller practises to dance an energy: the moves `energy_vocabulary` allows a policy.

    The dance of that energy is danced from these very moves, so practising them is
    practising the dance; the clock-only cut is not taken, since a policy may dance the moves
    only a policy holds. Returns the moves (n, d, 2), each one's tier rank for the amplitude
    curriculum (`dance_env.practice_pool`: 0 calm, 1 lively, 2 bold, so that calm moves come
    first) and each one's lead beyond the vocabulary's lag (`Vocabulary.move_leads`).
    """
    allowed, _ = energy_vocabulary(vocab, energy, clock=False)
    ranks = np.array([ENERGIES.index(t) for t in (allowed.tiers or ["calm"] * len(allowed))], dtype=int)
    return allowed.moves, ranks, allowed.move_leads


def judging_policy(character: Character):
    """(the committed policy, its hash) that judges the character's bold moves, or (None, None) without one."""
    path = committed_policy(character)
    if path is None:
        return None, None
    return load_policy(path), policy_hash(path)


def energy_tiers(character: Character, moves: list[np.ndarray], moved: list[float]) -> list[str]:
    """Each move's tier by the rule of docs/move-discovery.md.

    calm: the move lies in the calm space (every active DOF at the base frequency, within
    0.8 of the smaller side of its range: today's moves), or it moves the bodies less than
    the character's typical calm move (the median of the calm moves' median excursion).
    bold: its bodies' median excursion is at least `BOLD_FACTOR` times that typical one.
    lively: the rest. A move outside the calm space that moves the body less than a calm move
    is no livelier for it: called lively, the energy term would have sent the kangaroo's
    smallest moves to the loudest counts. The rule is relative to the character because
    bodies of different build move different shares of their length.
    """
    calm = [in_calm_space(character, m) for m in moves]
    typical = float(np.median([x for x, c in zip(moved, calm) if c])) if any(calm) else 0.0
    return ["calm" if c or x < typical else ("bold" if x >= BOLD_FACTOR * typical else "lively")
            for c, x in zip(calm, moved)]


def retier(character: Character, vocab: Vocabulary) -> Vocabulary:
    """A bold vocabulary with its tiers by today's `energy_tiers`, from the excursions it keeps (unchanged
    otherwise), so that a vocabulary cached under an older rule is cut and choreographed by this one."""
    if vocab.tiers is None or vocab.excursions is None:
        return vocab
    tiers = energy_tiers(character, list(vocab.moves), list(vocab.excursions))
    return vocab if tiers == vocab.tiers else replace(vocab, tiers=tiers)


def bold_vocabulary(character: Character, calm: Vocabulary, config: ExplorationConfig = ExplorationConfig(),
                    progress: Callable[[int], None] | None = None, workers: int = 1,
                    judge: tuple | None = None, coactivations: np.ndarray | None = None) -> Vocabulary:
    """The calm vocabulary's moves and `config.count` more from the bold space by Algorithm 1, each judged by
    `judge_move` (see `combine`).

    Given the babble's coactivations, the bold moves use them as the calm ones do: all drawn in
    that basis where `config.basis` is "coactivation"; per DOF otherwise, but for the bold
    space's `coordinated` share (`moves.coordinated_move`; none in today's bold space).

    Parameters
    ----------
    character : Character
    calm : Vocabulary
        The character's calm vocabulary (its moves come first, in order, where a controller holds them).
    config : ExplorationConfig
        Count, tries, seed of the bold exploration (its space is taken as "bold").
    progress : callable, optional
        Called with 1 for each bold move found.
    workers : int
        Processes for the new moves' PD lags.
    judge : (policy, hash), optional
        The policy that may hold what the clock cannot, and its file's hash; by default the
        character's committed policy (`judging_policy`), none for a character without one.
    coactivations : np.ndarray, optional
        C(k), (k, d): the babble's top `config.coactivations` coactivations; without them every
        bold move is drawn per DOF.

    Returns
    -------
    Vocabulary
        With `tiers`, `holders`, `excursions` and `judged_with` set; `lag` is the calm vocabulary's.
    """
    policy, digest = judge if judge is not None else judging_policy(character)
    in_basis = coactivations is not None and config.basis == "coactivation"
    found = random_exploration(character, replace(config, space="bold"), progress=progress,
                               oracle=lambda move: judge_move(character, move, policy, calm.lag),
                               known=list(calm.moves), basis=coactivations if in_basis else None,
                               coordination=None if in_basis else coactivations)
    return combine(character, calm, found.moves, found.trajectories, found.attempts, (policy, digest), workers)


def combine(character: Character, calm: Vocabulary, moves: list[np.ndarray], trajectories: list[Trajectory],
            attempts: int, judge: tuple, workers: int = 1) -> Vocabulary:
    """The bold vocabulary: the calm moves a controller holds (judged here) and the bold-space moves found
    (with their judged runs), their features from those runs, a PD lag per move the clock holds (a move
    only the policy holds takes the calm vocabulary's lag), tiers by `energy_tiers` and who holds each."""
    policy, digest = judge
    kept_moves, kept_trajs, kept_lags = [], [], []
    for i, move in enumerate(calm.moves):
        traj = judge_move(character, move, policy, calm.lag)
        if traj.valid:
            kept_moves.append(move)
            kept_trajs.append(traj)
            kept_lags.append(float(calm.lags[i]) if calm.lags is not None else calm.lag)
    new_clock = [m for m, t in zip(moves, trajectories) if t.holder == "clock"]
    _, lags = measure_lags(character, new_clock, workers=workers) if new_clock else (0.0, np.zeros(0))
    by_clock = iter(lags)
    for move, traj in zip(moves, trajectories):
        kept_moves.append(move)
        kept_trajs.append(traj)
        kept_lags.append(float(next(by_clock)) if traj.holder == "clock" else calm.lag)
    if not kept_moves:
        raise VocabularyError(f"no move of {character.name!r} is held by its controller at "
                              f"{', '.join(f'{t:g}' for t in HOLD_TEMPOS)} BPM; check its joint limits")
    vocab = vocabulary_of(character, kept_moves, kept_trajs, calm.attempts + attempts, workers, lags=False)
    # built anew, not assigned: the Vocabulary gives each move's features its tier, which the choreography reads
    return replace(vocab, lag=calm.lag, lags=np.array(kept_lags),
                   tiers=energy_tiers(character, kept_moves, [t.excursion for t in kept_trajs]),
                   holders=[t.holder for t in kept_trajs], excursions=[t.excursion for t in kept_trajs],
                   judged_with=digest, space="bold")


def energy_vocabulary(vocab: Vocabulary, energy: str, clock: bool) -> tuple[Vocabulary, np.ndarray]:
    """The moves an energy allows, as a vocabulary of their own, and their indices in `vocab`.

    An energy allows its own tier and the calmer ones (calm: calm; lively: calm and lively;
    bold: all). With `clock` (the open-loop clock will dance) a move only the policy holds
    is left out. A vocabulary without tiers (today's calm one) is calm throughout. The
    graph is built again on the moves kept, so that the choreography walks only them.
    """
    allowed = ENERGIES[:ENERGIES.index(check_energy(energy)) + 1]
    tiers = vocab.tiers or ["calm"] * len(vocab)
    holders = vocab.holders or ["clock"] * len(vocab)
    index = np.array([i for i, (t, h) in enumerate(zip(tiers, holders))
                      if t in allowed and not (clock and h != "clock")], dtype=int)
    if len(index) == 0:
        raise EnergyError(f"no move of the vocabulary is {energy} or calmer"
                          + (" and held by the open-loop clock; dance with a trained policy (--controller policy)"
                             if clock else "") + ", or choose another energy")
    if len(index) == len(vocab):
        return vocab, index
    features = [vocab.features[i] for i in index]
    sub = Vocabulary(moves=vocab.moves[index], features=features, graph=build_move_graph(features), lag=vocab.lag,
                     attempts=vocab.attempts, lags=None if vocab.lags is None else np.asarray(vocab.lags)[index],
                     tiers=[tiers[i] for i in index], holders=[holders[i] for i in index],
                     excursions=None if vocab.excursions is None else [vocab.excursions[i] for i in index],
                     judged_with=vocab.judged_with, space=vocab.space)
    return sub, index
