"""The run-time dance controller: per-joint phase clocks on the beat, the feedback loops, and trained policies.

`Performer` plays a `Score` in physics under per-joint clocks (action 0 is the open-loop
beat clock with its measured leads), with the optional beat feedback, balance guard and
balance reflex of `ControlConfig`. `choose_controller` picks the policy or the clock a
dance uses, and `perform_with_policy` dances a whole song with it. Nothing here trains:
training lives in `service.learning` (docs/design/dance.md has the design).
"""

from __future__ import annotations

import hashlib
import os
import pickle
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

import policies as _committed
from service.body.character import Character
from service.body.physics import World, rotate, rotate_by_yaw, yaw_quat
from service.dance.performance import Performance, Recorder, Score, beat_position

POLICIES = Path(_committed.__file__).resolve().parent


class ControllerError(ValueError):
    """A controller that cannot dance (no policy, a file that is not one, an unknown mode); the message says what
    to do."""


FEEDBACK_SPAN = 0.08  # beats the beat feedback may lead or hold back one pose
FEEDBACK_RATE = 0.05  # seconds per second the beat feedback's lead may change
GUARD_BAND = 0.1  # root up-axis z below `balance_guard` over which the move shrinks to rest
GUARD_DOWN = 0.1  # seconds: time constant of the balance guard shrinking a move
GUARD_UP = 1.0  # seconds: time constant of it growing back


@dataclass(frozen=True)
class ControlConfig:
    """How the controller acts and is judged; a trained policy keeps the one it learned with."""

    control_hz: float = 30.0
    rate_bound: float = 0.5  # β: an action of 1 (or -1) moves a clock by β·δt (back) per substep
    max_offset: float = 0.1  # beats a joint clock may run from the open-loop clock
    tempo_range: tuple[float, float] = (80.0, 160.0)  # BPM of practice episodes
    beat_jitter: float = 0.02  # relative spread of practice beat intervals
    rho: float = 0.25  # cumulative-reward termination threshold, times R_max
    com_limit: float = 0.5  # metres between the centres of mass of body and target
    min_up: float = 0.3  # the root's up axis must keep this much of world z
    max_level: int = 2  # curriculum levels: 8, 16, 32 beats
    beat_weight: float = 0.5  # weight of the beat-timing term against the imitation terms' 0.85-1.05
    beat_sigma: float = 0.05  # seconds: the Beat Alignment Score's sigma, used by the beat-timing term
    beat_feedback: float = 0.0  # share of a judged beat's timing error that leads the move's next beat of that pose
    balance_guard: float = 0.0  # root up-axis z under which the move shrinks toward rest (0: off)
    balance_reflex: float = 0.0  # radians of midline roll per unit of the root's sideways tilt (0: off)
    residual: float = 0.0  # radians: the action's second part adds up to this to each DOF's PD target (0: off)


def open_loop(config: ControlConfig) -> ControlConfig:
    """The same control without beat feedback, balance guard, reflex or residual: what the open-loop clock dances
    with."""
    return replace(config, beat_feedback=0.0, balance_guard=0.0, balance_reflex=0.0, residual=0.0)


def closed_loop(config: ControlConfig) -> bool:
    """Does the controller itself react to the body (so that action 0 is more than the open-loop clock)?"""
    return config.beat_feedback > 0 or config.balance_guard > 0 or config.balance_reflex != 0


MAX_RESIDUAL = 1.0  # radians: the largest PD target correction a residual action may make


def balance_problems(balance_guard: float, balance_reflex: float, residual: float = 0.0) -> list[tuple[str, float, str]]:
    """(setting, value, the range it must be in) for each balance setting out of its range, so that
    train-dance's flags and the service's job requests refuse the same values."""
    problems = []
    if not (balance_guard == 0 or 0.1 <= balance_guard <= 1):
        problems.append(("balance_guard", balance_guard, "0 (off) or from 0.1 to 1"))
    if not 0 <= balance_reflex <= 2:
        problems.append(("balance_reflex", balance_reflex, "from 0 (off) to 2"))
    if not 0 <= residual <= MAX_RESIDUAL:
        problems.append(("residual", residual, f"from 0 (off) to {MAX_RESIDUAL:g} radians"))
    return problems


def yaw_of(q: np.ndarray) -> float:
    x, y, z, w = q
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


