"""The choreography played in physics under the open-loop beat clock, and the Beat Alignment Score.

A `Score` is the moves on the beat grid, one per eight-count, each led by its own
measured PD lag; `perform` simulates it from rest and records a `Performance` (frames,
body speed, the first fall) through the `Recorder` that both controllers share;
`measure_lags` finds the leads; `beat_alignment_score` judges the motion against the
beats. docs/design/dance.md explains the phase clock and the leads.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Callable

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.signal import argrelmin

from service.body.character import Character
from service.body.physics import World
from service.executor import fork_map
from service.motion.moves import base_frequency


def beat_position(beats: np.ndarray, t) -> np.ndarray:
    """Continuous beat index at times t: n on beat n, linear between, extrapolated at the ends."""
    beats = np.asarray(beats, dtype=float)
    t = np.asarray(t, dtype=float)
    idx = np.arange(len(beats), dtype=float)
    pos = np.interp(t, beats, idx)
    if t.size and beats[0] <= t.min() and t.max() <= beats[-1]:
        return pos  # inside the grid, as a dance's every control step but the first and last is
    first, last = beats[1] - beats[0], beats[-1] - beats[-2]
    pos = np.where(t < beats[0], (t - beats[0]) / first, pos)
    return np.where(t > beats[-1], len(beats) - 1 + (t - beats[-1]) / last, pos)


def move_phase(beat_pos, move: np.ndarray, peak: float | None = None) -> np.ndarray:
    """Global phase ψ that puts the move's base-frequency DOFs at an extreme on each whole beat
    (`moves.base_frequency`; `peak`, that frequency, when the caller already knows it). Slower DOFs
    take the shift of `moves.dance_pose`, which `Score` applies."""
    return np.pi / (base_frequency(move) if peak is None else peak) * (np.asarray(beat_pos) + 0.5)


SWITCH_BEATS = 1.0  # a move fades into the next over the last beat of its count


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


@dataclass
class Score:
    """What the performance plays: a move per eight-count on a beat grid."""
    beats: np.ndarray  # (B,) seconds
    count_beats: np.ndarray  # (P, 2) beat index range of each eight-count
    moves: list[np.ndarray]  # one (d, 2) move per eight-count
    duration: float
    leads: np.ndarray | None = None  # (P,) seconds each count's move runs ahead of the clock's lead, its own lag's excess
    whole_grid: bool = False  # dance the beats before the first count and after the last too (a song's pickup and tail)

    def targets(self, times, lead: float = 0.0, led=True) -> np.ndarray:
        """Target poses (T, d) at song times, with the clock running `lead` seconds ahead and, where
        `led`, each count's move its own `leads` more: the PD targets. `led=False` gives the pose
        the body should have at those times."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        return self.dof_targets(np.broadcast_to(times[:, None], (len(times), self.moves[0].shape[0])), lead, led)

    def dof_targets(self, times: np.ndarray, lead: float = 0.0, led=True) -> np.ndarray:
        """Target angles (T, d) with a song time per DOF: DOF j of row i is taken at times[i, j].

        Element by element the same as `targets`, so a stage whose joints run their own
        clocks evaluates each DOF once rather than whole poses it would mostly discard.
        `led` is a bool, or one per row, so that PD targets and poses come in one pass.
        """
        times = np.asarray(times, dtype=float)
        b = beat_position(self.beats, times + lead)
        led = np.asarray(led, dtype=bool)
        leads = self.leads if self.leads is not None and led.any() else None
        starts, ends = self.count_beats[:, 0], self.count_beats[:, 1]
        out = np.zeros(b.shape)
        if b.size == 0:
            return out
        b_min, b_max = float(b.min()), float(b.max())
        # only the counts whose faded span reaches these beats; a song has dozens of counts
        first = max(0, int(np.searchsorted(ends, b_min, side="left")) - 1)
        last = min(len(self.moves), int(np.searchsorted(starts, b_max + SWITCH_BEATS, side="right")) + 1)
        for i in range(first, last):
            move = self.moves[i]
            # each move sounds in its own count and fades in over the beat before it, so a
            # switch lands on the count's first beat with the blend settled: no blend speed there
            lo = starts[i] - SWITCH_BEATS if i > 0 else -np.inf
            hi = ends[i] if i + 1 < len(self.moves) else np.inf
            if b_max <= lo or b_min >= hi:
                continue
            # a control step's few rows usually lie inside one count: then every element plays it
            whole = b_min > lo and b_max < hi
            near = None if whole else (b > lo) & (b < hi)
            bi = b if whole else b[near]
            # the fades' weights are exactly 1 outside their beat, so they are only computed inside it
            w = np.ones(bi.shape)
            if i > 0 and b_min < lo + SWITCH_BEATS:
                w = np.minimum(w, _smoothstep((bi - lo) / SWITCH_BEATS))
            if i + 1 < len(self.moves) and b_max > ends[i] - SWITCH_BEATS:
                w = np.minimum(w, 1 - _smoothstep((bi - (ends[i] - SWITCH_BEATS)) / SWITCH_BEATS))
            # windows and fades keep the common clock, so that a blend's weights still sum to
            # one; the phase takes the move's own lead
            if leads is not None and leads[i] != 0.0:
                own = beat_position(self.beats, (times if whole else times[near]) + (lead + float(leads[i])))
                if led.ndim:
                    rows = np.broadcast_to(led[:, None], b.shape)
                    own = np.where(rows if whole else rows[near], own, bi)
                bi = own
            phase = move_phase(bi, move, self._peak_frequencies[i])
            shift = self._shifts[i]
            if whole:
                out += w * (move[:, 0] * np.sin(phase * move[:, 1] + shift))
                continue
            dof = np.nonzero(near)[1]
            out[near] += w * (move[dof, 0] * np.sin(phase * move[dof, 1] + shift[dof]))
        # ease in over the beat before the first danced beat and out over the beat after the last
        start_b, end_b = self._start_beat, self._end_beat
        if b_min >= start_b and b_max <= end_b - 1:
            return out
        envelope = _smoothstep(b - (start_b - 1)) * _smoothstep(end_b - b)
        return envelope * out

    def target(self, t: float, lead: float = 0.0) -> np.ndarray:
        return self.targets([t], lead)[0]

    @cached_property
    def _peak_frequencies(self) -> list[float]:
        return [base_frequency(m) for m in self.moves]

    @cached_property
    def _shifts(self) -> list[np.ndarray]:
        """Each move's phase shift per DOF (`moves.dance_pose`): 0 at the base frequency, so a half-time DOF
        too is at an extreme on a beat (every even one)."""
        return [np.where(m[:, 1] > 0, (1.0 - m[:, 1] / f) * (np.pi / 2), 0.0)
                for m, f in zip(self.moves, self._peak_frequencies)]

    @property
    def _start_beat(self) -> float:
        """Beat position where the dance is at full amplitude: the first count's first beat, or with
        `whole_grid` the grid's first beat (the pickup beats play the first count's move)."""
        return 0.0 if self.whole_grid else float(self.count_beats[0, 0])

    @cached_property
    def _end_beat(self) -> float:
        """Beat position where the envelope has eased out: the song's end, or one beat after the last
        count (with `whole_grid`, after the grid's last beat) where the song goes on longer; every
        target evaluation needs it.

        The last move used to dance on to the song's end, past the count it was chosen and
        validated for: a kangaroo flipped 2 s after its last count, danced into a 3 s outro.
        So the tail a whole grid adds is only the beats the grid holds, fewer than a count's
        worth after the last whole count, as `music.analysis.eight_counts` leaves them.
        """
        last = int(self.count_beats[-1, 1])
        if self.whole_grid:
            last = max(last, len(self.beats) - 1)
        return float(min(beat_position(self.beats, self.duration), last + 1.0))

    def dance_span(self) -> tuple[float, float]:
        """Song seconds (start, end) over which the moves play at full amplitude, before the ease-out."""
        b = np.array([self._start_beat, self._end_beat - 1.0])
        bt = np.asarray(self.beats, dtype=float)
        first, last = bt[1] - bt[0], bt[-1] - bt[-2]
        idx = np.arange(len(bt), dtype=float)
        times = np.where(b < 0, bt[0] + b * first,
                         np.where(b > len(bt) - 1, bt[-1] + (b - (len(bt) - 1)) * last, np.interp(b, idx, bt)))
        return float(times[0]), float(max(times[0], min(times[1], self.duration)))


