"""Locomotion in coactivation space (seed §3.2): the body, reward and rules a gait is learned and played with.

A gait acts through k selected coactivations C(k) (rows of the babble's ranked ΣVᵀ): a
control step's action in [-1, 1]^k is scaled per coactivation into excitations a and
turned into PD target joint angles u = a·C(k), clipped to the joint limits. The full
joint space is the same thing with C = identity. `GaitBody` steps one character in its
own `World` at the gait's physics rate and control rate, observes it, scores each step
with the seed's reward r = w_e·r_e + w_v·r_v and says when an episode must end.
`GaitPolicy` is the exported actor (plain NumPy, no SB3) and `play_gait` the run-time
player that `coactive walk` and the benchmark use. docs/design/gait.md explains the
choices (scaling, observation, clock, rates).
"""

from __future__ import annotations

import os
import pickle
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from service.body.character import Character
from service.body.physics import World, rotate
from service.motion.coactivation import Coactivations

SELECTION_KINDS = ("manual", "top", "random", "joints", "auto")
DEFAULT_SPARSITY = 0.005  # λ of an automatic selection (learning.gait_gates)
MAX_JOINT_VELOCITY = 80.0  # rad/s: past this the simulation has blown up (as in babble); a gait's default
ALTERNATION_WEIGHT = 0.4  # w_a of a run when its feet are named without a weight (CLI, service)
ALTERNATION_MARGIN = 0.3  # |sin| of the clock under which either side may be down (GaitConfig.alternate)


class GaitError(ValueError):
    """A gait that cannot be set up or a policy file that is not a gait; the message says what to do."""


@dataclass(frozen=True)
class Selection:
    """Which control space a gait acts in.

    kind "manual" takes `indices` (1-based, as `coactive coactivations` numbers them),
    "top" the top `k` by singular value, "random" `k` of the coactivations drawn with
    `seed` (from those with a non-zero singular value), "joints" the full joint space
    (C = identity; the baseline), "auto" a pool of the top `k` from which training itself
    chooses, each coactivation gated and each open gate costing `sparsity`
    (`learning.gait_gates`).
    """

    kind: str = "top"
    k: int = 4
    indices: tuple[int, ...] = ()
    seed: int = 0
    sparsity: float = DEFAULT_SPARSITY  # "auto" only

    def label(self) -> str:
        """A short name for files and reports: c1-2-5, top4, random4s0, auto8 (auto8l0.1), joints."""
        if self.kind == "manual":
            return "c" + "-".join(str(i) for i in self.indices)
        if self.kind == "top":
            return f"top{self.k}"
        if self.kind == "random":
            return f"random{self.k}s{self.seed}"
        if self.kind == "auto":
            return f"auto{self.k}" + ("" if self.sparsity == DEFAULT_SPARSITY else f"l{self.sparsity:g}")
        return "joints"


def parse_indices(text: str) -> tuple[int, ...]:
    """'1,2,5' -> (1, 2, 5); GaitError naming the bad item otherwise."""
    items = [t.strip() for t in str(text).split(",") if t.strip()]
    if not items:
        raise GaitError(f"--coactivations needs 1-based indices such as 1,2,5, got {text!r}")
    out = []
    for t in items:
        try:
            out.append(int(t))
        except ValueError:
            raise GaitError(f"--coactivations: {t!r} is not an index; give 1-based indices such as 1,2,5") from None
    if len(set(out)) != len(out):
        raise GaitError(f"--coactivations lists an index twice: {text!r}")
    return tuple(out)


