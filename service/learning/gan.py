"""Move discovery with a GAN (seed §4.2.1, Algorithm 2), in torch.

The generator maps Gaussian noise to a move (an amplitude and a mute gate per DOF); the
physics oracle labels each generated move into V+ (valid, unique) or V-; the
discriminator learns V+ against V- and the generator's output, and the generator follows
it every `c` steps. `gan_discovery` runs it within a validation budget, checkpointing to
one file (docs/design/learning.md has the design; BENCHMARKS.md what it achieves).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from service.body.character import Character
from service.learning.search import Corpora, Found, search, unique_batch
from service.motion.moves import MOVE_SPACES, ValidityConfig, amplitude_limits, is_unique, space_limits
from service.store import atomic_path


@dataclass(frozen=True)
class GanConfig:
    batch: int = 8  # m: moves the generator proposes (and the oracle judges) per discriminator step
    seed_validations: int = 16  # validations spent on the initial corpora by random exploration
    c: int = 2  # discriminator steps per generator step
    refresh: int = 4  # r: de-duplicate V+ and V-, crop V-, every this many steps
    invalid_limit: int = 256
    updates: int = 8  # gradient steps per discriminator (and generator) update
    # candidates per proposal; above 1 the discriminator's likeliest-valid ones go to the oracle
    # (the choice of 4 was measured against 1 and 8: docs/design/learning.md)
    screen: int = 4
    noise: int = 16
    hidden: int = 128
    lr: float = 1e-3
    frequency: float = 1.0  # what random exploration gives every active DOF
    seed: int = 0
    space: str = "calm"  # the move space (moves.MOVE_SPACES): its amplitude limits, and in the bold one half-time moves


class Generator(nn.Module):
    """Noise (m, noise) -> moves (m, d, 2) of amplitude and gate, amplitudes inside the limits."""

    def __init__(self, limits: np.ndarray, noise: int = 16, hidden: int = 128):
        super().__init__()
        self.register_buffer("limits", torch.as_tensor(limits, dtype=torch.float32))
        self.register_buffer("movable", (self.limits > 1e-3).float())
        d = len(limits)
        self.net = nn.Sequential(nn.Linear(noise, hidden), nn.LeakyReLU(0.2), nn.Linear(hidden, hidden),
                                 nn.LeakyReLU(0.2), nn.Linear(hidden, 2 * d))

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        out = self.net(z).view(len(z), -1, 2)
        amplitude = torch.tanh(out[..., 0]) * self.limits
        p = torch.sigmoid(out[..., 1]) * self.movable
        gate = (p > 0.5).float() + p - p.detach()
        return torch.stack([amplitude, gate], dim=-1)


class Discriminator(nn.Module):
    """Encoded moves (m, 2d) -> logit that the move is valid."""

    def __init__(self, d: int, hidden: int = 128):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(2 * d, hidden), nn.LeakyReLU(0.2), nn.Linear(hidden, hidden),
                                 nn.LeakyReLU(0.2), nn.Linear(hidden, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).squeeze(-1)


def encode_generated(out: torch.Tensor, limits: torch.Tensor) -> torch.Tensor:
    """Generator output -> discriminator input: gated amplitude over its limit, then the gate."""
    safe = torch.where(limits > 1e-3, limits, torch.ones_like(limits))
    return torch.cat([out[..., 0] * out[..., 1] / safe, out[..., 1]], dim=-1)


def encode_moves(moves: list[np.ndarray], limits: np.ndarray) -> torch.Tensor:
    """(d, 2) moves -> discriminator input, the same encoding as `encode_generated`."""
    if not moves:
        return torch.zeros((0, 2 * len(limits)))
    moves = np.asarray(moves, dtype=float)
    gate = ((moves[:, :, 1] > 0) & (np.abs(moves[:, :, 0]) > 1e-6)).astype(float)
    safe = np.where(limits > 1e-3, limits, 1.0)
    amp = np.clip(moves[:, :, 0] / safe, -1, 1) * gate
    return torch.as_tensor(np.concatenate([amp, gate], axis=1), dtype=torch.float32)


def to_moves(out: torch.Tensor, frequency: float = 1.0) -> list[np.ndarray]:
    """Generator output -> (d, 2) moves; a move with every DOF muted plays its likeliest DOF."""
    amp, gate = out[..., 0].detach().numpy().astype(float), out[..., 1].detach().numpy() > 0.5
    moves = []
    for a, g in zip(amp, gate):
        if not g.any():
            g = np.zeros_like(g)
            g[np.argmax(np.abs(a))] = True
        move = np.zeros((len(a), 2))
        move[g, 0] = a[g]
        move[g, 1] = frequency
        moves.append(move)
    return moves


def clean(moves: list[np.ndarray]) -> list[np.ndarray]:
    """The seed's clean(V): drop every move that is a duplicate (`is_unique`) of an earlier one."""
    kept: list[np.ndarray] = []
    for move in moves:
        if is_unique(move, kept):
            kept.append(move)
    return kept