@dataclass
class Performance:
    fps: float
    frame_times: np.ndarray  # (F,) seconds
    link_positions: np.ndarray  # (F, L, 3)
    link_orientations: np.ndarray  # (F, L, 4) x, y, z, w
    speed_times: np.ndarray  # (S,) seconds, at a higher rate than the frames
    body_speed: np.ndarray  # (S,) mean linear speed of the links, m/s
    fell: bool
    fall_time: float | None
    fall_reason: str
    lead: float
    sim_seconds: float = 0.0
    joint_angles: np.ndarray | None = None  # (F, d) the DOF vector at each frame, where the controller recorded it


class Recorder:
    """The animation of one simulated body: link frames at `fps`, body speed at `speed_hz`, the first fall.

    Both controllers record through it (the open-loop clock in `perform`, a trained
    policy in `controller.perform_with_policy`), so a performance means the same thing
    whichever danced it.
    """

    def __init__(self, dt: float, fps: float = 30.0, speed_hz: float = 120.0, min_up: float = 0.3):
        self.dt, self.min_up = dt, min_up
        self.frame_every = max(1, round(1 / (fps * dt)))
        self.speed_every = max(1, round(1 / (speed_hz * dt)))
        self.frame_times, self.positions, self.orientations, self.angles = [], [], [], []
        self.speed_times, self.speeds = [], []
        self.fell, self.fall_time, self.fall_reason = False, None, ""

    def frame(self, t: float, positions: np.ndarray, orientations: np.ndarray, touched: Callable[[], bool],
              up: Callable[[], float], angles: np.ndarray | None = None) -> None:
        """Record the links (and the joint `angles`, if given) at time t; until the first fall, ask whether a
        forbidden link `touched` the ground and how far the root's axis is `up`."""
        self.frame_times.append(t)
        self.positions.append(positions)
        self.orientations.append(orientations)
        if angles is not None:
            self.angles.append(np.array(angles, dtype=float))
        if not self.fell:
            if touched():
                self.fell, self.fall_time, self.fall_reason = True, t, "a forbidden link touched the ground"
            elif up() < self.min_up:
                self.fell, self.fall_time, self.fall_reason = True, t, "the body flipped over"

    def speed(self, t: float, speed: float) -> None:
        """Record the body's mean link speed at time t."""
        self.speed_times.append(t)
        self.speeds.append(speed)

    def performance(self, lead: float, sim_seconds: float) -> Performance:
        return Performance(
            fps=1 / (self.frame_every * self.dt), frame_times=np.array(self.frame_times),
            link_positions=np.array(self.positions), link_orientations=np.array(self.orientations),
            speed_times=np.array(self.speed_times), body_speed=np.array(self.speeds), fell=self.fell,
            fall_time=self.fall_time, fall_reason=self.fall_reason, lead=lead, sim_seconds=sim_seconds,
            joint_angles=np.array(self.angles) if len(self.angles) == len(self.frame_times) else None,
        )