def select_rows(selection: Selection, coacts: Coactivations | None, dof_count: int) -> np.ndarray:
    """0-based rows of the basis a selection takes (for "joints", the DOFs themselves).

    Raises GaitError for indices outside 1..n, a k outside 1..n, or a random draw from
    fewer usable coactivations than k.
    """
    n = dof_count
    if selection.kind not in SELECTION_KINDS:
        raise GaitError(f"selection must be one of {SELECTION_KINDS}, got {selection.kind!r}")
    if selection.kind == "joints":
        return np.arange(n)
    if coacts is None:
        raise GaitError("a coactivation selection needs the character's coactivations")
    if selection.kind == "manual":
        bad = [i for i in selection.indices if not 1 <= i <= n]
        if bad or not selection.indices:
            raise GaitError(f"coactivation indices must be from 1 to {n} for this character (1 is the "
                            f"strongest, as `coactive coactivations` shows them), got {list(selection.indices)}")
        return np.array(selection.indices) - 1
    if not 1 <= selection.k <= n:
        raise GaitError(f"k must be from 1 to {n} for this character, got {selection.k}")
    if selection.kind == "auto" and not (np.isfinite(selection.sparsity) and selection.sparsity >= 0):
        raise GaitError(f"the sparsity cost of an automatic selection must be 0 or more, got {selection.sparsity}")
    if selection.kind in ("top", "auto"):
        return np.arange(selection.k)
    usable = np.flatnonzero(coacts.singular_values > 1e-9 * coacts.singular_values[0])
    if selection.k > len(usable):
        raise GaitError(f"only {len(usable)} coactivations have a non-zero singular value; ask for k <= {len(usable)}")
    rng = np.random.default_rng(np.random.SeedSequence(selection.seed, spawn_key=(selection.k,)))
    return np.sort(rng.choice(usable, selection.k, replace=False))