@dataclass
class GanState:
    config: GanConfig
    generator: Generator
    discriminator: Discriminator
    g_optimizer: torch.optim.Optimizer
    d_optimizer: torch.optim.Optimizer
    noise: torch.Generator
    corpora: Corpora = field(default_factory=Corpora)
    step: int = 0
    known: list = field(default_factory=list)  # moves found before (the calm ones, in the bold space): not proposed again


def new_state(character: Character, config: GanConfig) -> GanState:
    limits = space_limits(character, MOVE_SPACES[config.space])
    with torch.random.fork_rng():
        torch.manual_seed(config.seed)
        g = Generator(limits, config.noise, config.hidden)
        d = Discriminator(character.dof_count, config.hidden)
    noise = torch.Generator().manual_seed(config.seed)
    return GanState(config, g, d, torch.optim.Adam(g.parameters(), lr=config.lr, betas=(0.5, 0.999)),
                    torch.optim.Adam(d.parameters(), lr=config.lr, betas=(0.5, 0.999)), noise)


def _sample(x: torch.Tensor, m: int, noise: torch.Generator) -> torch.Tensor:
    return x[torch.randint(len(x), (m,), generator=noise)]


def train_discriminator(state: GanState) -> float:
    """`updates` minibatch steps of the log-likelihood: V+ as valid, V- and generated moves as not."""
    cfg, g, d = state.config, state.generator, state.discriminator
    valid = encode_moves(state.corpora.valid, g.limits.numpy())
    invalid = encode_moves(state.corpora.invalid, g.limits.numpy())
    loss_fn = nn.BCEWithLogitsLoss()
    loss = torch.tensor(0.0)
    for _ in range(cfg.updates):
        with torch.no_grad():
            fake = encode_generated(g(torch.randn(cfg.batch, cfg.noise, generator=state.noise)), g.limits)
        parts = [(_sample(valid, cfg.batch, state.noise), 1.0)] if len(valid) else []
        if len(invalid):
            parts.append((_sample(invalid, cfg.batch, state.noise), 0.0))
        parts.append((fake, 0.0))
        x = torch.cat([p for p, _ in parts])
        y = torch.cat([torch.full((len(p),), label) for p, label in parts])
        loss = loss_fn(d(x), y)
        state.d_optimizer.zero_grad()
        loss.backward()
        state.d_optimizer.step()
    return float(loss.detach())


def train_generator(state: GanState) -> float:
    """`updates` steps moving the generator toward what the discriminator calls valid."""
    cfg, g, d = state.config, state.generator, state.discriminator
    loss = torch.tensor(0.0)
    for _ in range(cfg.updates):
        z = torch.randn(cfg.batch, cfg.noise, generator=state.noise)
        logits = d(encode_generated(g(z), g.limits))
        loss = nn.functional.binary_cross_entropy_with_logits(logits, torch.ones_like(logits))
        state.g_optimizer.zero_grad()
        loss.backward()
        state.g_optimizer.step()
    return float(loss.detach())


def propose(state: GanState, size: int, tries: int = 8) -> list[np.ndarray]:
    """Up to `size` generated moves unique against V+ and each other, the likeliest valid first when screening."""
    cfg, g = state.config, state.generator
    taken: list[np.ndarray] = []
    for _ in range(tries):
        with torch.no_grad():
            out = g(torch.randn(cfg.batch * cfg.screen, cfg.noise, generator=state.noise))
            order = torch.argsort(state.discriminator(encode_generated(out, g.limits)), descending=True)
        candidates = to_moves(out[order] if cfg.screen > 1 else out, cfg.frequency)
        half = MOVE_SPACES[cfg.space].half_time
        if half > 0:  # the bold space's half-time moves, at its odds: the discriminator does not see frequency
            for move, u in zip(candidates, torch.rand(len(candidates), generator=state.noise).numpy()):
                if u < half:
                    move[move[:, 1] > 0, 1] = cfg.frequency / 2
        taken += unique_batch(candidates, state.corpora.valid + state.known + taken, size - len(taken))
        if len(taken) == size:
            break
    return taken


def refresh(state: GanState) -> None:
    """De-duplicate V+ (with its runs) and V-, and keep V-'s most recent `invalid_limit` moves."""
    c = state.corpora
    kept, runs = [], []
    for move, traj in zip(c.valid, c.trajectories):
        if is_unique(move, kept):
            kept.append(move)
            runs.append(traj)
    c.valid, c.trajectories = kept, runs
    c.invalid = clean(c.invalid)[-state.config.invalid_limit:]