def perform(
    character: Character,
    score: Score,
    lead: float = 0.0,
    fps: float = 30.0,
    speed_hz: float = 120.0,
    min_up: float = 0.3,
    progress: Callable[[float], None] | None = None,
    until_fall: bool = False,
) -> Performance:
    """Simulate the score from rest for the whole song under the open-loop beat clock and record the animation.

    Parameters
    ----------
    character : Character
    score : Score
        The moves on the beat grid.
    lead : float
        Seconds the clock runs ahead of the song (the character's measured PD lag).
    fps, speed_hz : float
        Rates of the recorded frames and of the body-speed samples.
    min_up : float
        The root's up axis must keep this much of world z, or the body has fallen.
    progress : callable, optional
        Called with the seconds danced since its last call.
    until_fall : bool
        Stop at the first frame the body has fallen on (the frames end there).

    Returns
    -------
    Performance
    """
    with World(character) as world:
        world.set_pose(np.zeros(character.dof_count))
        steps = int(np.ceil(score.duration / world.dt))
        rec = Recorder(world.dt, fps, speed_hz, min_up)
        report_every = max(1, steps // 100)
        targets = score.targets((np.arange(steps) + 1) * world.dt, lead)
        for i in range(steps + 1):
            t = i * world.dt
            if i % rec.frame_every == 0:
                rec.frame(t, *world.link_frames(), world.forbidden_contact, world.root_up, world.joint_state()[0])
            if i % rec.speed_every == 0:
                rec.speed(t, world.link_speeds().mean())
            if i == steps or (until_fall and rec.fell):
                break
            if i % 240 == 0:
                drives = world.joint_targets(targets[i:i + 240])
            world.drive_targets(drives[i % 240])
            world.step()
            if progress and i % report_every == 0:
                progress(min(report_every, steps - i) * world.dt)
        return rec.performance(lead, i * world.dt)


def measure_lags(character: Character, moves: list[np.ndarray], tempos: tuple[float, ...] = (100.0, 140.0),
                 beats_per_move: int = 8, workers: int = 1) -> tuple[float, np.ndarray]:
    """Seconds by which the body's slowest moments trail the beats when the clock is not led.

    Every move plays in turn for `beats_per_move` beats at each of `tempos` with no lead;
    a beat's delay runs from the beat to the nearest local minimum of the body's speed,
    the quantity the Beat Alignment Score judges (docs/design/dance.md). The tempos play on
    up to `workers` processes, with the same results as one.

    Parameters
    ----------
    character : Character
    moves : list of (d, 2) arrays
    tempos : tuple of float
        BPM to play the moves at.
    beats_per_move : int
        Beats each move plays for.
    workers : int
        Processes to spread the tempos over.

    Returns
    -------
    lag : float
        The median delay over every judged beat (never negative): the clock's lead.
    lags : (n,) array
        Each move's median delay, or `lag` where fewer than three beats were judged.
    """
    jobs = [(character, moves, tempo, beats_per_move) for tempo in tempos]
    delays = list(fork_map(_delays_at, jobs, workers))
    per_move = [[d for at_tempo in delays for d in at_tempo[m]] for m in range(len(moves))]
    every = [d for ds in per_move for d in ds]
    lag = float(max(0.0, np.median(every))) if every else 0.0
    lags = np.array([max(0.0, float(np.median(ds))) if len(ds) >= 3 else lag for ds in per_move])
    return lag, lags


def _delays_at(job) -> list[list[float]]:
    """Each move's judged delays at one tempo (see `measure_lags`)."""
    character, moves, tempo, beats_per_move = job
    played = [moves[-1], *moves]  # a count to set the body dancing first: from rest the first beats come late
    counts = len(played)
    interval = 60.0 / tempo
    beats = interval * np.arange(1, beats_per_move * counts + 3)
    score = Score(beats=beats,
                  count_beats=np.array([[beats_per_move * i, beats_per_move * (i + 1)] for i in range(counts)]),
                  moves=played, duration=float(beats[-1] + interval / 2))
    perf = perform(character, score, lead=0.0)
    motion = kinematic_beats(perf.speed_times, perf.body_speed)
    per_move: list[list[float]] = [[] for _ in moves]
    for c in range(1, counts):
        for b in beats[beats_per_move * c + 1:beats_per_move * (c + 1)]:
            d = motion - b
            near = d[np.abs(d) < interval / 2]
            if len(near):
                per_move[c - 1].append(float(near[np.argmin(np.abs(near))]))
    return per_move


def kinematic_beats(times: np.ndarray, speed: np.ndarray, smooth: float = 0.03) -> np.ndarray:
    """Times of the local minima of the body's speed (lightly smoothed): the motion's own beats."""
    dt = float(np.median(np.diff(times)))
    s = gaussian_filter1d(np.asarray(speed, dtype=float), max(smooth / dt, 1e-6))
    return np.asarray(times)[argrelmin(s, order=max(1, int(0.05 / dt)))[0]]


def beat_alignment_score(music_beats: np.ndarray, motion_beats: np.ndarray, sigma: float = 0.05) -> float:
    """Mean over music beats of exp(-d²/2σ²), d the distance to the nearest kinematic beat."""
    music_beats = np.asarray(music_beats, dtype=float)
    motion_beats = np.asarray(motion_beats, dtype=float)
    if len(music_beats) == 0 or len(motion_beats) == 0:
        return 0.0
    d = np.abs(music_beats[:, None] - motion_beats[None, :]).min(axis=1)
    return float(np.mean(np.exp(-(d**2) / (2 * sigma**2))))