@dataclass(frozen=True)
class GaitConfig:
    """The task and the simulation of a gait; the reward, the rules and the rates.

    Rewards: r_v = exp(-(|v - v̂|/σ)²) of the centre of mass's horizontal velocity v
    (forward x, lateral y) against the target v̂, σ = `velocity_tolerance`·max(speed, 0.5);
    r_e = exp(-`energy_scale`·P/m), P the joints' mechanical power |τ·ω| summed, m the
    body's mass. With `acceleration`, the forward target ramps up from rest at that rate.
    With `alternate` (two links, each standing for itself and the links below it: a side's
    foot; "a+b" joins legs into one side, a trot's diagonal pair), r_a asks the sides to
    take turns on the ground by the clock, a run's footfalls: in the half of each clock
    period where sin > `ALTERNATION_MARGIN` the first side is the stance side and the second
    must be off the ground, in the other half the reverse, and near the turns either may be
    down. Each side scores 1 when it keeps to that (0.5 for a stance side in the air: a run
    has flights), 0 when it is down in its swing, and r_a is the mean of the two. The seed's
    kangaroo runs on its opposite-phase coactivation alone; PPO on that reward found a
    one-footed hop instead, so r_a, a periodic footfall reward as in Siekmann et al. 2021,
    is beyond the seed.
    With `pattern` (one amplitude A per row of the control space, and `pattern_phase` one
    phase φ in cycles, 0 when empty), A·sin(2π(f·t + φ)) on the clock f is added to the
    policy's action before it excites the coactivations: an open-loop rhythm that the
    policy modulates and corrects, as in policies modulating trajectory generators (Iscen
    et al. 2018), so that PPO starts from legs that already swing in turn. Also beyond the
    seed.
    A joint faster than `max_joint_velocity` ends the gait as a blown-up simulation. Babble's
    80 rad/s is the default, but a light link's flick as it lands (the kangaroo's 0.15 kg toes)
    passes it for one control step while the body goes on as before, so a gait may raise it.
    """

    speed: float = 1.0  # target forward velocity, m/s
    lateral_speed: float = 0.0  # target lateral velocity, m/s
    acceleration: float | None = 1.0  # m/s²; None: the full target from the first step
    velocity_weight: float = 0.5
    energy_weight: float = 0.5
    velocity_tolerance: float = 1.0
    energy_scale: float = 0.02  # per W/kg
    flight_rule: bool = True  # end an episode when no link has touched the ground for max_flight seconds
    max_flight: float = 0.3
    min_up: float = 0.0  # root up-axis z under which the body has flipped over
    rho: float = 0.1  # end when the reward summed so far is under rho * R_max (R_max = 1 a step) ...
    rho_grace: float = 1.0  # ... after this many seconds
    episode_seconds: float = 5.0
    control_hz: float = 30.0
    physics_hz: float = 120.0
    solver_iterations: int = 10
    clock_hz: float = 1.0  # a sine/cosine clock in the observation; 0 leaves it out
    start_noise: float = 0.05  # rad of uniform noise on the rest pose at a training reset
    axial_friction: float = 1.0  # share of each link's friction along its own x axis (belly scales); 1: isotropic
    alternate: tuple[str, ...] = ()  # two links whose sides take turns on the ground (a run); (): no footfall term
    alternation_weight: float = 0.0  # w_a of r_a, with `alternate`
    pattern: tuple[float, ...] = ()  # per control-space row, the amplitude of the sinusoid added to the action
    pattern_phase: tuple[float, ...] = ()  # per row, its phase in cycles of the clock; (): all 0
    max_joint_velocity: float = MAX_JOINT_VELOCITY  # rad/s: a joint past it ends the gait as a blown-up simulation

    def __post_init__(self):
        # lists when read back from a policy's JSON
        object.__setattr__(self, "alternate", tuple(self.alternate))
        object.__setattr__(self, "pattern", tuple(float(a) for a in self.pattern))
        object.__setattr__(self, "pattern_phase", tuple(float(p) for p in self.pattern_phase))

    def problems(self) -> list[str]:
        """What is wrong with these settings, as sentences; empty when they are usable."""
        out = []
        if not (np.isfinite(self.speed) and self.speed > 0):
            out.append(f"the target speed must be a positive number of m/s, got {self.speed}")
        if self.acceleration is not None and not self.acceleration > 0:
            out.append(f"the initial acceleration must be positive (or none), got {self.acceleration}")
        if not (self.control_hz > 0 and self.physics_hz >= self.control_hz):
            out.append(f"need 0 < control rate <= physics rate, got {self.control_hz} and {self.physics_hz}")
        if not (np.isfinite(self.velocity_tolerance) and self.velocity_tolerance > 0):
            out.append(f"the speed reward's tolerance must be a positive number, got {self.velocity_tolerance}")
        if not 0 < self.axial_friction <= 1:
            out.append(f"the axial friction share must be in (0, 1], got {self.axial_friction}")
        if self.episode_seconds <= 0:
            out.append(f"episodes must last a positive time, got {self.episode_seconds}")
        if self.alternate and (len(self.alternate) != 2 or self.alternate[0] == self.alternate[1]):
            out.append(f"feet that take turns are two different links, got {list(self.alternate)}")
        if self.alternate and self.clock_hz <= 0:
            out.append("feet that take turns follow the clock: give a clock rate above 0")
        if not (np.isfinite(self.alternation_weight) and self.alternation_weight >= 0):
            out.append(f"the footfall weight must be 0 or more, got {self.alternation_weight}")
        elif self.alternate and self.alternation_weight == 0:
            out.append("feet that take turns need a footfall weight above 0")
        if self.pattern and self.clock_hz <= 0:
            out.append("a pattern plays on the clock: give a clock rate above 0")
        if not all(np.isfinite(a) and abs(a) <= 1 for a in self.pattern):
            out.append(f"pattern amplitudes are shares of the action range, within [-1, 1], got {list(self.pattern)}")
        if self.pattern_phase and len(self.pattern_phase) != len(self.pattern):
            out.append(f"a pattern has one phase per amplitude, got {len(self.pattern_phase)} for {len(self.pattern)}")
        if not (np.isfinite(self.max_joint_velocity) and self.max_joint_velocity > 0):
            out.append(f"the blow-up rule's joint speed must be a positive number of rad/s, got {self.max_joint_velocity}")
        if not all(np.isfinite(p) and 0 <= p < 1 for p in self.pattern_phase):
            out.append(f"pattern phases are in cycles of the clock, from 0 up to 1, got {list(self.pattern_phase)}")
        return out

    @property
    def reward_weight(self) -> float:
        """R_max of one step: the weights of the terms this gait's reward has."""
        return self.velocity_weight + self.energy_weight + (self.alternation_weight if self.alternate else 0.0)

    @property
    def substeps(self) -> int:
        return max(1, round(self.physics_hz / self.control_hz))


def target_velocity_slice(config: GaitConfig, obs_size: int, action_size: int) -> slice:
    """Where the target velocity (forward, lateral) lies in `GaitBody.observation()`: just before the
    clock (when there is one) and the last action."""
    end = obs_size - action_size - (2 if config.clock_hz > 0 else 0)
    return slice(end - 2, end)


