"""The dance controller's world as a Gymnasium environment (seed §4.2.2).

`Stage` plays a `Score` in physics under per-joint phase clocks and scores the body
against a kinematic target character; `DanceEnv` makes seeded practice episodes on it;
`perform_with_policy` plays a whole song with a trained policy on the same stage.

Episodes: the character starts at its rest pose; a beat grid is drawn with a random
tempo and slightly uneven beat intervals; at curriculum level 0 one random move plays
for one eight-count, each level doubles the beats and draws a random move per count,
switching at count boundaries (the Score fades each move into the next over the last
beat of its count).

Action, a residual phase progression: joint j has its own clock τ_j in song seconds,
and its DOFs are driven to the Score's target at τ_j. The clock is the open-loop
clock t + lead (each count's move led by its own lag, the Score's `leads`) plus an
offset o_j; per physics substep of δt the offset gains
δt·β·a_j (a_j ∈ [-1, 1], β = `rate_bound` = 0.5), relaxes toward 0 with a time
constant of one beat, and is kept within `max_offset` = 0.1 beat. So a clock advances
by between (1 - β - 0.1)δt and (1 + β + 0.1)δt per substep, 0.4 to 1.6 times the beat
clock: it never runs backward nor jerks forward, the seed's bound of the local phase
progression to (0, c/(t_tempo·f_sim)) read as (0, 2δt). Action 0 is exactly the
open-loop beat clock of `service.dance.performance` with its measured leads: an untrained
policy performs the baseline, and PPO learns corrections to it; the relaxation keeps
exploration noise from piling up into joints that drift apart.

Beat feedback (`beat_feedback` g > 0; 0, the default, is open loop): a move alternates
between two beat poses, and the body may reach one later than the other by an amount
its measured lag cannot know (the salamander's move 2 trails by about 20 ms on odd beats
and 80 ms on even ones). Each danced beat is judged half a beat after it with its signed
timing error e (the body's nearest slowest moment minus the beat); the pose of that
beat is then led by g·e more at the move's next beat of the same pose, two beats on,
within `FEEDBACK_SPAN` of a beat and slewed at `FEEDBACK_RATE`, blended between the two
poses by a cosine of the beat position; a new count's move starts again from 0. Every
joint's clock takes the same feedback lead; the actor's offsets come on top.

Balance guard (`balance_guard` u > 0; 0, the default, is off): the cheetah's falls at
140-160 BPM are preceded by the root tipping (its up axis under 0.9 of world z 0.9-5 s
before a forbidden link touches), where 12 of 13 fast episodes it survived stayed above
0.94 (policies/README.md, "The balance guard"). With the
guard, the PD targets shrink toward the rest pose as the root's up axis falls from u to
u - `GUARD_BAND` (to rest at the bottom), within `GUARD_DOWN` seconds, and grow back
within `GUARD_UP` once it rights itself; the kinematic target it is judged by does not.

Balance reflex (`balance_reflex` r ≠ 0; 0, the default, is off): the kangaroo's falls go
from an up axis at 0.95 of world z to a flip in about a second, rolling sideways about
its forward axis; the guard saved none of them. With the reflex, every
midline joint's roll (the joints without a mirror partner: the kangaroo's spine, neck and
tail, whose rolls its moves leave at 0) gets r times the z of the root's lateral axis
added to its PD target every control step, within its limits; the kinematic target again
does not follow (policies/README.md, "The balance reflex").

Observation: current and next moves (flattened), the switch flag, seconds to the next
beat, the global phase (sin, cos), the tempo, ground contact per link, link positions
and velocities and joint angles and velocities (in the root's heading frame), their
differences to the kinematic target, and each clock's offset from the open-loop clock
(the beat feedback's lead not included).

The kinematic target is a second pybullet client whose character is set to the Score's
pose at song time t (no lead: the body, not its PD targets, should be there) by
resetting its joints, with the root at the simulated root's ground position and
heading; it is never stepped. A second body in the same client would be stepped with
the first at every substep (bench/bench_control.py measures both).

Reward in [0, 1]: a weighted mean of exp(-k·error) for pose (quaternion distance per
joint), joint velocity, root orientation, end effectors and centre of mass; the
velocity weight grows as the next beat approaches and drops after it, asking for a
slow extreme pose on the beat. A beat-timing term asks for that directly: half a beat
after each danced beat, the beat is scored as the Beat Alignment Score scores it, from
the beat to the body's nearest slowest moment, and the term holds that score until
the next beat is judged (0 before the first). The imitation terms alone did not lead
PPO to the body's timing: the body trails its PD targets by an amount that depends on
the move and tempo, and a clock held a tenth of a beat ahead raised one character's
score from 0.57 to 0.90. Termination: the root flips, a forbidden link touches
the ground, the centre of mass is over 0.5 m from the target's, or the reward summed
so far is under ρ·R_max (R_max = one per step) after the first beat.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import gymnasium as gym
import numpy as np

from service.body.character import Character
from service.dance.performance import Score, beat_position
from service.body.physics import World, quat_from_euler, rotate, rotate_by_yaw, yaw_quat

BEATS_PER_COUNT = 8
FEEDBACK_SPAN = 0.08  # beats the beat feedback may lead or hold back one pose
FEEDBACK_RATE = 0.05  # seconds per second the beat feedback's lead may change
GUARD_BAND = 0.1  # root up-axis z below `balance_guard` over which the move shrinks to rest
GUARD_DOWN = 0.1  # seconds: time constant of the balance guard shrinking a move
GUARD_UP = 1.0  # seconds: time constant of it growing back


@dataclass(frozen=True)
class ControlConfig:
    """How the controller acts and is judged; a trained policy keeps the one it learned with."""

    control_hz: float = 30.0
    rate_bound: float = 0.5  # β: an action of ±1 moves a clock by ±β·δt per substep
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


def open_loop(config: ControlConfig) -> ControlConfig:
    """The same control without beat feedback, balance guard or reflex: what the open-loop clock dances with."""
    return replace(config, beat_feedback=0.0, balance_guard=0.0, balance_reflex=0.0)


def closed_loop(config: ControlConfig) -> bool:
    """Does the controller itself react to the body (so that action 0 is more than the open-loop clock)?"""
    return config.beat_feedback > 0 or config.balance_guard > 0 or config.balance_reflex != 0


def balance_problems(balance_guard: float, balance_reflex: float) -> list[tuple[str, float, str]]:
    """(setting, value, the range it must be in) for each balance setting out of its range, so that
    train-dance's flags and the service's job requests refuse the same values."""
    problems = []
    if not (balance_guard == 0 or 0.1 <= balance_guard <= 1):
        problems.append(("balance_guard", balance_guard, "0 (off) or from 0.1 to 1"))
    if not 0 <= balance_reflex <= 2:
        problems.append(("balance_reflex", balance_reflex, "from 0 (off) to 2"))
    return problems


def yaw_of(q: np.ndarray) -> float:
    x, y, z, w = q
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle (…) between quaternions a and b (x, y, z, w)."""
    dot = np.abs((np.asarray(a) * np.asarray(b)).sum(axis=-1))
    return 2 * np.arccos(np.clip(dot, 0.0, 1.0))


