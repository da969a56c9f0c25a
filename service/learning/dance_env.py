"""The dance controller's practice as a Gymnasium environment (seed §4.2.2).

`DanceEnv` makes seeded practice episodes (a random tempo, uneven beats, one move per
count, a curriculum of longer scores) on a `PracticeStage`, the run-time `Performer`
that also scores each control step: imitation of a kinematic target plus a beat-timing
term, and the termination rules. docs/design/dance.md explains the action, the
observation and the reward.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from service.body.character import Character
from service.body.physics import quat_from_euler, rotate
from service.dance.controller import ControlConfig, Performer
from service.dance.performance import Score
from service.music.analysis import BEATS_PER_COUNT

PRACTICE_COUNT_BEATS = 2 * BEATS_PER_COUNT  # a practice move plays for two of the song's eight-counts


def quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle (…) between quaternions a and b (x, y, z, w)."""
    dot = np.abs((np.asarray(a) * np.asarray(b)).sum(axis=-1))
    return 2 * np.arccos(np.clip(dot, 0.0, 1.0))


class PracticeStage(Performer):
    """A Performer that also scores each control step for PPO: the reward and why an episode must end."""

    def begin(self, score: Score) -> None:
        self.total_reward = 0.0
        super().begin(score)

    def _sense(self, targets: np.ndarray | None = None, joint_targets: list | None = None) -> None:
        self._coms = None
        super()._sense(targets, joint_targets)

    def com(self, pos: np.ndarray, orn: np.ndarray) -> np.ndarray:
        centres = pos + rotate(orn, self._offset)
        return (self._mass[:, None] * centres).sum(axis=0) / self._mass.sum()

    def coms(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres of mass of the body and of the kinematic target now; only reward and failure need them."""
        if self._coms is None:
            z = self.sensed
            self._coms = self.com(z["pos"], z["orn"]), self.com(z["kpos"], z["korn"])
        return self._coms

    def reward(self) -> tuple[float, dict]:
        z = self.sensed
        err = z["target"] - z["angles"]
        t, a = z["target"], z["angles"]
        d = []
        if len(self._sph):
            s = self._sph
            qt = quat_from_euler(t[s], t[s + 2], t[s + 1])
            qa = quat_from_euler(a[s], a[s + 2], a[s + 1])
            d.append(quat_angle(qt, qa))
        if len(self._rev):
            d.append(np.abs(err[self._rev]))
        joint_err = np.concatenate(d)
        com, kcom = self.coms()
        terms = {
            "pose": float(np.exp(-8.0 * np.mean(joint_err**2))),
            "velocity": float(np.exp(-0.05 * np.mean((z["target_vel"] - z["ang_vel"]) ** 2))),
            "root": float(np.exp(-8.0 * quat_angle(z["orn"][0], z["korn"][0]) ** 2)),
            "end_effectors": float(np.exp(-80.0 * np.mean(((z["kpos"] - z["pos"])[self._ends] ** 2).sum(-1)))),
            "com": float(np.exp(-40.0 * np.sum((kcom - com) ** 2))),
        }
        terms["beat"] = self.beat_scores[-1] if self.beat_scores else 0.0
        w_vel = 0.05 + 0.2 * self.beat_state()["fraction"] ** 2
        weights = {"pose": 0.45, "velocity": w_vel, "root": 0.1, "end_effectors": 0.15, "com": 0.1,
                   "beat": self.config.beat_weight}
        r = sum(weights[k] * terms[k] for k in terms) / sum(weights.values())
        return float(r), terms

    def failure(self) -> str:
        """Why the episode must end now, or "" while the dance goes on."""
        z = self.sensed
        if self.world.forbidden_contact():
            return "a forbidden link touched the ground"
        if rotate(z["orn"][0], np.array([0.0, 0.0, 1.0]))[2] < self.config.min_up:
            return "the body flipped over"
        com, kcom = self.coms()
        if np.linalg.norm(kcom - com) > self.config.com_limit:
            return "the centre of mass is over 0.5 m from the target's"
        if self.t > 1.5 * self._interval and self.total_reward < self.config.rho * self.steps:
            return "the reward summed so far is under rho * R_max"
        return ""


def practice_pool(move_tiers: np.ndarray | None, level: int, count: int) -> np.ndarray:
    """Indices of the moves a practice episode at `level` may pick: the amplitude curriculum.

    `move_tiers` ranks each move 0 (calm), 1 (lively) or 2 (bold); level L allows ranks up to
    L, so that the controller first learns the calm moves, then bolder ones as it survives
    the longer episodes. None (a calm vocabulary): every move at every level.
    """
    if move_tiers is None:
        return np.arange(count)
    pool = np.flatnonzero(np.asarray(move_tiers) <= level)
    return pool if len(pool) else np.arange(count)


def practice_score(rng: np.random.Generator, moves: np.ndarray, level: int, config: ControlConfig,
                   move_leads: np.ndarray | None = None, move_tiers: np.ndarray | None = None) -> Score:
    """A practice choreography: random tempo, uneven beats, 8·2^level beats, one random move per count
    (each led by its `move_leads` entry, the excess of its own lag over the clock's lead, when given),
    drawn from `practice_pool`."""
    counts = 2**level
    interval = 60.0 / rng.uniform(*config.tempo_range)
    gaps = interval * (1 + rng.uniform(-config.beat_jitter, config.beat_jitter, PRACTICE_COUNT_BEATS * counts + 2))
    beats = interval + np.concatenate([[0.0], np.cumsum(gaps)])
    pool = practice_pool(move_tiers, level, len(moves))
    picks = pool[rng.integers(0, len(pool), counts)] if level > 0 else np.full(1, pool[rng.integers(0, len(pool))])
    count_beats = np.array([[1 + PRACTICE_COUNT_BEATS * i, 1 + PRACTICE_COUNT_BEATS * (i + 1)] for i in range(counts)])
    return Score(beats=beats, count_beats=count_beats, moves=[np.asarray(moves[i]) for i in picks],
                 duration=float(beats[-1]), leads=None if move_leads is None else np.asarray(move_leads)[picks])


class DanceEnv(gym.Env):
    """Seeded practice episodes of the dance controller; see the module docstring."""

    metadata = {"render_modes": []}

    def __init__(self, character: Character, moves, lead: float = 0.0, level: int = 0,
                 config: ControlConfig = ControlConfig(), seed: int | None = None,
                 move_leads: np.ndarray | None = None, move_tiers: np.ndarray | None = None):
        moves = np.asarray(moves, dtype=float)
        if moves.ndim != 3 or moves.shape[1:] != (character.dof_count, 2) or len(moves) == 0:
            raise ValueError(f"moves must be an (n, {character.dof_count}, 2) array of {character.name} moves, "
                             f"got shape {moves.shape}")
        if move_leads is not None and np.shape(move_leads) != (len(moves),):
            raise ValueError(f"move_leads must hold one lead per move ({len(moves)}), got shape {np.shape(move_leads)}")
        self.character, self.moves, self.config = character, moves, config
        self.move_leads = None if move_leads is None else np.asarray(move_leads, dtype=float)
        if move_tiers is not None and np.shape(move_tiers) != (len(moves),):
            raise ValueError(f"move_tiers must hold one tier per move ({len(moves)}), got shape {np.shape(move_tiers)}")
        self.move_tiers = None if move_tiers is None else np.asarray(move_tiers, dtype=int)
        self.level = int(np.clip(level, 0, config.max_level))
        self.stage = PracticeStage(character, config, lead)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.stage.action_size,), dtype=np.float32)
        self.stage.begin(practice_score(np.random.default_rng(0), moves, 0, config))
        size = len(self.stage.observation())
        self.observation_space = gym.spaces.Box(-100.0, 100.0, (size,), dtype=np.float32)
        if seed is not None:
            self.reset(seed=seed)

    def set_level(self, level: int) -> None:
        self.level = int(np.clip(level, 0, self.config.max_level))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        level = (options or {}).get("level", self.level)
        score = practice_score(self.np_random, self.moves, int(level), self.config, self.move_leads, self.move_tiers)
        self.stage.begin(score)
        return self.stage.observation(), {"level": int(level)}

    def step(self, action):
        st = self.stage
        st.advance(action)
        r, terms = st.reward()
        st.total_reward += r
        why = st.failure()
        terminated = bool(why)
        truncated = not terminated and st.t >= st.score.duration - 1e-9
        info = {"terms": terms, "failure": why, "beat": st.beat_state()["beat"]}
        if terminated or truncated:
            info["survived"] = not terminated
        return st.observation(), r, terminated, truncated, info

    def close(self) -> None:
        self.stage.close()