def control_space(character: Character, coacts: Coactivations | None, selection: Selection) -> tuple[np.ndarray, np.ndarray]:
    """C(k) (k, n) and the per-coactivation excitation gains g (k,).

    A full action (1 or -1) on coactivation i alone excites it by g_i (or -g_i), which puts its largest
    joint just at half the joint's range: g_i = 1 / max_j |C_ij| / h_j, h the half-ranges.
    So every coactivation, and every joint of the identity, spans the same share of the
    body's range whatever its singular value, and the policy's actions are all of one scale.
    """
    rows = select_rows(selection, coacts, character.dof_count)
    basis = np.eye(character.dof_count)[rows] if selection.kind == "joints" else coacts.basis[rows]
    half = np.maximum((character.upper - character.lower) / 2, 1e-6)
    reach = np.abs(basis / half).max(axis=1)
    if (reach <= 1e-12).any():
        dead = [int(r) + 1 for r, z in zip(rows, reach <= 1e-12) if z]
        raise GaitError(f"coactivations {dead} are zero (the babble never moved along them); choose others")
    return np.asarray(basis, dtype=float), 1.0 / reach


def excitations_to_targets(action: np.ndarray, basis: np.ndarray, gains: np.ndarray, lower: np.ndarray,
                           upper: np.ndarray) -> np.ndarray:
    """u = a·C(k) with a = action ⊙ g, clipped to the joint limits (the seed's transformation)."""
    a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0) * gains
    return np.clip(a @ basis, lower, upper)


def side_links(character: Character, link: str) -> set[str]:
    """A link and every link below it in the body's tree: what touches the ground for that side's foot.

    "a+b" joins the sides of several links, so that a quadruped's diagonal pair (a trot's
    fl_thigh+hr_thigh) or its front pair (a bound's) can take turns with the other pair.
    """
    names = {l.name for l in character.links}
    parts = [p.strip() for p in link.split("+")]
    for part in parts:
        if part not in names:
            raise GaitError(f"{character.name} has no link {part!r}; its links are {', '.join(sorted(names))}")
    children: dict[str, list[str]] = {}
    for j in character.joints:
        children.setdefault(j.parent, []).append(j.child)
    out, todo = set(), list(parts)
    while todo:
        n = todo.pop()
        out.add(n)
        todo += children.get(n, [])
    return out


def feet(character: Character) -> list[str]:
    """The links a footfall diagram shows: the leaves of the body's tree beside its spine, or every link of a chain.

    A leaf is a link no joint hangs from; a chain (two leaves or fewer: the snake) shows all links.
    """
    parents = {j.parent for j in character.joints}
    leaves = [l.name for l in character.links if l.name not in parents and l.name != character.root]
    return leaves if len(leaves) > 2 else [l.name for l in character.links]