class Performer:
    """One character in physics under per-joint phase clocks, sensed every control step, and its kinematic target.

    `begin(score)` puts it at rest at song time 0; each `advance(action)` is one control
    step: the clocks move by the bounded action (0: the open-loop clock with its leads),
    the beat feedback and balance loops act, and the body is read again (`sensed`).
    """

    def __init__(self, character: Character, config: ControlConfig = ControlConfig(), lead: float = 0.0):
        self.character, self.config, self.lead = character, config, lead
        self.world = World(character)
        self.kinematic = World(character)
        self.substeps = max(1, round(1 / (config.control_hz * self.world.dt)))
        self.dt = self.substeps * self.world.dt
        self.joints = len(character.joints)
        # one clock action per joint, then (with `residual`) one PD target correction per DOF
        self.action_size = self.joints + (character.dof_count if config.residual > 0 else 0)
        self.dof_joint = np.array([j for j, s in enumerate(character.dof_slices) for _ in range(s.stop - s.start)])
        sph = [s for s, j in zip(character.dof_slices, character.joints) if j.type == "spherical"]
        self._sph = np.array([s.start for s in sph], dtype=int)
        self._rev = np.array([s.start for s, j in zip(character.dof_slices, character.joints) if j.type != "spherical"],
                             dtype=int)
        parents = {j.parent for j in character.joints}
        self._ends = np.array([i for i, l in enumerate(character.links) if l.name not in parents], dtype=int)
        self._mass = np.array([l.mass for l in character.links])
        self._link_index = {lid: i for i, lid in enumerate(self.world.link_ids)}
        self._forbidden = [self._link_index[f] for f in self.world.forbidden]
        midline = {f"{j.name}.roll" for j in character.joints if j.name not in character.mirror_joints}
        self._midline_roll = np.array([n in midline for n in character.dof_names])
        self._offset = np.array([l.offset for l in character.links], dtype=float)
        self._root_offset = np.array(character.link(character.root).offset, dtype=float)
        # each link's row in getLinkStates (joint order), -1 for the root, which pybullet reports as the base
        row_of = {jid: k for k, jid in enumerate(self.world.joint_ids)}
        self._state_row = [row_of[i] if i >= 0 else -1 for i in self.world.link_ids]
        link_of = {jid: k for k, jid in enumerate(self.world.link_ids)}
        self._speed_order = [link_of[-1]] + [link_of[jid] for jid in self.world.joint_ids]
        self.world.set_pose(np.zeros(character.dof_count))
        self.rest_height = float(self.world.link_frames()[0][0, 2])
        self._rest = self.world.save()
        self._fresh = True
        self.score: Score | None = None

    def close(self) -> None:
        self.world.close()
        self.kinematic.close()

    # --- playing -----------------------------------------------------------------------------
    def begin(self, score: Score) -> None:
        """Back to the rest pose at song time 0, every clock on the open-loop clock."""
        if not self._fresh:
            self.world.restore(self._rest)
        self._fresh = False
        self.score = score
        self.t, self._substep = 0.0, 0
        self.offsets = np.zeros(self.joints)
        self.last_targets = np.zeros(self.character.dof_count)
        self.steps = 0
        self._interval = float(np.median(np.diff(score.beats)))
        self._prev_kin = None
        self._speed_t, self._speed = [], []
        self._next_judged = int(score.count_beats[0, 0])
        self.beat_scores: list[float] = []
        self.beat_errors: list[float] = []
        self._pose_lead = np.zeros(2)
        self._pose_lead_now = np.zeros(2)
        self._count = 0
        self.guard = 1.0
        self._sense()

    def advance(self, action: np.ndarray, on_substep=None) -> None:
        """One control step: clocks advance by the bounded action, the PD targets follow them for each substep."""
        cfg, dt = self.config, self.world.dt
        action = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        if action.shape != (self.action_size,):
            raise ControllerError(f"the action must hold {self.action_size} values (a clock per joint"
                                  + (", then a PD target correction per DOF" if cfg.residual > 0 else "")
                                  + f"), got shape {action.shape}")
        change = cfg.rate_bound * action[:self.joints]
        k = np.arange(1, self.substeps + 1)[:, None]
        span = cfg.max_offset * self._interval
        # offsets from the open-loop clock, so that action 0 gives its very times
        relax = np.exp(-k * dt / self._interval)
        offsets = np.clip(self.offsets[None, :] * relax + k * dt * change[None, :], -span, span)
        clock = (self._substep + k) * dt + self.lead
        times = clock + offsets + self._feedback_leads(clock[:, 0])[:, None]
        t = (self._substep + self.substeps) * dt
        targets, sensed_targets = self._targets(times, [max(0.0, t - self.dt), t])
        targets = targets * self._balance_guard() + self._balance_reflex()
        if cfg.residual > 0:
            targets = targets + cfg.residual * action[self.joints:]
        # the kinematic target's joint targets (the Score's pose at t) converted with the PD targets, in one pass
        drives = self.world.joint_targets(np.concatenate([targets, sensed_targets[1:]]))
        for i in range(self.substeps):
            self.world.drive_targets(drives[i])
            self.world.step()
            if on_substep is not None:
                on_substep(self._substep + i + 1)
        self.offsets = offsets[-1]
        self.last_targets = targets[-1]
        self._substep += self.substeps
        self.t = self._substep * dt
        self.steps += 1
        self._sense(sensed_targets, drives[-1])

    @property
    def clocks(self) -> np.ndarray:
        """Each joint's clock, in song seconds."""
        clock = self.t + self.lead
        return clock + self.offsets + self._pose_weights(np.array([clock]))[0] @ self._pose_lead_now

    def _balance_guard(self) -> float:
        """The share of the move the PD targets keep this control step: 1 unless `balance_guard` is on and the
        root tips."""
        u = self.config.balance_guard
        if u == 0.0:
            return 1.0
        up = float(rotate(self.sensed["orn"][0], np.array([0.0, 0.0, 1.0]))[2])
        goal = float(np.clip((up - (u - GUARD_BAND)) / GUARD_BAND, 0.0, 1.0))
        tau = GUARD_DOWN if goal < self.guard else GUARD_UP
        self.guard += (goal - self.guard) * min(1.0, self.dt / tau)
        return self.guard

    def _balance_reflex(self) -> np.ndarray:
        """(d,) radians added to the PD targets: 0 unless `balance_reflex` is on, then every midline joint's roll
        (joints without a mirror partner) turned by the gain times the z of the root's lateral axis."""
        g = self.config.balance_reflex
        if g == 0.0:
            return np.zeros(len(self.dof_joint))
        side = float(rotate(self.sensed["orn"][0], np.array([0.0, 1.0, 0.0]))[2])
        return g * side * self._midline_roll

    # --- beat feedback -----------------------------------------------------------------------
    def _pose_weights(self, clock: np.ndarray) -> np.ndarray:
        """(K, 2): how much each of the two beat poses (even, odd beats) owns clock time, a cosine between them."""
        c = np.cos(np.pi * beat_position(self.score.beats, clock))
        return np.stack([1 + c, 1 - c], axis=1) / 2

    def _feedback_leads(self, clock: np.ndarray) -> np.ndarray:
        """Seconds the beat feedback leads every joint at the substeps' clock times; 0 with `beat_feedback` 0.

        Each pose's lead slews toward its goal at `FEEDBACK_RATE`, and the two are blended by
        `_pose_weights`, so that with the offsets' own bounds a clock still advances by at least
        0.1 δt per substep: never backward.
        """
        if self.config.beat_feedback == 0.0:
            return np.zeros(len(clock))
        count = int(np.searchsorted(self.score.count_beats[:, 0], beat_position(self.score.beats, self.t),
                                    side="right")) - 1
        if count != self._count:
            self._count = count
            self._pose_lead[:] = 0.0  # another move: what the last one needed tells nothing
        before = self._pose_lead_now
        step = np.clip(self._pose_lead - before, -FEEDBACK_RATE * self.dt, FEEDBACK_RATE * self.dt)
        self._pose_lead_now = before + step
        share = np.arange(1, len(clock) + 1)[:, None] / len(clock)
        return (self._pose_weights(clock) * (before + share * step)).sum(axis=1)

    def _feed_back(self, beat: int, error: float) -> None:
        """Lead the pose of `beat` by a share of its signed timing error (the body late: positive) at its next beat,
        unless that beat belongs to the next count's move."""
        if self.config.beat_feedback == 0.0 or beat + 2 in self.score.count_beats[:, 0]:
            return
        span = FEEDBACK_SPAN * self._interval
        self._pose_lead[beat % 2] = np.clip(self._pose_lead[beat % 2] + self.config.beat_feedback * error, -span, span)

    def _targets(self, times: np.ndarray, also) -> tuple[np.ndarray, np.ndarray]:
        """PD targets (K, d) for joint clock times (K, J), each DOF taking its joint's clock,
        and the Score's poses (len(also), d) at the song times `also`, in one pass over the Score."""
        d = len(self.dof_joint)
        rows = np.concatenate([times[:, self.dof_joint], np.repeat(np.asarray(also, dtype=float)[:, None], d, axis=1)])
        led = np.arange(len(rows)) < len(times)  # the moves' own leads drive the body, not the target it is judged by
        poses = self.score.dof_targets(rows, 0.0, led)
        return poses[:len(times)], poses[len(times):]

    # --- sensing -----------------------------------------------------------------------------
    def _links(self, world: World, velocity: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Link frame positions and orientations, and centre-of-mass velocities when asked."""
        c = world.client
        states = c.getLinkStates(world.body, world.joint_ids, computeLinkVelocity=int(velocity),
                                 computeForwardKinematics=1)
        base_p, base_q = c.getBasePositionAndOrientation(world.body)
        rows = [states[k] if k >= 0 else None for k in self._state_row]
        base_p = np.array(base_p) - rotate(np.array(base_q), self._root_offset)
        pos = np.array([r[4] if r is not None else base_p for r in rows], dtype=float)
        orn = np.array([r[5] if r is not None else base_q for r in rows], dtype=float)
        if not velocity:
            return pos, orn, None
        base_v = c.getBaseVelocity(world.body)[0]
        vel = np.array([r[6] if r is not None else base_v for r in rows], dtype=float)
        return pos, orn, vel

    def _pose_kinematic(self, pose: np.ndarray, xy: np.ndarray, yaw: float, joint_targets: list | None = None) -> None:
        """Put the kinematic character at `pose` (or at its `World.joint_targets` row, when given),
        its root on the body's ground position and heading."""
        k = self.kinematic
        q = yaw_quat(yaw)
        root = np.array([xy[0], xy[1], self.rest_height])
        com = root + rotate(q, self._root_offset)
        k.client.resetBasePositionAndOrientation(k.body, com.tolist(), q.tolist())
        if joint_targets is None:
            joint_targets = k._joint_targets(pose)
        k.client.resetJointStatesMultiDof(k.body, k.joint_ids, joint_targets)

    def _sense(self, targets: np.ndarray | None = None, joint_targets: list | None = None) -> None:
        """Read the body and pose the kinematic target at song time t; `targets` are the Score's poses at t - dt
        and t, `joint_targets` the second as `World.joint_targets` gives it."""
        ch = self.character
        pos, orn, vel = self._links(self.world)
        angles, ang_vel = self.world.joint_state()
        yaw = yaw_of(orn[0])
        if targets is None:
            targets = self.score.targets([max(0.0, self.t - self.dt), self.t], 0.0, led=False)
        before, target = targets
        target_vel = (target - before) / self.dt
        self._pose_kinematic(target, pos[0, :2], yaw, joint_targets)
        kpos, korn, _ = self._links(self.kinematic, velocity=False)
        kvel = np.zeros_like(kpos) if self._prev_kin is None else (kpos - self._prev_kin) / self.dt
        self._prev_kin = kpos
        contacts = np.zeros(len(ch.links))
        for p in self.world.client.getContactPoints(self.world.body, self.world.plane):
            contacts[self._link_index[p[3]]] = 1.0
        self.sensed = dict(pos=pos, orn=orn, vel=vel, angles=angles, ang_vel=ang_vel, yaw=yaw, target=target,
                           target_vel=target_vel, kpos=kpos, korn=korn, kvel=kvel, contacts=contacts)
        self._beat = None
        self._speed_t.append(self.t)
        self._speed.append(float(np.sqrt((vel * vel).sum(axis=1)).mean()))
        self._judge_beats()

    def _judge_beats(self) -> None:
        """Score each danced beat half a beat after it: exp(-d²/2σ²), d from the beat to the body's nearest slowest moment
        (kept signed in `beat_errors`, the body late: positive, and fed back when `beat_feedback` asks).

        The body's speed (mean link speed, as the Beat Alignment Score takes it) is
        sampled every control step; a local minimum's time is refined by the parabola
        through it and its two neighbours, so it is resolved well below one step.
        """
        s = self.score
        last = min(int(s.count_beats[-1, 1]), len(s.beats) - 1)
        half = 0.5 * self._interval
        while self._next_judged <= last and self.t >= s.beats[self._next_judged] + half:
            b = float(s.beats[self._next_judged])
            self._next_judged += 1
            t, v = np.asarray(self._speed_t), np.asarray(self._speed)
            lo, hi = np.searchsorted(t, b - half), np.searchsorted(t, b + half, side="right")
            k = np.arange(max(lo, 1), min(hi, len(v) - 1))
            k = k[(v[k] < v[k - 1]) & (v[k] <= v[k + 1])]
            if len(k) == 0:
                self.beat_scores.append(0.0)
                self.beat_errors.append(float("nan"))
                continue
            curve = v[k - 1] - 2 * v[k] + v[k + 1]
            shift = np.where(curve > 1e-12, 0.5 * (v[k - 1] - v[k + 1]) / np.maximum(curve, 1e-12), 0.0)
            minima = t[k] + np.clip(shift, -0.5, 0.5) * self.dt
            d = float(minima[np.argmin(np.abs(minima - b))] - b)
            self.beat_scores.append(float(np.exp(-d * d / (2 * self.config.beat_sigma**2))))
            self.beat_errors.append(d)
            self._feed_back(self._next_judged - 1, d)

    def link_speeds(self) -> np.ndarray:
        """`World.link_speeds` from the stage's last reading of the body (the root first, then joint order):
        the same speeds to rounding (pybullet's forward-kinematics pass moves them by 1e-17), without asking again."""
        v = self.sensed["vel"][self._speed_order]
        return np.sqrt((v * v).sum(axis=1))

    def beat_state(self) -> dict:
        """Where song time t sits on the beat grid: counts, moves, beat fraction, time to the next beat."""
        if self._beat is None:
            self._beat = self._beat_state()
        return self._beat

    def _beat_state(self) -> dict:
        s = self.score
        b = float(beat_position(s.beats, self.t))
        starts = s.count_beats[:, 0]
        last = len(s.moves) - 1
        now = min(max(int(np.searchsorted(starts, b, side="right")) - 1, 0), last)
        after = min(max(int(np.searchsorted(starts, np.floor(b) + 1, side="right")) - 1, 0), last)
        nxt = np.searchsorted(s.beats, self.t, side="right")
        to_next = float(s.beats[nxt] - self.t) if nxt < len(s.beats) else self._interval
        i = min(max(int(np.floor(b)), 0), len(s.beats) - 2)
        return dict(beat=b, now=now, after=after, fraction=b - np.floor(b), to_next=to_next,
                    tempo=60.0 / float(s.beats[i + 1] - s.beats[i]))

    def observation(self) -> np.ndarray:
        z = self.sensed
        beat = self.beat_state()
        q_yaw = yaw_quat(-z["yaw"])
        root = z["pos"][0]

        pos, kpos, vel, kvel = rotate_by_yaw(q_yaw, np.stack([z["pos"] - root, z["kpos"] - root, z["vel"], z["kvel"]]))
        up = rotate(z["orn"][0], np.array([0.0, 0.0, 1.0]))
        moves = self.score.moves
        parts = [
            moves[beat["now"]].ravel(), moves[beat["after"]].ravel(),
            [float(beat["now"] != beat["after"]), beat["to_next"], np.sin(np.pi * (beat["beat"] + 0.5)),
             np.cos(np.pi * (beat["beat"] + 0.5)), beat["fraction"], beat["tempo"] / 120.0, root[2], *up],
            z["contacts"], pos.ravel(), vel.ravel(), z["angles"], z["ang_vel"],
            (kpos - pos).ravel(), (kvel - vel).ravel(), z["target"] - z["angles"], z["target_vel"] - z["ang_vel"],
            self.offsets / self._interval,
        ]
        return np.clip(np.concatenate([np.ravel(p) for p in parts]), -100.0, 100.0).astype(np.float32)

    def forbidden_touching(self) -> bool:
        """Whether a forbidden link touched the ground at the last reading of the body."""
        return bool(self.sensed["contacts"][self._forbidden].any())

    def up(self) -> float:
        """The z of the root's up axis at the last reading of the body (1 upright)."""
        return float(rotate(self.sensed["orn"][0], np.array([0.0, 0.0, 1.0]))[2])


# --- trained policies ---------------------------------------------------------------------

@dataclass
class DancePolicy:
    """A trained actor: normalised observation in, deterministic phase-progression action out."""

    layers: list  # [(weight, bias)] of the tanh MLP, the last one linear
    obs_mean: np.ndarray
    obs_var: np.ndarray
    clip_obs: float
    meta: dict

    def __post_init__(self):
        self._obs_std = np.sqrt(self.obs_var + 1e-8)

    def act(self, obs: np.ndarray) -> np.ndarray:
        x = np.clip((obs - self.obs_mean) / self._obs_std, -self.clip_obs, self.clip_obs)
        for i, (w, b) in enumerate(self.layers):
            x = x @ w.T + b
            if i + 1 < len(self.layers):
                x = np.tanh(x)
        return np.clip(x, -1.0, 1.0)

    @property
    def control(self) -> ControlConfig:
        c = dict(self.meta["control"])
        c["tempo_range"] = tuple(c["tempo_range"])
        return ControlConfig(**c)

    @property
    def moves(self) -> np.ndarray:
        return np.array(self.meta["moves"], dtype=float)


def load_policy(path: str | os.PathLike) -> DancePolicy:
    """A policy file written by `learning.dance_policy.export_policy`; ControllerError when it is not one."""
    import torch  # heavy, and needed only when a policy dances

    path = Path(path)
    if not path.is_file():
        raise ControllerError(f"no dance policy at {path}; train one with `coactive train-dance`")
    try:
        blob = torch.load(path, weights_only=True)
        layers = [(w.numpy().astype(np.float64), b.numpy().astype(np.float64)) for w, b in blob["layers"]]
        return DancePolicy(layers, blob["obs_mean"].numpy(), blob["obs_var"].numpy(), float(blob["clip_obs"]),
                           blob["meta"])
    except (KeyError, RuntimeError, ValueError, TypeError, EOFError, pickle.UnpicklingError) as e:
        raise ControllerError(f"{path} is not a dance policy file ({e}); retrain it with `coactive train-dance`") from None


def committed_policy(character: Character) -> Path | None:
    """The policy committed for a built-in character, if there is one for this very character file."""
    path = POLICIES / f"{character.name}.pt"
    if not path.is_file():
        return None
    try:
        meta = load_policy(path).meta
    except ControllerError:
        return None
    return path if meta.get("source_hash") == character.source_hash else None


CONTROLLERS = ("auto", "policy", "clock")


def policy_hash(path: str | os.PathLike) -> str:
    """The first 16 hex digits of a policy file's SHA-256: what a bold vocabulary records of the policy that judged it."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


MIN_GAIN = 0.01  # validation BAS a committed policy must gain over the clock before `auto` dances with it


def training_gain(meta: dict) -> float:
    """Validation score of the exported checkpoint minus the open-loop clock's: step 0's, unless the policy's
    beat feedback made step 0 more than the clock and the clock was judged on its own (`clock_validation`)."""
    judged = {int(v["steps"]): float(v["value"]) for v in meta.get("validation", [])}
    exported = int(meta.get("exported_steps", 0))
    clock = meta.get("clock_validation")
    if clock is not None and exported in judged:
        return judged[exported] - float(clock["value"])
    if exported == 0 or exported not in judged or 0 not in judged:
        return 0.0
    return judged[exported] - judged[0]


def choose_controller(character: Character, vocabulary_key: str, mode: str = "auto",
                      path: Path | None = None, judged_with: str | None = None) -> tuple[str, DancePolicy | None]:
    """The controller a dance uses and how the report names it.

    `auto` takes the character's committed policy only when it was trained on this very
    vocabulary and training improved on the clock by at least `MIN_GAIN` validation BAS (a
    smaller gain is within the judge's noise, and a policy is slower to perform than the
    clock; BENCHMARKS.md has the figures); `policy` takes it (or `path`) whatever
    vocabulary it practised on; `clock` is the open-loop beat clock.

    Parameters
    ----------
    character : Character
    vocabulary_key : str
        The cache key of the vocabulary the dance uses.
    mode : {"auto", "policy", "clock"}
    path : Path, optional
        A policy file to use instead of the committed one.
    judged_with : str, optional
        The hash of the policy file that judged a bold vocabulary's moves (`policy_hash`):
        that very policy counts as trained on the vocabulary, since it holds the moves it was
        judged to hold.

    Returns
    -------
    (str, DancePolicy or None)
        ("policy FILE", the policy) or ("open-loop beat clock ...", None), the text saying why.
    """
    if mode not in CONTROLLERS:
        raise ControllerError(f"unknown controller {mode!r}: choose one of {', '.join(CONTROLLERS)}")
    if mode == "clock":
        return "open-loop beat clock", None
    committed = path is None
    path = Path(path) if path is not None else committed_policy(character)
    if path is None:
        if mode == "policy":
            raise ControllerError(f"no trained dance policy for {character.name}: train one with "
                                  f"`coactive train-dance {character.name}` or use --controller clock")
        return "open-loop beat clock", None
    policy = load_policy(path)
    same = policy.meta.get("vocabulary") == vocabulary_key or (
        judged_with is not None and policy_hash(path) == judged_with)
    if mode == "auto" and not same:
        return f"open-loop beat clock (policy {path} practised another vocabulary)", None
    if mode == "auto" and committed and policy.meta.get("exported_steps") == 0 and not closed_loop(policy.control):
        return f"open-loop beat clock (policy {path} did not improve on it in training)", None
    gain = training_gain(policy.meta)
    if mode == "auto" and committed and gain < MIN_GAIN:
        return (f"open-loop beat clock (policy {path} improved on it by only {gain:+.3f} "
                f"validation BAS in training, under {MIN_GAIN})"), None
    return f"policy {path}" + ("" if same else " (practised another vocabulary)"), policy


def perform_with_policy(character: Character, score: Score, policy: DancePolicy | None, lead: float = 0.0,
                        fps: float = 30.0, speed_hz: float = 120.0, min_up: float = 0.3,
                        progress: Callable[[float], None] | None = None, control: ControlConfig | None = None,
                        performer: type[Performer] = Performer,
                        on_step: Callable[[Performer], None] | None = None, until_fall: bool = False) -> Performance:
    """Simulate the score from rest under the policy and record it as `performance.perform` does.

    Parameters
    ----------
    character : Character
    score : Score
    policy : DancePolicy or None
        None dances action 0 without beat feedback or balance loops: the open-loop beat clock itself.
    lead : float
        Seconds the clocks run ahead of the song (the measured PD lag).
    fps, speed_hz, min_up : float
        As for `performance.perform`.
    progress : callable, optional
        Called with the seconds danced since its last call.
    control : ControlConfig, optional
        The control of a None policy (its feedback loops stay off); a policy keeps its own.
    performer : type
        The Performer class to dance on (training passes one that also scores each step).
    on_step : callable, optional
        Called with the performer after every control step.
    until_fall : bool
        Stop at the end of the control step in which the body has fallen.

    Returns
    -------
    Performance
    """
    control = policy.control if policy is not None else open_loop(control or ControlConfig())
    stage = performer(character, control, lead)
    try:
        stage.begin(score)
        world = stage.world
        steps = int(np.ceil(score.duration / world.dt))
        rec = Recorder(world.dt, fps, speed_hz, min_up)
        count = [0]
        # a frame or speed sample that falls at the end of a control step is taken from the performer's own
        # reading of the body (at 30 fps every frame does)
        sensed_frames = rec.frame_every == stage.substeps
        sensed_speeds = stage.substeps % rec.speed_every == 0

        def sensed_frame() -> None:
            z = stage.sensed
            touched, up = stage.forbidden_touching(), stage.up()
            rec.frame(stage.t, z["pos"], z["orn"], lambda: touched, lambda: up, z["angles"])

        def record(i: int) -> None:
            t = i * world.dt
            if i % rec.frame_every == 0 and not sensed_frames:
                rec.frame(t, *world.link_frames(), world.forbidden_contact, world.root_up, world.joint_state()[0])
            if i % rec.speed_every == 0 and not (sensed_speeds and i > 0 and i % stage.substeps == 0):
                rec.speed(t, world.link_speeds().mean())

        def on_substep(i: int) -> None:
            count[0] = i
            if i <= steps:
                record(i)

        record(0)
        if sensed_frames:
            sensed_frame()
        zero = np.zeros(stage.action_size)
        while count[0] < steps and not (until_fall and rec.fell):
            action = policy.act(stage.observation()) if policy is not None else zero
            stage.advance(action, on_substep)
            if sensed_speeds and count[0] <= steps:
                rec.speed(stage.t, stage.link_speeds().mean())
            if sensed_frames and count[0] <= steps:
                sensed_frame()
            if on_step is not None:
                on_step(stage)
            if progress:
                progress(stage.dt)
        return rec.performance(lead, min(count[0], steps) * world.dt)
    finally:
        stage.close()