class Stage:
    """One character in physics under per-joint clocks, and its kinematic target."""

    def __init__(self, character: Character, config: ControlConfig = ControlConfig(), lead: float = 0.0):
        self.character, self.config, self.lead = character, config, lead
        self.world = World(character)
        self.kinematic = World(character)
        self.substeps = max(1, round(1 / (config.control_hz * self.world.dt)))
        self.dt = self.substeps * self.world.dt
        self.joints = len(character.joints)
        self.dof_joint = np.array([j for j, s in enumerate(character.dof_slices) for _ in range(s.stop - s.start)])
        sph = [s for s, j in zip(character.dof_slices, character.joints) if j.type == "spherical"]
        self._sph = np.array([s.start for s in sph], dtype=int)
        self._rev = np.array([s.start for s, j in zip(character.dof_slices, character.joints) if j.type != "spherical"],
                             dtype=int)
        parents = {j.parent for j in character.joints}
        self._ends = np.array([i for i, l in enumerate(character.links) if l.name not in parents], dtype=int)
        self._mass = np.array([l.mass for l in character.links])
        self._link_index = {lid: i for i, lid in enumerate(self.world.link_ids)}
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
        self.total_reward, self.steps = 0.0, 0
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
        change = cfg.rate_bound * np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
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
        self._coms = self._beat = None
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

    def com(self, pos: np.ndarray, orn: np.ndarray) -> np.ndarray:
        centres = pos + rotate(orn, self._offset)
        return (self._mass[:, None] * centres).sum(axis=0) / self._mass.sum()

    def coms(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres of mass of the body and of the kinematic target now; only reward and failure need them."""
        if self._coms is None:
            z = self.sensed
            self._coms = self.com(z["pos"], z["orn"]), self.com(z["kpos"], z["korn"])
        return self._coms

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

    def reward(self) -> tuple[float, dict]:
        z, ch = self.sensed, self.character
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


def practice_score(rng: np.random.Generator, moves: np.ndarray, level: int, config: ControlConfig,
                   move_leads: np.ndarray | None = None) -> Score:
    """A practice choreography: random tempo, uneven beats, 8·2^level beats, one random move per count
    (each led by its `move_leads` entry, the excess of its own lag over the clock's lead, when given)."""
    counts = 2**level
    interval = 60.0 / rng.uniform(*config.tempo_range)
    gaps = interval * (1 + rng.uniform(-config.beat_jitter, config.beat_jitter, BEATS_PER_COUNT * counts + 2))
    beats = interval + np.concatenate([[0.0], np.cumsum(gaps)])
    picks = rng.integers(0, len(moves), counts) if level > 0 else np.full(1, rng.integers(0, len(moves)))
    count_beats = np.array([[1 + BEATS_PER_COUNT * i, 1 + BEATS_PER_COUNT * (i + 1)] for i in range(counts)])
    return Score(beats=beats, count_beats=count_beats, moves=[np.asarray(moves[i]) for i in picks],
                 duration=float(beats[-1]), leads=None if move_leads is None else np.asarray(move_leads)[picks])


class DanceEnv(gym.Env):
    """Seeded practice episodes of the dance controller; see the module docstring."""

    metadata = {"render_modes": []}

    def __init__(self, character: Character, moves, lead: float = 0.0, level: int = 0,
                 config: ControlConfig = ControlConfig(), seed: int | None = None,
                 move_leads: np.ndarray | None = None):
        moves = np.asarray(moves, dtype=float)
        if moves.ndim != 3 or moves.shape[1:] != (character.dof_count, 2) or len(moves) == 0:
            raise ValueError(f"moves must be an (n, {character.dof_count}, 2) array of {character.name} moves, "
                             f"got shape {moves.shape}")
        if move_leads is not None and np.shape(move_leads) != (len(moves),):
            raise ValueError(f"move_leads must hold one lead per move ({len(moves)}), got shape {np.shape(move_leads)}")
        self.character, self.moves, self.config = character, moves, config
        self.move_leads = None if move_leads is None else np.asarray(move_leads, dtype=float)
        self.level = int(np.clip(level, 0, config.max_level))
        self.stage = Stage(character, config, lead)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.stage.joints,), dtype=np.float32)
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
        score = practice_score(self.np_random, self.moves, int(level), self.config, self.move_leads)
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