class GaitBody:
    """One character in its own world, acting through a control space; see the module docstring."""

    def __init__(self, character: Character, basis: np.ndarray, gains: np.ndarray, config: GaitConfig = GaitConfig()):
        problems = config.problems()
        if problems:
            raise GaitError("; ".join(problems))
        self.character, self.config = character, config
        self.basis, self.gains = np.asarray(basis, dtype=float), np.asarray(gains, dtype=float)
        if self.basis.ndim != 2 or self.basis.shape[1] != character.dof_count or len(self.gains) != len(self.basis):
            raise GaitError(f"a control space of {character.name} must be (k, {character.dof_count}) with k gains, "
                            f"got {self.basis.shape} and {self.gains.shape}")
        self.k = len(self.basis)
        if config.pattern and len(config.pattern) != self.k:
            raise GaitError(f"a pattern has one amplitude per coactivation of the control space ({self.k}), "
                            f"got {len(config.pattern)}")
        self.pattern = np.array(config.pattern) if config.pattern else np.zeros(self.k)
        self.pattern_phase = 2 * np.pi * np.array(config.pattern_phase) if config.pattern_phase else np.zeros(self.k)
        self.world = World(character, dt=1.0 / config.physics_hz, solver_iterations=config.solver_iterations)
        if config.axial_friction != 1.0:  # scales along the link frames' x, the spine of a chain body
            for link in [-1] + self.world.joint_ids:
                self.world.client.changeDynamics(self.world.body, link,
                                                 anisotropicFriction=[config.axial_friction, 1.0, 1.0])
        self.world.set_pose(np.zeros(character.dof_count))
        self.rest_state = self.world.save()
        self.dt = config.substeps / config.physics_hz
        self._mass = np.array([l.mass for l in character.links])
        self._offset = np.array([l.offset for l in character.links])
        self.total_mass = float(self._mass.sum())
        self.link_names = [l.name for l in character.links]
        self.rest_height = character.root_height
        self.sides = [side_links(character, name) for name in config.alternate]
        self.reset()

    def close(self) -> None:
        self.world.close()

    # --- state ---------------------------------------------------------------------------

    def reset(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """Back to rest (with `start_noise` on the pose when a generator is given); returns the observation."""
        w = self.world
        w.restore(self.rest_state)
        if rng is not None and self.config.start_noise > 0:
            n = self.config.start_noise
            w.set_pose(rng.uniform(-n, n, self.character.dof_count))
        self.t, self.steps, self.total_reward = 0.0, 0, 0.0
        self.last_contact_t = 0.0
        self.action = np.zeros(self.k)
        self.power = 0.0
        self.com = self._com()
        self.velocity = np.zeros(3)
        self._read()
        return self.observation()

    def _com(self) -> np.ndarray:
        pos, orn = self.world.link_frames()
        centres = pos + rotate(orn, self._offset)
        return (self._mass[:, None] * centres).sum(axis=0) / self.total_mass

    def _read(self) -> None:
        self.angles, self.joint_velocities = self.world.joint_state()
        self.root_pos, self.root_orn = self.world.root_pose()
        self.angular_velocity = np.array(self.world.client.getBaseVelocity(self.world.body)[1])
        self.contacts = self.world.ground_contacts().links
        if self.contacts:
            self.last_contact_t = self.t

    def _joint_power(self) -> float:
        states = self.world.client.getJointStatesMultiDof(self.world.body, self.world.joint_ids)
        # plain floats: a handful of 3-vectors a substep, where numpy's per-call cost outweighs the arithmetic
        return sum(abs(sum(w * t for w, t in zip(s[1], s[3]))) for s in states)

    def target_velocity(self, t: float | None = None) -> np.ndarray:
        """(forward, lateral) target at time t: ramped from rest at `acceleration`, else the full target."""
        t = self.t if t is None else t
        c = self.config
        forward = c.speed if c.acceleration is None else min(c.speed, c.acceleration * t)
        return np.array([forward, c.lateral_speed])

    def observation(self) -> np.ndarray:
        """Joint angles and velocities, root height, up and forward axes, angular velocity, centre-of-mass
        velocity, the target velocity, the clock and the last action, as float32."""
        up = rotate(self.root_orn, np.array([0.0, 0.0, 1.0]))
        fwd = rotate(self.root_orn, np.array([1.0, 0.0, 0.0]))
        parts = [self.angles, 0.1 * self.joint_velocities, [self.root_pos[2] - self.rest_height], up, fwd,
                 0.1 * self.angular_velocity, self.velocity, self.target_velocity()]
        if self.config.clock_hz > 0:
            ph = 2 * np.pi * self.config.clock_hz * self.t
            parts.append([np.sin(ph), np.cos(ph)])
        parts.append(self.action)
        return np.concatenate([np.ravel(p) for p in parts]).astype(np.float32)

    # --- acting --------------------------------------------------------------------------

    def targets(self, action: np.ndarray) -> np.ndarray:
        return excitations_to_targets(action, self.basis, self.gains, self.world.lower, self.world.upper)

    def excitation(self, action: np.ndarray) -> np.ndarray:
        """The policy's action plus the pattern's sinusoids at the clock's phase now, in [-1, 1]."""
        if not self.config.pattern:
            return action
        rhythm = self.pattern * np.sin(2 * np.pi * self.config.clock_hz * self.t + self.pattern_phase)
        return np.clip(action + rhythm, -1.0, 1.0)

    def advance(self, action: np.ndarray) -> None:
        """One control step: drive the PD to u = a·C(k) (a the action and the pattern), step the physics, read
        the body back."""
        self.action = np.clip(np.asarray(action, dtype=float).reshape(self.k), -1.0, 1.0)
        self.world.drive(self.targets(self.excitation(self.action)))
        energy = 0.0
        sub = self.config.substeps
        for _ in range(sub):
            self.world.step(1)
            energy += self._joint_power()
        self.power = energy / sub
        self.t += self.dt
        self.steps += 1
        com = self._com()
        self.velocity = (com - self.com) / self.dt
        self.com = com
        self._read()

    def reward(self) -> tuple[float, dict]:
        """r = w_e·r_e + w_v·r_v and its terms (seed §3.2)."""
        c = self.config
        err = self.velocity[:2] - self.target_velocity()
        sigma = c.velocity_tolerance * max(c.speed, 0.5)
        r_v = float(np.exp(-float(err @ err) / sigma**2))
        r_e = float(np.exp(-c.energy_scale * self.power / self.total_mass))
        r = c.velocity_weight * r_v + c.energy_weight * r_e
        terms = {"velocity": r_v, "energy": r_e}
        if self.sides:
            terms["alternation"] = r_a = self.alternation()
            r += c.alternation_weight * r_a
        return r, terms

    def alternation(self) -> float:
        """r_a of the footfalls now against the clock (see `GaitConfig`)."""
        s = np.sin(2 * np.pi * self.config.clock_hz * self.t)
        score = 0.0
        for i, side in enumerate(self.sides):
            stance = s if i == 0 else -s
            on = not side.isdisjoint(self.contacts)
            if stance > ALTERNATION_MARGIN:
                score += 1.0 if on else 0.5
            elif stance < -ALTERNATION_MARGIN:
                score += 0.0 if on else 1.0
            else:
                score += 1.0
        return score / len(self.sides)

    def failure(self) -> str:
        """Why the episode must end now, or "" while the gait goes on (the seed's termination rules)."""
        v = self.joint_velocities
        if not (np.all(np.isfinite(v)) and np.isfinite(self.root_pos).all()) or np.abs(v).max() > self.config.max_joint_velocity:
            return "the simulation blew up"
        if self.world.forbidden_contact():
            return "a forbidden link touched the ground"
        if float(rotate(self.root_orn, np.array([0.0, 0.0, 1.0]))[2]) < self.config.min_up:
            return "the body flipped over"
        c = self.config
        if c.flight_rule and self.t - self.last_contact_t > c.max_flight:
            return f"no link touched the ground for {c.max_flight:g} s (flight phase)"
        if self.t > c.rho_grace and self.total_reward < c.rho * c.reward_weight * self.steps:
            return "the reward summed so far is under rho * R_max"
        return ""


# --- the exported policy and the player --------------------------------------------------------

@dataclass
class GaitPolicy:
    """A trained gait's actor: tanh MLP layers, observation normaliser, its control space and settings."""

    layers: list  # [(W (out, in), b (out,)), ...], the action layer last
    obs_mean: np.ndarray
    obs_var: np.ndarray
    clip_obs: float
    basis: np.ndarray  # C(k)
    gains: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def config(self) -> GaitConfig:
        return GaitConfig(**self.meta["config"])

    def resigned(self, signs: np.ndarray) -> "GaitPolicy":
        """The same gait on a control space whose rows are multiplied by `signs` (each 1 or -1).

        Flipping row i of C(k) and the policy's excitation i together leaves every target
        u = a·C(k) as it was: the actor's output row i and its input of the last action i
        change sign, and so do the normaliser's mean of that input and the rhythm's amplitude
        on row i. The played gait is the same to the last bit. The meta's key is left as it
        was: it depends on the character's settings, which the caller renews it with.
        """
        signs = np.asarray(signs, dtype=float).reshape(-1)
        k = self.basis.shape[0]
        if signs.shape != (k,) or not np.all(np.abs(signs) == 1):
            raise GaitError(f"one sign (1 or -1) per coactivation of the control space ({k}), got {signs.tolist()}")
        n_obs = len(self.obs_mean)
        last = np.r_[np.ones(n_obs - k), signs]  # the observation ends with the last action
        layers = [(w.copy(), b.copy()) for w, b in self.layers]
        layers[0] = (layers[0][0] * last[None, :], layers[0][1])
        layers[-1] = (layers[-1][0] * signs[:, None], layers[-1][1] * signs)
        meta = dict(self.meta)
        config = dict(meta.get("config", {}))
        if config.get("pattern"):
            config["pattern"] = [float(a * sg) + 0.0 for a, sg in zip(config["pattern"], signs)]  # + 0.0: no -0.0 in a key
            meta["config"] = config
        return GaitPolicy(layers, self.obs_mean * last, self.obs_var.copy(), self.clip_obs,
                          self.basis * signs[:, None], self.gains.copy(), meta)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The mean action (the deterministic policy) for one raw observation, clipped to [-1, 1]."""
        x = np.clip((np.asarray(obs, dtype=np.float64) - self.obs_mean) / np.sqrt(self.obs_var + 1e-8),
                    -self.clip_obs, self.clip_obs)
        for w, b in self.layers[:-1]:
            x = np.tanh(w @ x + b)
        w, b = self.layers[-1]
        return np.clip(w @ x + b, -1.0, 1.0)


def load_gait_policy(path: str | os.PathLike) -> GaitPolicy:
    """A gait policy file written by `learning.gait_training.export_gait_policy`; GaitError when it is not one."""
    import torch  # heavy, and needed only when a gait is played

    path = Path(path)
    if not path.is_file():
        raise GaitError(f"no gait policy at {path}; train one with `coactive walk`")
    try:
        blob = torch.load(path, weights_only=True)
        layers = [(w.numpy().astype(np.float64), b.numpy().astype(np.float64)) for w, b in blob["layers"]]
        meta = blob["meta"]
        if meta.get("kind") != "gait":
            raise KeyError("kind")
        return GaitPolicy(layers, blob["obs_mean"].numpy(), blob["obs_var"].numpy(), float(blob["clip_obs"]),
                          blob["basis"].numpy().astype(np.float64), blob["gains"].numpy().astype(np.float64), meta)
    except (KeyError, RuntimeError, ValueError, TypeError, EOFError, pickle.UnpicklingError) as e:
        raise GaitError(f"{path} is not a gait policy file ({e}); retrain it with `coactive walk`") from None


@dataclass
class GaitRun:
    """A played gait: per control step, the link frames, centre of mass, contacts, power, actions and angles."""

    fps: float
    link_names: list[str]
    link_positions: np.ndarray  # (F, L, 3), frame 0 the start
    link_orientations: np.ndarray  # (F, L, 4)
    com: np.ndarray  # (F, 3)
    contacts: np.ndarray  # (F, L) bool
    power: np.ndarray  # (F,) W, frame 0 zero
    angles: np.ndarray  # (F, n)
    actions: np.ndarray  # (F, k), frame 0 zero
    fell: bool
    fall_time: float | None
    fall_reason: str


def play_gait(character: Character, policy: GaitPolicy, seconds: float, config: GaitConfig | None = None,
              on_step=None) -> GaitRun:
    """Play a gait policy deterministically from rest for `seconds` (or until a termination rule ends it).

    The flight rule and the reward rule are the training's; `config` (default: the
    policy's own) may switch them. The same policy, character and settings give the same run.
    """
    if policy.meta.get("source_hash") not in (None, character.source_hash):
        raise GaitError(f"this gait policy was trained on another {policy.meta.get('character')} character file; "
                        f"retrain it with `coactive walk`")
    config = config or policy.config
    body = GaitBody(character, policy.basis, policy.gains, config)
    frames = int(round(seconds / body.dt))
    pos, orn, com, contacts, power, angles, actions = [], [], [], [], [], [], []
    index = {n: i for i, n in enumerate(body.link_names)}
    fell, fall_time, reason = False, None, ""

    def record():
        p, o = body.world.link_frames()
        pos.append(p)
        orn.append(o)
        com.append(body.com.copy())
        row = np.zeros(len(index), dtype=bool)
        row[[index[n] for n in body.contacts]] = True
        contacts.append(row)
        power.append(body.power)
        angles.append(body.angles.copy())
        actions.append(body.action.copy())

    try:
        obs = body.observation()
        record()
        for _ in range(frames):
            body.advance(policy.act(obs))
            r, _ = body.reward()
            body.total_reward += r
            obs = body.observation()
            record()
            if on_step:
                on_step(body)
            why = body.failure()
            if why:
                fell, fall_time, reason = True, body.t, why
                break
    finally:
        body.close()
    return GaitRun(fps=1.0 / body.dt, link_names=list(body.link_names), link_positions=np.array(pos),
                   link_orientations=np.array(orn), com=np.array(com), contacts=np.array(contacts),
                   power=np.array(power), angles=np.array(angles), actions=np.array(actions),
                   fell=fell, fall_time=fall_time, fall_reason=reason)


def gait_measures(run: GaitRun, config: GaitConfig, feet_links: list[str] | None = None,
                  sides: list[set[str]] | None = None) -> dict:
    """What a gait did: speed, its error to the target, energy per metre, joint jerk, survival, footfalls.

    The speed error is the mean |v_x - v̂_x| of the centre of mass's velocity over 1 s
    windows (a stride's undulation averaged out) once the ramp to the target is over;
    energy per metre is the joints' work over the forward distance; jerk the mean squared
    third difference of the joint angles over the control step cubed. With `sides` (the
    link sets of `GaitConfig.alternate`), the shares of frames with one side down, both
    and neither: a run has one side down, a hop both; and each side's share of frames down
    in its stance half of the clock against its swing half: feet that keep their turns are
    down far more in the first.
    """
    dt = 1.0 / run.fps
    t = np.arange(len(run.com)) * dt
    ramp = 0.0 if config.acceleration is None else config.speed / config.acceleration
    window = max(1, int(round(1.0 / dt)))
    x = run.com[:, 0]
    speeds = (x[window:] - x[:-window]) / (window * dt) if len(x) > window else np.array([])
    after = t[window:] >= ramp + 1.0 if len(x) > window else np.array([], dtype=bool)
    err = np.abs(speeds[after] - config.speed) if after.any() else np.abs(speeds - config.speed)
    distance = float(x[-1] - x[0])
    work = float(np.sum(run.power) * dt)
    jerk = np.diff(run.angles, n=3, axis=0) / dt**3 if len(run.angles) > 3 else np.zeros((1, 1))
    names = feet_links or run.link_names
    idx = [run.link_names.index(n) for n in names]
    c = run.contacts[:, idx]
    touchdowns = []  # (time, foot) of each contact that begins
    for j, n in enumerate(names):
        starts = np.flatnonzero(c[1:, j] & ~c[:-1, j]) + 1
        touchdowns += [(float(t[s]), n) for s in starts]
    touchdowns.sort()
    return {
        "seconds": float(t[-1]),
        "survived": not run.fell,
        "fall_time": run.fall_time,
        "fall_reason": run.fall_reason,
        "target_speed": config.speed,
        "mean_speed": float(np.mean(speeds[after])) if after.any() else (float(np.mean(speeds)) if len(speeds) else 0.0),
        "mean_abs_speed_error": float(np.mean(err)) if len(err) else float(config.speed),
        "distance": distance,
        "lateral_drift": float(run.com[-1, 1] - run.com[0, 1]),
        "work": work,
        "energy_per_metre": work / distance if distance > 1e-3 else None,  # None: it went nowhere forward
        "mean_squared_jerk": float(np.mean(jerk**2)),
        "duty_factor": {n: float(c[:, j].mean()) for j, n in enumerate(names)},
        "touchdown_order": [n for _, n in touchdowns[-8:]],
        **({"sides": side_shares(run, sides), "turns": turn_shares(run, sides, config.clock_hz)} if sides else {}),
    }


def side_shares(run: GaitRun, sides: list[set[str]]) -> dict:
    """Shares of a run's frames in which one of two sides (link sets) is on the ground, both, or neither."""
    a, b = (_down(run, side) for side in sides)
    return {"one_down": float((a ^ b).mean()), "both_down": float((a & b).mean()),
            "neither_down": float((~a & ~b).mean())}


def turn_shares(run: GaitRun, sides: list[set[str]], clock_hz: float) -> list[dict]:
    """Per side, the share of frames it is down in its stance half of the clock and in its swing half.

    The halves are `GaitBody.alternation`'s: sin of the clock above `ALTERNATION_MARGIN` is the
    first side's stance and the second's swing, below its negative the reverse.
    """
    s = np.sin(2 * np.pi * clock_hz * np.arange(len(run.contacts)) / run.fps)
    out = []
    for stance, side in zip((s, -s), sides):
        down = _down(run, side)
        halves = {"stance": stance > ALTERNATION_MARGIN, "swing": stance < -ALTERNATION_MARGIN}
        out.append({h: float(down[m].mean()) if m.any() else 0.0 for h, m in halves.items()})
    return out


def _down(run: GaitRun, side: set[str]) -> np.ndarray:
    """Per frame, whether any link of a side touches the ground."""
    return run.contacts[:, [j for j, n in enumerate(run.link_names) if n in side]].any(axis=1)


def config_dict(config: GaitConfig) -> dict:
    return asdict(config)