def gan_discovery(character: Character, count: int, budget: int, executor, config: GanConfig = GanConfig(),
                  validity: ValidityConfig = ValidityConfig(), progress: Found | None = None,
                  checkpoint: Path | None = None, max_stall: int = 8, state: GanState | None = None,
                  judge=None, known: list | None = None) -> GanState:
    """Algorithm 2 until V+ holds `count` moves or `budget` validations are spent; returns the trained state.

    Given `state` (a `load_checkpoint`, its V+ runs simulated again) it goes on from there
    instead of seeding new corpora, with the state's own config. In the bold space (`config.space`)
    `judge` is the oracle's controller (`search.validate`) and `known` the calm moves it must not repeat.
    """
    if state is None:
        state = new_state(character, config)
        state.known = list(known or [])
        state.corpora = search(character, "random", count, min(config.seed_validations, budget), config.seed,
                               executor, validity, batch=config.batch, progress=progress, space=config.space,
                               judge=judge, known=state.known)
    else:
        config = state.config
    c = state.corpora
    stall = 0
    while len(c.valid) < count and c.validations < budget and stall < max_stall:
        state.step += 1
        train_discriminator(state)
        moves = propose(state, min(config.batch, budget - c.validations))
        if moves:
            stall = 0
            c.judge(character, moves, executor, validity, want=count, judge=judge)
            if progress:
                progress(len(c.valid), c.validations)
        else:
            stall += 1
        if state.step % config.c == 0:
            train_generator(state)
        if state.step % config.refresh == 0:
            refresh(state)
            if checkpoint is not None:
                save_checkpoint(checkpoint, state, character)
    refresh(state)
    if checkpoint is not None:
        save_checkpoint(checkpoint, state, character)
    return state


def save_checkpoint(path: Path, state: GanState, character: Character) -> None:
    """Networks, optimisers and both corpora in one torch file, written atomically."""
    c = state.corpora
    d = character.dof_count
    with atomic_path(Path(path)) as tmp:
        torch.save({
            "character": character.name, "source_hash": character.source_hash, "config": asdict(state.config),
            "step": state.step, "validations": c.validations, "noise": state.noise.get_state(),
            "generator": state.generator.state_dict(), "discriminator": state.discriminator.state_dict(),
            "g_optimizer": state.g_optimizer.state_dict(), "d_optimizer": state.d_optimizer.state_dict(),
            "valid": torch.as_tensor(np.reshape(c.valid, (-1, d, 2))),
            "invalid": torch.as_tensor(np.reshape(c.invalid, (-1, d, 2))),
        }, tmp)


def load_checkpoint(path: Path, character: Character) -> GanState:
    """A saved state, its networks ready to propose; refuses a checkpoint of another character."""
    data = torch.load(Path(path), weights_only=True)
    if data["character"] != character.name or data["source_hash"] != character.source_hash:
        raise ValueError(f"{path} is a checkpoint of {data['character']!r}, not of this {character.name!r} file; "
                         "discover moves for this character first")
    state = new_state(character, GanConfig(**data["config"]))
    state.generator.load_state_dict(data["generator"])
    state.discriminator.load_state_dict(data["discriminator"])
    state.g_optimizer.load_state_dict(data["g_optimizer"])
    state.d_optimizer.load_state_dict(data["d_optimizer"])
    state.step = int(data["step"])
    if "noise" in data:
        state.noise.set_state(data["noise"])
    state.corpora = Corpora(valid=list(data["valid"].numpy()), invalid=list(data["invalid"].numpy()),
                            validations=int(data["validations"]))
    return state


def agreement(discriminator: Discriminator, character: Character, moves: list[np.ndarray],
              labels: list[bool]) -> dict[str, float]:
    """How the discriminator agrees with the oracle's labels: at logit 0 (plain and balanced accuracy)
    and as a ranking (AUC: how often a valid move scores above an invalid one, ties half; nan when the
    moves are all valid or all invalid, so that there is nothing to rank)."""
    limits = amplitude_limits(character)
    with torch.no_grad():
        logits = discriminator(encode_moves(moves, limits)).numpy()
    said, truth = logits > 0, np.asarray(labels, dtype=bool)
    rates = [float((said[truth == k] == k).mean()) for k in (True, False) if (truth == k).any()]
    pos, neg = logits[truth], logits[~truth]
    auc = float("nan")
    if len(pos) and len(neg):
        auc = float(((pos[:, None] > neg[None]) + 0.5 * (pos[:, None] == neg[None])).mean())
    return {"agreement": float((said == truth).mean()), "balanced": float(np.mean(rates)), "auc": auc,
            "valid_share": float(truth.mean())}
